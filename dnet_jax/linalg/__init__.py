"""Sparse linear algebra of a network state: the exact tangent stiffness on a fixed pattern
(`tangent`), CHOLMOD factors with Woodbury updates for broken bonds (`factor`), and conjugate
gradients on Hessian-vector products with block-Jacobi or factor preconditioners (`cg`)."""

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
