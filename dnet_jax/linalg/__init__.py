"""Sparse linear algebra of a network state: the exact tangent stiffness on a fixed pattern
(`tangent`), CHOLMOD factors with Woodbury updates for broken bonds (`factor`), and conjugate
gradients on Hessian-vector products with block-Jacobi or factor preconditioners (`cg`)."""
