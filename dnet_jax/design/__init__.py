"""Stiffness-versus-toughness design: the differentiable surrogate (`surrogate`) and the optax
design study (`study`, re-exported here).
"""

from .study import (  # noqa: F401
    FEATURES, matrix_features, Design, Objectives, objectives, DesignSettings, optimise,
    pareto_front)

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
