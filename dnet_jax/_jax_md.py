"""jax-md's modules without its package initialiser (the import costs half as much).

``import jax_md`` runs the package's ``__init__``, which imports every submodule; two of them
cost most of the time: ``rigid_body`` computes shape tables with JAX at import (about 130 small
programs compiled: 7 s on a 2-core Xeon) and ``nn`` imports e3nn-jax. dnet_jax uses ``space``,
``energy``, ``minimize`` and ``partition``. When nothing has imported jax-md yet, this module
registers the package without running its initialiser, so that importing a submodule loads
that submodule and its own imports only (``energy`` still imports ``nn``). Any other submodule
stays reachable as an attribute (``jax_md.rigid_body``), imported on first use (PEP 562), so
the package behaves as the real one for code that imports it afterwards. Where jax-md was
imported first, the real package is used.

Examples:
    >>> from dnet_jax._jax_md import space
    >>> space.periodic_general.__module__
    'jax_md.space'
    >>> import jax_md
    >>> jax_md.interpolate.__name__   # any other submodule: imported on first use
    'jax_md.interpolate'
"""

from __future__ import annotations

import importlib
import importlib.util
import sys


def _register_lazy_package() -> None:
    if "jax_md" in sys.modules:
        return
    spec = importlib.util.find_spec("jax_md")
    if spec is None or spec.submodule_search_locations is None:
        return  # not installed: the import below raises the usual error

    package = importlib.util.module_from_spec(spec)  # __path__ and __spec__, not executed

    def __getattr__(name: str):
        if name.startswith("__"):
            raise AttributeError(name)
        try:
            return importlib.import_module(f"jax_md.{name}")
        except ModuleNotFoundError as err:
            raise AttributeError(f"module 'jax_md' has no attribute {name!r}") from err

    package.__getattr__ = __getattr__
    sys.modules["jax_md"] = package


_register_lazy_package()

from jax_md import energy, minimize, partition, space, util  # noqa: E402

__all__ = ["energy", "minimize", "partition", "space", "util"]
