"""All plotting lives here (one package, three modules by subject). Every function takes
``ax=None`` (or ``axes=None``) and returns what it drew on.

- `plot.runs`: one network and one run: `network` (the paper's Fig. 1 colours),
  `stress_strain` (Fig. 2 with its parts), `cascade_sizes`, `fig2`, `snapshot`, `run_figures`,
  `run_sheet`, `cycles` and `cycle_run` (a cyclic test's loops).
- `plot.response`: the linear response: `propagator_map`, `propagator_profile`,
  `propagator_decay` (Fig. 3), `modulus_ratio` (Fig. 4e, f), `design_front`.
- `plot.sweeps`: sweep tables and many runs: `failure_vs`, `failure_panels` (Fig. 4),
  `finite_size`, `cascade_ccdf`, `rigid_fraction`, `damage_curves`.

Everything is imported here, so ``dnet_jax.plot.network(...)`` is the way to call it.
matplotlib is imported lazily, inside the functions, so the numerical core runs without it.

Examples:
    >>> import numpy as np
    >>> from dnet_jax import plot
    >>> eps = np.linspace(0.0, 1.0, 11)
    >>> ax = plot.stress_strain(eps, eps * (1 - eps))      # one curve and its maximum
    >>> ax.get_xlabel().startswith("strain"), len(ax.lines)
    (True, 2)
"""

from ._common import COLORS
from .response import (design_front, modulus_ratio, propagator_decay, propagator_map,
                       propagator_profile)
from .runs import (cascade_sizes, cycle_run, cycles, fig2, network, run_figures, run_sheet,
                   snapshot, stress_strain)
from .sweeps import (LABELS, cascade_ccdf, damage_curves, failure_panels, failure_vs,
                     finite_size, rigid_fraction)

__all__ = ["COLORS", "LABELS", "cascade_ccdf", "cascade_sizes", "cycle_run", "cycles",
           "damage_curves", "design_front",
           "failure_panels", "failure_vs", "fig2", "finite_size", "modulus_ratio", "network",
           "propagator_decay", "propagator_map", "propagator_profile", "rigid_fraction",
           "run_figures", "run_sheet", "snapshot", "stress_strain"]

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
