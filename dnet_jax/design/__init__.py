"""Stiffness-versus-toughness design: the differentiable surrogate (`surrogate`) and the optax
design study (`study`, re-exported here).
"""

from .study import (  # noqa: F401
    FEATURES, matrix_features, Design, Objectives, objectives, DesignSettings, optimise,
    pareto_front)
