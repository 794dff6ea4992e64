"""Rigidity of a network state: whether the intact bonds of one kind, *alone*, bear load across
the periodic box, and how they fall apart into rigid clusters.

Connectivity (`analysis.percolates`) is the wrong test for a spring network: a chain of bonds
joined by free hinges connects the box and carries nothing. What carries load is a *rigid*
cluster that wraps the box: rigidity percolation. Both tests here work in the zero-strain
(stress-free) geometry of the network, with the periodic box held fixed (the protocol deforms
the box; it does not let it relax), and both are linear algebra on the *compatibility matrix*
``A`` (one row per bond, ``A u`` = the bonds' extensions to first order in the node
displacements ``u``, shape ``(bonds, 2 nodes)``):

* :func:`load_bearing`: the uniaxial modulus ``C_yyyy`` of the bonds alone, a sparse
  least-squares problem (sparse LU factorisations, refined; by a dense
  solve where the answer falls between the floppy threshold and 1e4 times it, where a soft
  mode of a network about to lose rigidity could be hiding). Exactly zero when nothing rigid
  spans the box along y.
* `dnet_jax.analysis.rigid_clusters.rigid_clusters`: the decomposition of the bonds into rigid
  clusters (the pebble game's answer by a dense rank-revealing QR; that module explains it).

The two tests answer different questions. A non-zero modulus along y needs a rigid cluster that
wraps the box along y, and a state of self-stress in it: a cluster that is rigid with the box
held fixed but has no redundant bond (isostatic) follows a change of the box's height by a
motion of its own, unstretched. So ``load_bearing > 0`` implies ``spans_y``, not the other way
round (`tests/test_rigidity.py`: on the stored sacrificial network with 30 % of its bonds cut
at random, 9 of 30 states have a rigid cluster across y and 1 of them bears load). For a
stretched sample, load-bearing is the one that matters.

The helpers both share (the bonds a test takes, the compatibility matrix) are public here.
"""

from __future__ import annotations

import numpy as np

from ..network import SACRIFICIAL, Network

#: the relaxed energy's fraction of the affine one (`load_bearing`) below which a network is
#: floppy: the sparse solve's residual is at round-off, so a floppy network's comes out at
#: 1e-20 or below
FLOPPY = 1e-10
#: between FLOPPY and this fraction of the affine energy the sparse solve's answer is checked
#: by a dense one (`load_bearing`); just before the loss of rigidity a load-bearing network's
#: is 1e-3 to 1e-4, just after a floppy one's 1e-20 or below (N_M = 128^2)
CONFIRM = 1e-6
#: the shifts of the floppy modes in `load_bearing`'s two sparse solves (normal equations,
#: augmented system), relative to the largest diagonal of ``A^T A``
SHIFT_NORMAL = 1e-12
SHIFT_AUGMENTED = 1e-20
#: the most nodes the dense solves take by default (`rigid_clusters.rigid_clusters`, the check
#: in `load_bearing`): its dense QR costs ``O(nodes^3)``
MAX_DENSE_NODES = 6000


def selected_bonds(net: Network, intact=None, kind: int | None = SACRIFICIAL) -> np.ndarray:
    """Which bonds a test takes: valid, intact in ``intact`` (default ``net.intact``) and of
    ``kind`` (``None``: all), ``(b,)`` bool."""
    intact = np.asarray(net.intact if intact is None else intact, bool)
    sel = intact & np.asarray(net.bond_valid, bool)
    if kind is not None:
        sel &= np.asarray(net.kind) == kind
    return sel


def nodes_touched(net: Network, intact=None, kind: int | None = SACRIFICIAL) -> int:
    """How many nodes the bonds of ``kind`` intact in ``intact`` touch: the size of
    `rigid_clusters.rigid_clusters`' dense problem (:data:`MAX_DENSE_NODES`)."""
    return int(np.unique(np.asarray(net.bonds)[selected_bonds(net, intact, kind)]).size)


def _bond_vectors(net: Network) -> np.ndarray:
    """Real bond vectors ``(b, 2)`` in the zero-strain positions, each on its reference image,
    computed in float64 on the host whatever JAX's precision."""
    s = np.asarray(net.positions, np.float64)
    b = np.asarray(net.bonds)
    d = s[b[:, 1]] - s[b[:, 0]]
    return (d - np.round(d)) @ np.asarray(net.box, np.float64).T


def compatibility_matrix(net: Network, sel: np.ndarray, weight=None):
    """The compatibility matrix of the bonds ``sel`` selects, ``A u`` = their extensions to
    first order in the node displacements ``u`` (``(2 n,)``, x and y of each node), times
    ``weight`` per bond if given: sparse CSR ``(bonds, 2 n)``; with the bond vectors
    ``(bonds, 2)`` (`_bond_vectors`) and the nodes the bonds touch."""
    from scipy.sparse import coo_matrix

    d = _bond_vectors(net)[sel]
    nrm = d / np.linalg.norm(d, axis=1)[:, None]
    if weight is not None:
        nrm = nrm * weight[:, None]
    i, j = np.asarray(net.bonds)[sel].T
    rows = np.repeat(np.arange(i.size), 4)
    cols = np.stack([2 * j, 2 * j + 1, 2 * i, 2 * i + 1], 1).ravel()
    vals = np.concatenate([nrm, -nrm], 1).ravel()
    a = coo_matrix((vals, (rows, cols)), shape=(i.size, 2 * net.n_nodes)).tocsr()
    return a, d, np.unique(np.stack([i, j]))


def dense_columns(a, nodes: np.ndarray) -> np.ndarray:
    """The columns of ``a`` of ``nodes`` (x and y of each, in that order), dense."""
    return a[:, np.stack([2 * nodes, 2 * nodes + 1], 1).ravel()].toarray()


def _refined(system, rhs: np.ndarray, passes: int, residual) -> tuple[np.ndarray, float]:
    """Solve ``system x = rhs`` by one sparse LU (SciPy ``splu``) and ``passes`` passes of
    iterative refinement; the pass whose ``residual(x)`` is least, and that residual
    (``(None, inf)`` where the factorisation finds the system singular)."""
    from scipy.sparse.linalg import splu

    try:
        lu = splu(system.tocsc())
    except RuntimeError:        # "Factor is exactly singular"
        return None, np.inf
    x, best, least = np.zeros(rhs.size), None, np.inf
    for _ in range(passes):
        x = x + lu.solve(rhs - system @ x)
        r = residual(x)
        if r < least:
            best, least = x.copy(), r
    return best, least


def _least_squares(a, b: np.ndarray) -> np.ndarray:
    """``u`` minimising ``|a u - b|`` for a sparse, rank-deficient ``a`` (floppy modes), by
    two sparse direct solves, of which the one with the lesser residual is kept (any ``u``
    bounds the least residual from above, so the better of two is never worse than either):

    * the normal equations ``(A^T A + delta I) u = A^T b``, ``delta`` = :data:`SHIFT_NORMAL`
      times the largest diagonal (symmetric positive definite: always factorises; resolves
      singular values down to about ``sqrt(delta)``, 1e-6);
    * the augmented system ``[[I, A], [A^T, -delta I]] [r; u] = [b; 0]``, ``delta`` =
      :data:`SHIFT_AUGMENTED` times it, which does not square the condition number and
      resolves soft modes to 1e-10 (on a near-singular system its refinement can drift or
      the factorisation fail; then the first stands).

    The floppy modes never enter: ``A^T b`` is orthogonal to them."""
    import scipy.sparse as sp

    m, n = a.shape
    normal = (a.T @ a).tocsc()
    scale = float(normal.diagonal().max())

    def residual_u(u):
        r = b - a @ u
        return float(r @ r)

    u, least = _refined(normal + SHIFT_NORMAL * scale * sp.identity(n), a.T @ b, 2,
                        residual_u)
    augmented = sp.bmat([[sp.identity(m), a], [a.T, -SHIFT_AUGMENTED * scale * sp.identity(n)]])
    x, least_aug = _refined(augmented, np.concatenate([b, np.zeros(n)]), 4,
                            lambda x: residual_u(x[m:]))
    return x[m:] if least_aug < least else u


def load_bearing(net: Network, intact=None, kind: int | None = SACRIFICIAL,
                 max_nodes: int = MAX_DENSE_NODES) -> float:
    """Uniaxial modulus ``C_yyyy = dSigma_yy/deps_yy`` (units of ``mu_s``; ``x`` held fixed)
    of the bonds of ``kind`` (``None``: all) that are intact in ``intact`` (default
    ``net.intact``), alone, at the network's zero-strain positions (taken as stress-free, as
    a generated network is). It is 0.0 exactly when they are floppy along y: no rigid
    cluster spans the box along the stretch.

    A uniaxial strain ``eps`` along y extends bond ``b`` by ``eps (s_b + q_b . u)`` to first
    order, with ``s_b = l_b n_y^2`` its affine part and ``u`` the non-affine displacement per
    unit strain, which minimises the energy ``1/2 eps^2 sum_b k_b (s_b + q_b . u)^2``: a
    sparse linear least-squares problem, solved by sparse LU factorisations and iterative
    refinement (`_least_squares`: the better of the normal equations and the augmented
    system; host-side; exact where floppy modes make the Hessian singular). 0.1 to 0.2 s
    for the sacrificial network of N_M = 128^2, where SciPy's LSQR took 5 s and left floppy
    states at 1e-15 of the affine energy (this: 1e-20) and one at above 1e-6 (this: 2e-11;
    exactly floppy by the dense solve). At the minimum ``A C_yyyy = sum_b k_b e_b^2 =
    sum_b k_b e_b l_b n_y^2`` (``e_b`` the relaxed extensions): the energy and the Kirkwood
    stress agree, and the modulus is never negative. It is reported as 0 below
    :data:`FLOPPY` times the affine energy. Between that and :data:`CONFIRM` times it, where
    a soft mode held back by the shift could be hiding a floppy network (an inexact solve
    only ever raises the energy), the answer is taken from a dense least-squares solve
    instead (SVD, ``O(nodes^3)``, 35 s at 128^2; skipped above ``max_nodes`` nodes, where the
    sparse answer stands). (The protocol's area-preserving stretch also compresses x: a
    cluster that spans the box along x only resists that, and its ``dSigma_yy/deps`` can be
    negative; the uniaxial modulus does not see it.)

    Examples:
        A zigzag chain wraps the box along y: it is connected across (it percolates) and
        bears no load (it straightens without stretching a bond). The ring of
        `dnet_jax.toy` bears ``k / L = 1/3`` until a bond is cut:

        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.analysis.observables import percolates
        >>> from dnet_jax.network import make_network
        >>> zigzag = make_network([[0.4, 0.125], [0.6, 0.375], [0.4, 0.625], [0.6, 0.875]],
        ...                       4.0 * np.eye(2), [[0, 1], [1, 2], [2, 3], [3, 0]],
        ...                       l0=np.sqrt(0.8**2 + 1.0), mu=1.0, lam=0.5, kind=0)
        >>> percolates(zigzag), load_bearing(zigzag)
        (True, 0.0)
        >>> ring = toy.ring()
        >>> round(load_bearing(ring), 9), load_bearing(ring, np.array([True, False, True]))
        (0.333333333, 0.0)
    """
    sel = selected_bonds(net, intact, kind)
    if not sel.any():
        return 0.0
    k = np.asarray(net.mu)[sel] / np.asarray(net.l0)[sel]
    w = np.sqrt(k)
    a, d, used = compatibility_matrix(net, sel, w)
    l = np.linalg.norm(d, axis=1)
    s_aff = d[:, 1] ** 2 / l                       # l n_y^2
    u = _least_squares(a, -w * s_aff)
    e = s_aff + (a @ u) / w
    energy, affine = np.sum(k * e**2), np.sum(k * s_aff**2)
    if FLOPPY * affine < energy <= CONFIRM * affine and used.size <= max_nodes:
        # an inexact u only raises the energy (floppy stays floppy); between the two
        # thresholds a soft mode the shift holds back could be hiding a floppy network:
        # decide by a dense least-squares solve, SVD-based, on the nodes the bonds touch
        dense = dense_columns(a, used)
        u = np.linalg.lstsq(dense, -w * s_aff, rcond=None)[0]
        e = s_aff + (dense @ u) / w
        energy = np.sum(k * e**2)
    if energy <= FLOPPY * affine:
        return 0.0
    return float(energy / abs(np.linalg.det(np.asarray(net.box, float))))

