"""Analysis of runs and tables: failure observables (`observables`), a run's one-row summary
(`summary`), re-exported here with the table statistics of `stats`; `damage`, `rigidity`,
`rigid_clusters` by name.
"""

from .observables import (  # noqa: F401
    UNUSED_PARAMETERS, curve_error, extrapolate, fit_line, seed_means, select, standard_error,
    with_modulus_share, curves, intact_counts, failure, percolates, localisation,
    decay_exponent, tangent_modulus)
from .summary import progress, stop_reason, summarise, summary_columns  # noqa: F401

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
