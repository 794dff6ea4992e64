"""Bond breaking: over-threshold detection and the cascade rules (`CASCADE_RULES`).

`rules` holds detection, `CascadeResult` and the quasistatic and ``all`` rules; `overdamped` the
authors' overdamped rule. Everything is re-exported here.
"""

from .rules import (  # noqa: F401
    load_ratio, over_threshold, most_strained, CascadeResult, quasistatic_cascade, work_counts,
    all_cascade)
from .overdamped import (  # noqa: F401
    OVERDAMPED_SCHEMES, RKC_MAX_STAGES, overdamped_cascade)

CASCADE_RULES = {"quasistatic": quasistatic_cascade, "all": all_cascade,
                 "overdamped": overdamped_cascade}
"""The cascade rules by name (`scenes.parts.Cascade.rule`)."""

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
