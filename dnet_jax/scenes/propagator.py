"""The stress propagator scene (the paper's Fig. 3): measure the propagator of a network and
write it to a file. The measurement itself is the library module `dnet_jax.propagator`
(origins, binning, linear and nonlinear changes, maps; its docstring explains the method);
the file layout is `io.write_propagator` (schema ``dnet_jax.propagator/1``).

Examples (not run here: a propagator takes seconds)::

    from dnet_jax.scenes.propagator import PropagatorSettings, measure_to_file
    result = measure_to_file(net, PropagatorSettings(n_origins=200), "prop.h5")
"""

from __future__ import annotations

from ..io import write_propagator
from ..network import Network
from ..propagator import PropagatorSettings, propagator

__all__ = ["PropagatorSettings", "measure_to_file", "propagator"]


def measure_to_file(net: Network, settings: PropagatorSettings, path: str,
                    source: str = "") -> dict:
    """The propagator of ``net`` (`propagator.propagator`), written to ``path``
    (`io.write_propagator`, atomically); returns the result."""
    result = propagator(net, settings)
    write_propagator(path, result, settings, source)
    return result
