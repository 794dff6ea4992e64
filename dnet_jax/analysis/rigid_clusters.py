"""Rigid clusters of a network state: how the intact bonds of one kind, *alone*, fall apart
into parts that move as rigid bodies, in the zero-strain geometry with the periodic box held
fixed (the setting of `dnet_jax.analysis.rigidity`, which asks the simpler question: do they bear
load
across the box).

A *floppy mode* is a displacement that stretches no bond: the null space of the compatibility
matrix ``A`` (`rigidity.compatibility_matrix`; with the two uniform translations, always in it
on a fixed periodic box). Two nodes are mutually rigid when no floppy mode changes their
distance, i.e. when the virtual bond between them is orthogonal to every floppy mode. Two bonds
that share a node belong to one rigid cluster exactly when their far ends are mutually rigid
(the angle between them is fixed); rigid clusters are the connected groups of that relation,
and they partition the bonds (a lone bond is a cluster of one). It is the pebble game's answer
(Jacobs and Thorpe, Phys. Rev. Lett. 75, 4051, 1995) computed by a dense rank-revealing QR
instead of by counting, which takes the periodic box and its windings into account with no
special rule: ``O(nodes^3)``, seconds for the sacrificial network of ``N_M = 96^2`` (1,024
nodes), which is what it is for.

A cluster that wraps the box along y is necessary for bearing load along y, not sufficient
(`rigidity` says why).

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

from ..network import SACRIFICIAL, Network
from .rigidity import MAX_DENSE_NODES, compatibility_matrix, dense_columns, nodes_touched, \
    selected_bonds

#: a virtual bond is fixed when its extension under every unit floppy mode is below the null
#: basis' error bound ``eps |A| / r_min`` (``r_min``: the smallest pivot the QR keeps) and below
#: this floor, whichever is larger. Measured on damaged sacrificial networks of N_M = 32^2 to
#: 96^2: fixed pairs come out at 1e-13 or below (1e-15 where the matrix is well conditioned);
#: free ones at 1e-4 and up, except just after the load-bearing path breaks, where soft modes
#: (singular values down to 1e-6) leave free pairs at 1e-10 and up, with the bound at 8e-11
FIXED_FLOOR = 1e-12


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
    sel = selected_bonds(net, intact, kind)
    a_sparse, d, nodes = compatibility_matrix(net, sel)
    index = np.full(net.n_nodes, -1)
    index[nodes] = np.arange(nodes.size)
    i, j = index[np.asarray(net.bonds)[sel]].T     # local node numbers
    a = dense_columns(a_sparse, nodes)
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
    from .observables import percolates

    wraps = np.zeros((sizes.size, 2), bool)
    for c in np.flatnonzero(sizes >= 3):
        part = net.with_intact(label == c)
        wraps[c] = [percolates(part, axis=0), percolates(part, axis=1)]
    return wraps
