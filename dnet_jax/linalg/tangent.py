"""The exact sparse tangent stiffness of the masked spring energy, on a fixed pattern.

The Hessian of the network energy with respect to real node displacements is a sum of 2x2 bond
blocks. A bond of spring constant ``k = mu / l0``, length ``l``, unit vector ``e`` and tension
force ``f = k (l - l0)`` contributes

    K_b = k e e^T + (f / l) (I - e e^T)

to the diagonal blocks of both its nodes and ``-K_b`` to the off-diagonal pair: the first term
is the axial stiffness, the second the geometric (tension) term, negative for a compressed
bond. A broken or padding bond has ``k = 0`` and contributes zeros, so the *pattern* of the
matrix (which entries may be non-zero) depends on the bond list only and never changes when
bonds break: one symbolic analysis (fill-reducing ordering) serves a whole run.

The matrix acts on the ``2 n`` degrees of freedom ``(x_0, y_0, x_1, y_1, ...)`` (the row-major
flattening of an ``(n, 2)`` displacement). It is stored as coordinate (COO) triplets of its
upper triangle, 10 per bond (3 + 3 entries of the two diagonal blocks, 4 of the off-diagonal
block) plus ``2 n`` diagonal entries that carry an optional shift; duplicates are summed, the
convention of CHOLMOD and of ``scipy.sparse.coo_matrix``. Everything is built in JAX from the
network's arrays, so it jits, vmaps and has a static size.

``psd=True`` keeps only the tensile part of the geometric term (``max(f, 0)``): a sum of
positive semidefinite blocks, hence PSD whatever the state, and positive definite after a shift.
The Newton relaxer (:mod:`dnet_jax.minimise.newton`) factorises that matrix and uses it to
precondition
conjugate gradients on the exact Hessian, which is how it never asks a Cholesky factorisation
of an indefinite matrix.

Examples:
    >>> import jax, numpy as np
    >>> jax.config.update("jax_enable_x64", True)
    >>> from dnet_jax.network import make_network
    >>> net = make_network([[0.1, 0.5], [0.4, 0.5]], np.eye(2) * 2.0, [[0, 1]], 0.5, 1.0, 0.5, 0)
    >>> rows, cols = coo_pattern(net)
    >>> vals = tangent_values(net, net.positions, net.box)
    >>> np.asarray(dense(rows, cols, vals, 4)[0])   # k = mu / l0 = 2 along x
    array([ 2.,  0., -2.,  0.])
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ..energy import bond_vectors, spring_constants
from ..network import Network


def bond_blocks(net: Network, positions, box, psd: bool = False,
                compression: float = 1.0) -> Float[Array, "b 2 2"]:
    """Each bond's 2x2 stiffness block ``k e e^T + (f / l)(I - e e^T)``, shape ``(b, 2, 2)``.

    ``psd=True`` drops the geometric term of compressed bonds (``f < 0``); otherwise it is
    weighted by ``compression`` (1: the exact tangent). Broken and padding bonds give zero
    blocks.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> from dnet_jax.loading import strained_box
        >>> np.asarray(bond_blocks(net, net.positions, net.box)).round(6).tolist()   # k e e^T
        [[[0.0, 0.0], [0.0, 1.666667]]]
        >>> b = bond_blocks(net, net.positions, strained_box(net.box, 0.1))   # + (f / l) e_x e_x
        >>> np.asarray(b).round(6).tolist()
        [[[0.151515, 0.0], [0.0, 1.666667]]]
    """
    d = bond_vectors(net, positions, box)
    l = jnp.linalg.norm(d, axis=-1)
    safe_l = jnp.where(l > 0, l, 1.0)
    e = d / safe_l[:, None]
    k = spring_constants(net)
    g = k * (l - net.l0) / safe_l
    g = jnp.maximum(g, 0.0) + (0.0 if psd else compression) * jnp.minimum(g, 0.0)
    ee = e[:, :, None] * e[:, None, :]
    return k[:, None, None] * ee + g[:, None, None] * (jnp.eye(2, dtype=d.dtype) - ee)


_DIAG = ((0, 0), (0, 1), (1, 1))          # upper triangle of a diagonal 2x2 block
_OFF = ((0, 0), (0, 1), (1, 0), (1, 1))   # all of an off-diagonal block


def coo_pattern(net: Network) -> tuple[Int[Array, " nnz"], Int[Array, " nnz"]]:
    """Row and column indices (int32) of the upper-triangle COO triplets, ``nnz = 10 b + 2 n``.

    The order is: per bond the 3 entries of node i's block, the 3 of node j's, the 4 of the
    coupling block (oriented so that row <= column), then the ``2 n`` diagonal entries.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> rows, cols = coo_pattern(net)
        >>> len(rows)                              # 10 per bond + 2 per node
        14
        >>> bool((rows <= cols).all())             # the upper triangle
        True
    """
    i, j = net.bonds[:, 0], net.bonds[:, 1]
    lo, hi = jnp.minimum(i, j), jnp.maximum(i, j)
    rows, cols = [], []
    for node in (i, j):
        for a, c in _DIAG:
            rows.append(2 * node + a)
            cols.append(2 * node + c)
    for a, c in _OFF:
        rows.append(2 * lo + a)
        cols.append(2 * hi + c)
    rows = jnp.stack(rows, axis=1).reshape(-1)
    cols = jnp.stack(cols, axis=1).reshape(-1)
    diag = jnp.arange(2 * net.n_nodes, dtype=rows.dtype)
    return (jnp.concatenate([rows, diag]).astype(jnp.int32),
            jnp.concatenate([cols, diag]).astype(jnp.int32))


def tangent_values(net: Network, positions, box, psd: bool = False,
                   shift=0.0, compression: float = 1.0) -> Float[Array, " nnz"]:
    """COO values on :func:`coo_pattern`: the tangent stiffness plus ``shift`` times the identity.

    Args:
        net: the network (broken bonds give zeros).
        positions: fractional positions, shape ``(n, 2)``.
        box: the box, shape ``(2, 2)``.
        psd: keep only the tensile geometric term (a PSD matrix).
        shift: added to every diagonal entry (stress units / length); a scalar or shape
            ``(2 n,)``.
        compression: weight of the compressed bonds' (negative) geometric term when not
            ``psd`` (1: exact).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> rows, cols = coo_pattern(net)
        >>> vals = tangent_values(net, net.positions, net.box)
        >>> K = (np.asarray(dense(rows, cols, vals, 4)) + 0.0).round(6)   # dof x0 y0 x1 y1
        >>> K[1].tolist(), K[3].tolist(), bool((K[[0, 2]] == 0).all())   # k = 1 / 0.6 along y
        ([0.0, 1.666667, 0.0, -1.666667], [0.0, -1.666667, 0.0, 1.666667], True)
    """
    kb = bond_blocks(net, positions, box, psd, compression)
    i, j = net.bonds[:, 0], net.bonds[:, 1]
    swap = i > j  # the coupling block is stored as (lo, hi): transpose it when i > j
    kt = jnp.where(swap[:, None, None], jnp.swapaxes(kb, 1, 2), kb)
    vals = [kb[:, a, c] for a, c in _DIAG] * 2 + [-kt[:, a, c] for a, c in _OFF]
    vals = jnp.stack(vals, axis=1).reshape(-1)
    diag = jnp.broadcast_to(jnp.asarray(shift, vals.dtype), (2 * net.n_nodes,))
    return jnp.concatenate([vals, diag])


def diagonal(net: Network, positions, box, psd: bool = False) -> Float[Array, " n2"]:
    """The matrix diagonal, shape ``(2 n,)`` (its scale sets the relative shift).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> np.asarray(diagonal(net, net.positions, net.box)).round(6).tolist()
        [0.0, 1.666667, 0.0, 1.666667]
    """
    kb = bond_blocks(net, positions, box, psd)
    n = net.n_nodes
    dd = jnp.stack([kb[:, 0, 0], kb[:, 1, 1]], axis=1)
    out = (jax.ops.segment_sum(dd, net.bonds[:, 0], n)
           + jax.ops.segment_sum(dd, net.bonds[:, 1], n))
    return out.reshape(-1)


def dense(rows, cols, vals, n_dof: int) -> Float[Array, "m m"]:
    """The full symmetric matrix of upper-triangle COO triplets (small systems, tests).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> rows, cols = coo_pattern(net)
        >>> K = dense(rows, cols, tangent_values(net, net.positions, net.box, shift=1.0), 4)
        >>> bool(np.allclose(K, K.T)), np.asarray(np.diag(K)).round(6).tolist()
        (True, [1.0, 2.666667, 1.0, 2.666667])
    """
    upper = jnp.zeros((n_dof, n_dof), vals.dtype).at[rows, cols].add(vals)
    return upper + jnp.triu(upper, 1).T


def to_scipy(rows, cols, vals, n_dof: int):
    """The full symmetric matrix as ``scipy.sparse.csc_matrix`` (host side).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> rows, cols = coo_pattern(net)
        >>> K = to_scipy(rows, cols, tangent_values(net, net.positions, net.box), 4)
        >>> K.shape, K.format, round(float(K[1, 3]), 6)
        ((4, 4), 'csc', -1.666667)
    """
    import numpy as np
    import scipy.sparse as sp

    r, c, v = (np.asarray(x) for x in (rows, cols, vals))
    upper = sp.coo_matrix((v, (r, c)), shape=(n_dof, n_dof)).tocsc()
    return (upper + sp.triu(upper, 1).T).tocsc()
