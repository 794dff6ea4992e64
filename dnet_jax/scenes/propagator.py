"""The stress propagator scene (the paper's Fig. 3): measure the propagator of a network and
write it to a file. The measurement itself is the library module `dnet_jax.response.propagator`
(origins, binning, linear and nonlinear changes, maps; its docstring explains the method);
the file layout is `io.write_propagator` (schema ``dnet_jax.response.propagator/1``).

Examples (not run here: a propagator takes seconds)::

    from dnet_jax.scenes.propagator import PropagatorSettings, measure_to_file
    result = measure_to_file(net, PropagatorSettings(n_origins=200), "prop.h5")
"""

from __future__ import annotations

from ..io import write_propagator
from ..network import Network
from ..response.propagator import PropagatorSettings, propagator

__all__ = ["PropagatorSettings", "measure_to_file", "propagator"]


def measure_to_file(net: Network, settings: PropagatorSettings, path: str,
                    source: str = "") -> dict:
    """The propagator of ``net`` (`propagator.propagator`), written to ``path``
    (`io.write_propagator`, atomically); returns the result.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import io, toy
        >>> from dnet_jax.response.propagator import PropagatorSettings
        >>> net = toy.double_network()   # the stored N_M = 400 double network

        >>> path = os.path.join(tempfile.mkdtemp(), "prop.h5")
        >>> out = measure_to_file(net, PropagatorSettings(n_origins=20, half_width=2), path)
        >>> out["n_origins"], out["dsigma_sb"].shape, os.path.exists(path)   # all 16 that qualify
        (16, (5, 5), True)
        >>> p = out["dsigma_sb"]       # rows: y = -2 .. 2, columns: x = -2 .. 2
        >>> bool(p[2, 1] > 0 and p[2, 3] > 0), bool(p[1, 2] < 0 and p[3, 2] < 0)
        (True, True)

        The neighbours beside the cut bond (along x) take on stress; those above and below
        it (along y, the stretch) are relieved of it (the paper's Fig. 3).
    """
    result = propagator(net, settings)
    write_propagator(path, result, settings, source)
    return result
