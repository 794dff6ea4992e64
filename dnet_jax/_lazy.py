"""Lazy package attributes (PEP 562): a package's submodules and names load on first use.

``import dnet_jax`` and ``import dnet_jax.cli`` then cost what they use: JAX, equinox and
jax-md take about 4 s to import on a 2-core machine, and ``dnet --help`` or ``dnet info
net.h5`` need none of them. A package calls :func:`attach` with the names it offers; each is
imported the first time it is read (``dnet_jax.analysis``, ``from dnet_jax import Network``)
and then kept in the package's namespace, so later reads cost nothing. ``dir()`` and
``__all__`` list every name, loaded or not (the scientific-Python pattern of SPEC 1).

Examples:
    >>> import sys
    >>> __getattr__, __dir__, __all__ = attach("json", {"decoder": None})
    >>> __getattr__("decoder").__name__          # a submodule, imported on first use
    'json.decoder'
    >>> __getattr__("nothing")
    Traceback (most recent call last):
    ...
    AttributeError: module 'json' has no attribute 'nothing'
"""

from __future__ import annotations

import importlib
import sys


def attach(package: str, names: dict[str, str | None]):
    """``(__getattr__, __dir__, __all__)`` for the package named ``package``.

    ``names`` maps each public name to where it lives: None for a submodule of that name,
    ``".module:attr"`` for an attribute of a (relative) module, ``".module"`` for a module
    under another name (``"relax": ".minimise.fire"``).
    """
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

    return __getattr__, __dir__, sorted(names)
