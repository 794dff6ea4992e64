"""Linear response of a network state: moduli, the strain response, removal responses, the stress
propagator, implicit gradients.

`linear` (moduli, `strain_response`, `equilibrate`) is re-exported here; `bond_removal`,
`propagator` and `implicit` are imported by name.
"""

from .linear import (  # noqa: F401
    PRECONDITIONERS, CGSettings, LinearSolve, block_jacobi, cg_solve, hvp_fn, preconditioner,
    Moduli, newton_refine, newton_polish, EQUILIBRATE_FIRE_TOL, EQUILIBRATE_FIRE_STEPS,
    equilibrate, affine_force, strain_response, moduli, moduli_jit, modulus_report)

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
