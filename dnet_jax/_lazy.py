"""Lazy package attributes (PEP 562): a package's submodules and names load on first use.

``import dnet_jax`` and ``import dnet_jax.cli`` then cost what they use: JAX, equinox and
jax-md take about 4 s to import on a 2-core machine, and ``dnet --help`` or ``dnet info
net.h5`` need none of them. A package calls :func:`attach` with the names it offers; each is
imported the first time it is read (``dnet_jax.analysis``, ``from dnet_jax import Network``)
and then kept in the package's namespace, so later reads cost nothing. ``dir()`` lists every
name, loaded or not, and ``__all__`` the public ones (the scientific-Python pattern of SPEC 1).
Given the package's ``__path__``, every submodule is such a name too, so that
``dnet_jax.analysis.damage`` works after ``import dnet_jax`` alone, as it did when the packages
imported everything.

Examples:
    >>> __getattr__, __dir__, __all__ = attach("email", {"parser": None})
    >>> __getattr__("parser").__name__           # a submodule, imported on first use
    'email.parser'
    >>> __getattr__("nothing")
    Traceback (most recent call last):
    ...
    AttributeError: module 'email' has no attribute 'nothing'
"""

from __future__ import annotations

import importlib
import pkgutil
import sys


def attach(package: str, names: dict[str, str | None], path=None):
    """``(__getattr__, __dir__, __all__)`` for the package named ``package``.

    ``names`` maps each public name to where it lives: None for a submodule of that name,
    ``".module:attr"`` for an attribute of a (relative) module, ``".module"`` for a module
    under another name (``"relax": ".minimise.fire"``). With ``path`` (the package's
    ``__path__``) every submodule found there is a name as well. ``__all__`` leaves out the
    names that start with an underscore.
    """
    names = {**{m.name: None for m in pkgutil.iter_modules(path or [])
                if m.name != "__main__"}, **names}

    def __getattr__(name: str):
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        where = names[name]
        if where is None:
            value = importlib.import_module(f"{package}.{name}")
        else:
            module, colon, attr = where.partition(":")
            value = importlib.import_module(module, package)
            if colon:
                value = getattr(value, attr)
        setattr(sys.modules[package], name, value)  # kept: __getattr__ is not called again
        return value

    def __dir__():
        return sorted(set(names) | set(sys.modules[package].__dict__))

    return __getattr__, __dir__, sorted(n for n in names if not n.startswith("_"))
