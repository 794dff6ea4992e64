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
* :func:`rigid_clusters`: the decomposition of the bonds into rigid clusters. A *floppy mode*
  is a displacement that stretches no bond: the null space of ``A`` (with the two uniform
  translations, always in it on a fixed periodic box). Two nodes are mutually rigid when no
  floppy mode changes their distance, i.e. when the virtual bond between them is orthogonal to
  every floppy mode. Two bonds that share a node belong to one rigid cluster exactly when
  their far ends are mutually rigid (the angle between them is fixed); rigid clusters are the
  connected groups of that relation, and they partition the bonds (a lone bond is a cluster of
  one). It is the pebble game's answer (Jacobs and Thorpe, Phys. Rev. Lett. 75, 4051, 1995)
  computed by a dense rank-revealing QR instead of by counting, which takes the periodic box
  and its windings into account with no special rule: ``O(nodes^3)``, seconds for the
  sacrificial network of ``N_M = 96^2`` (1,024 nodes), which is what it is for.

The two tests answer different questions. A non-zero modulus along y needs a rigid cluster that
wraps the box along y, and a state of self-stress in it: a cluster that is rigid with the box
held fixed but has no redundant bond (isostatic) follows a change of the box's height by a
motion of its own, unstretched. So ``load_bearing > 0`` implies ``spans_y``, not the other way
round (`tests/test_rigidity.py`: on the stored sacrificial network with 30 % of its bonds cut
at random, 9 of 30 states have a rigid cluster across y and 1 of them bears load). For a
stretched sample, load-bearing is the one that matters.

Examples:
    A triangle is one rigid cluster; a square is four hinged bonds; its diagonal makes it one:

    >>> import numpy as np
    >>> from dnet_jax.network import make_network
    >>> square = make_network([[0.1, 0.1], [0.3, 0.1], [0.3, 0.3], [0.1, 0.3]], 10 * np.eye(2),
    ...                       [[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]], l0=2.0, mu=1.0,
    ...                       lam=0.5, kind=0)
    >>> rigid_clusters(square).sizes.tolist()
    [5]
    >>> hinged = rigid_clusters(square, np.array([True, True, True, True, False]))
    >>> hinged.sizes.tolist(), hinged.n_floppy      # floppy: its shear, and its rotation
    ([1, 1, 1, 1], 2)
"""

from __future__ import annotations

import equinox as eqx
import numpy as np

from .network import SACRIFICIAL, Network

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
#: a virtual bond is fixed when its extension under every unit floppy mode is below the null
#: basis' error bound ``eps |A| / r_min`` (``r_min``: the smallest pivot the QR keeps) and below
#: this floor, whichever is larger. Measured on damaged sacrificial networks of N_M = 32^2 to
#: 96^2: fixed pairs come out at 1e-13 or below (1e-15 where the matrix is well conditioned);
#: free ones at 1e-4 and up, except just after the load-bearing path breaks, where soft modes
#: (singular values down to 1e-6) leave free pairs at 1e-10 and up, with the bound at 8e-11
FIXED_FLOOR = 1e-12
#: the most nodes `rigid_clusters` takes by default: its dense QR costs ``O(nodes^3)``
MAX_DENSE_NODES = 6000


def _selected(net: Network, intact, kind):
    intact = np.asarray(net.intact if intact is None else intact, bool)
    sel = intact & np.asarray(net.bond_valid, bool)
    if kind is not None:
        sel &= np.asarray(net.kind) == kind
    return sel


def nodes_touched(net: Network, intact=None, kind: int | None = SACRIFICIAL) -> int:
    """How many nodes the bonds of ``kind`` intact in ``intact`` touch: the size of
    `rigid_clusters`' dense problem (:data:`MAX_DENSE_NODES`)."""
    return int(np.unique(np.asarray(net.bonds)[_selected(net, intact, kind)]).size)


def _bond_vectors(net: Network) -> np.ndarray:
    """Real bond vectors ``(b, 2)`` in the zero-strain positions, each on its reference image,
    computed in float64 on the host whatever JAX's precision."""
    s = np.asarray(net.positions, np.float64)
    b = np.asarray(net.bonds)
    d = s[b[:, 1]] - s[b[:, 0]]
    return (d - np.round(d)) @ np.asarray(net.box, np.float64).T


def _compatibility(net: Network, sel: np.ndarray, weight=None):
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


def _dense_columns(a, nodes: np.ndarray) -> np.ndarray:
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
                 max_nodes: int = 6000) -> float:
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
        >>> from dnet_jax.analysis import percolates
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
    sel = _selected(net, intact, kind)
    if not sel.any():
        return 0.0
    k = np.asarray(net.mu)[sel] / np.asarray(net.l0)[sel]
    w = np.sqrt(k)
    a, d, used = _compatibility(net, sel, w)
    l = np.linalg.norm(d, axis=1)
    s_aff = d[:, 1] ** 2 / l                       # l n_y^2
    u = _least_squares(a, -w * s_aff)
    e = s_aff + (a @ u) / w
    energy, affine = np.sum(k * e**2), np.sum(k * s_aff**2)
    if FLOPPY * affine < energy <= CONFIRM * affine and used.size <= max_nodes:
        # an inexact u only raises the energy (floppy stays floppy); between the two
        # thresholds a soft mode the shift holds back could be hiding a floppy network:
        # decide by a dense least-squares solve, SVD-based, on the nodes the bonds touch
        dense = _dense_columns(a, used)
        u = np.linalg.lstsq(dense, -w * s_aff, rcond=None)[0]
        e = s_aff + (dense @ u) / w
        energy = np.sum(k * e**2)
    if energy <= FLOPPY * affine:
        return 0.0
    return float(energy / abs(np.linalg.det(np.asarray(net.box, float))))


class RigidClusters(eqx.Module):
    """The rigid clusters of a set of bonds (:func:`rigid_clusters`), largest first.

    Attributes:
        label: the cluster of each bond of the network, ``-1`` for bonds not in the set,
            ``(b,)`` int; cluster 0 is the largest.
        sizes: bonds per cluster, ``(k,)`` int, descending.
        wraps: whether each cluster wraps the periodic box along x and along y, ``(k, 2)``
            bool (a lone bond never does).
        n_self_stress: states of self-stress of the set (bonds less the rank of ``A``): the
            redundant bonds, which a load-bearing path needs.
        n_floppy: floppy modes of the set, beyond the two uniform translations (nodes that no
            bond of the set touches are left out); a cluster that does not wrap the box adds
            its rotation.
        margin: the smallest extension of a free pair's virtual bond under a unit floppy
            mode over the largest of a fixed pair's: how clearly the two are told apart (inf
            when one group is empty; the decision is made at the null basis' error bound or
            :data:`FIXED_FLOOR`).
    """

    label: np.ndarray
    sizes: np.ndarray
    wraps: np.ndarray
    n_self_stress: int
    n_floppy: int
    margin: float

    @property
    def largest(self) -> int:
        """Bonds in the largest rigid cluster (0 for an empty set)."""
        return int(self.sizes[0]) if self.sizes.size else 0

    @property
    def spans_y(self) -> bool:
        """Whether a rigid cluster wraps the box along y (the stretch). Necessary for bearing
        load along y, not sufficient (`load_bearing` decides that)."""
        return bool(self.wraps[:, 1].any())


def _null_basis(a: np.ndarray) -> tuple[np.ndarray, float]:
    """Orthonormal basis of the null space of ``a`` (``(r, c)``), ``(c, f)``: the trailing
    columns of the full Q of a column-pivoted QR of ``a^T``, by the rank that its diagonal
    reveals (NumPy's ``matrix_rank`` tolerance); and the basis' error bound
    ``eps |R_11| / |R_kk|`` (``k`` the last pivot kept; ``|R_11|`` estimates ``|a|``)."""
    from scipy.linalg import qr

    if a.shape[0] == 0:
        return np.eye(a.shape[1]), 0.0
    q, r, _ = qr(a.T, mode="full", pivoting=True)
    diag = np.abs(np.diag(r))
    rank = int(np.sum(diag > diag.max() * max(a.shape) * np.finfo(float).eps))
    bound = float(np.finfo(float).eps * diag[0] / diag[rank - 1]) if rank else 0.0
    return q[:, rank:], bound


def _node_pairs(i: np.ndarray, j: np.ndarray):
    """Every pair of bond ends that meet at a node: ``(bond_a, bond_c, far_a, far_c,
    sign_a, sign_c)``, each ``(p,)``; the sign is +1 where the bond points away from the shared
    node. No loop over nodes: ends sorted by node, each end paired with the next ones of its
    node, one pass per offset up to the largest degree."""
    nb = i.size
    node = np.concatenate([i, j])
    far = np.concatenate([j, i])
    bond = np.concatenate([np.arange(nb), np.arange(nb)])
    sign = np.concatenate([np.ones(nb), -np.ones(nb)])
    order = np.argsort(node, kind="stable")
    node, far, bond, sign = node[order], far[order], bond[order], sign[order]
    a_list, c_list = [], []
    degree = np.bincount(node).max() if node.size else 0
    for k in range(1, degree):
        a = np.flatnonzero(node[:-k] == node[k:])
        a_list.append(a)
        c_list.append(a + k)
    a = np.concatenate(a_list) if a_list else np.zeros(0, int)
    c = np.concatenate(c_list) if c_list else np.zeros(0, int)
    return bond[a], bond[c], far[a], far[c], sign[a], sign[c]


def rigid_clusters(net: Network, intact=None, kind: int | None = SACRIFICIAL,
                   max_nodes: int = MAX_DENSE_NODES) -> RigidClusters:
    """The rigid clusters of the bonds of ``kind`` (``None``: all) intact in ``intact``
    (default ``net.intact``), alone, in the zero-strain geometry with the box held fixed
    (see the module docstring for the method).

    Args:
        net: the network; its zero-strain positions fix the geometry (generic: the answer is
            the graph's).
        intact: which bonds are intact, ``(b,)`` bool; default ``net.intact``.
        kind: 0 sacrificial (default), 1 matrix, ``None`` all bonds.
        max_nodes: the most nodes the set may touch; the dense QR costs ``O(nodes^3)`` time
            and ``32 nodes^2`` bytes (a sacrificial network at ``N_M = 128^2``, 1,820 nodes:
            about a minute on one core; ``N_M = 320^2``, 11,378: hours).

    Raises:
        ValueError: if the set touches more than ``max_nodes`` nodes.

    Examples:
        The ring of `dnet_jax.toy`, three bonds in a straight line through the box along y,
        is one cluster that wraps y: the sideways motions of its nodes (two floppy modes
        beyond the translations) leave every distance along the line unchanged to first
        order. Cut once, it is an open straight chain, which the first-order test still
        counts as one cluster (a straight hinge is the non-generic case; generated networks
        have none), and it no longer wraps. A zigzag around the box is four hinged bonds:

        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.network import make_network
        >>> ring = rigid_clusters(toy.ring())
        >>> ring.sizes.tolist(), ring.n_floppy, ring.n_self_stress, ring.spans_y
        ([3], 2, 1, True)
        >>> cut = rigid_clusters(toy.ring(), np.array([True, False, True]))
        >>> cut.sizes.tolist(), cut.spans_y
        ([2], False)
        >>> zigzag = make_network([[0.4, 0.125], [0.6, 0.375], [0.4, 0.625], [0.6, 0.875]],
        ...                       4.0 * np.eye(2), [[0, 1], [1, 2], [2, 3], [3, 0]],
        ...                       l0=np.sqrt(0.8**2 + 1.0), mu=1.0, lam=0.5, kind=0)
        >>> rigid_clusters(zigzag).sizes.tolist()
        [1, 1, 1, 1]
    """
    touched = nodes_touched(net, intact, kind)
    if touched > max_nodes:
        raise ValueError(f"rigid_clusters: the bonds touch {touched} nodes, more than "
                         f"max_nodes = {max_nodes} (dense QR, O(nodes^3)); raise max_nodes "
                         f"or pass fewer bonds")
    sel = _selected(net, intact, kind)
    a_sparse, d, nodes = _compatibility(net, sel)
    index = np.full(net.n_nodes, -1)
    index[nodes] = np.arange(nodes.size)
    i, j = index[np.asarray(net.bonds)[sel]].T     # local node numbers
    a = _dense_columns(a_sparse, nodes)
    basis, bound = _null_basis(a)
    n_floppy = basis.shape[1] - 2 if nodes.size else 0

    ba, bc, fa, fc, sa, sc = _node_pairs(i, j)
    v = d[bc] * sc[:, None] - d[ba] * sa[:, None]     # virtual bond from far_a to far_c
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ext = np.zeros(v.shape[0])
    for start in range(0, v.shape[0], 4096):          # |extension| under each floppy mode
        s = slice(start, start + 4096)
        e = (v[s, :1] * (basis[2 * fc[s]] - basis[2 * fa[s]])
             + v[s, 1:] * (basis[2 * fc[s] + 1] - basis[2 * fa[s] + 1]))
        ext[s] = np.linalg.norm(e, axis=1)
    fixed = ext < max(bound, FIXED_FLOOR)
    free_min = ext[~fixed].min() if (~fixed).any() else np.inf
    fixed_max = ext[fixed].max() if fixed.any() else 0.0
    margin = float(free_min / fixed_max) if fixed_max > 0 else float("inf")

    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(fixed.sum()), (ba[fixed], bc[fixed])), shape=(i.size,) * 2)
    _, comp = connected_components(graph, directed=False)
    sizes = np.bincount(comp) if comp.size else np.zeros(0, int)
    order = np.argsort(-sizes, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    label = np.full(net.n_bonds, -1)
    label[sel] = rank[comp]
    sizes = sizes[order]
    n_self_stress = i.size - (2 * nodes.size - basis.shape[1])
    return RigidClusters(label=label, sizes=sizes, wraps=_windings(net, label, sizes),
                         n_self_stress=int(n_self_stress), n_floppy=int(n_floppy),
                         margin=margin)


def _windings(net: Network, label: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Whether each cluster of ``label`` wraps the box along x and y, ``(k, 2)`` bool; only
    clusters of three bonds or more are tested (fewer cannot close a cycle)."""
    from .analysis import percolates

    wraps = np.zeros((sizes.size, 2), bool)
    for c in np.flatnonzero(sizes >= 3):
        part = net.with_intact(label == c)
        wraps[c] = [percolates(part, axis=0), percolates(part, axis=1)]
    return wraps
