"""Host-side checks and counts on a network's arrays, with numpy alone.

`validate` (is a network well formed?), `coordination` (z, rattlers) and `intact_counts` read
only the arrays a `network.Network` holds, as attributes, so they work on a `Network` and on
the plain arrays of a file (`io.files.read_arrays`), which is what lets ``dnet info net.h5``
answer without importing JAX. The bond kinds are defined here: 0 for a sacrificial bond, 1 for
a matrix bond (`network` re-exports them with the functions).

Examples:
    >>> import numpy as np
    >>> from types import SimpleNamespace
    >>> arrays = dict(positions=np.array([[0.1, 0.1], [0.4, 0.1]]), box=np.eye(2),
    ...               bonds=np.array([[0, 1]]), l0=np.array([0.3]), mu=np.ones(1),
    ...               lam=np.full(1, 0.5), kind=np.zeros(1, int), intact=np.ones(1, bool),
    ...               bond_valid=np.ones(1, bool), node_valid=np.ones(2, bool),
    ...               in_sacrificial=np.ones(2, bool), in_matrix=np.zeros(2, bool))
    >>> net = validate(SimpleNamespace(**arrays))
    >>> intact_counts(net), coordination(net)["z_s"]
    ((1, 0), 1.0)
"""

from __future__ import annotations

import numpy as np

SACRIFICIAL = 0
MATRIX = 1
KIND_NAMES = {SACRIFICIAL: "sacrificial", MATRIX: "matrix"}
NETWORK_TYPES = ("double", "single-s", "single-m", "double-m")
"""The networks `generate.NetworkSpec` builds (``network``): the double network, its
sacrificial network alone, an unpinned matrix packing, the double network's own matrix."""


def _active(net) -> np.ndarray:
    """Bonds that carry load: valid and intact (`Network.active`, from the arrays alone)."""
    return np.asarray(net.intact) & np.asarray(net.bond_valid)


def validate(net):
    """Check that ``net`` is a well-formed network (host-side); returns it unchanged.

    Shapes agree (``n`` nodes, ``b`` bonds, a ``(2, 2)`` box with finite entries and positive
    area); node positions are finite fractional coordinates in ``[0, 1]``; every valid bond
    joins two distinct valid nodes with indices in ``[0, n)``, has finite ``l0``, ``mu``,
    ``lam`` > 0 and a kind of 0 or 1; no pair of nodes is joined twice by bonds of one kind (a
    sacrificial and a matrix bond may share a pair: both networks hold the shared nodes).
    Padding entries (``node_valid`` / ``bond_valid`` False) are not checked. A failure is a
    ``ValueError`` naming the field and the first offending index.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.1, 0.1], [0.4, 0.1]], np.eye(2), [[0, 1]], 0.3, 1.0, 0.5, 0)
        >>> validate(net) is net
        True
        >>> validate(make_network([[0.1, 0.1], [0.4, 0.1]], np.eye(2), [[0, 1], [1, 0]],
        ...                       0.3, 1.0, 0.5, 0))
        Traceback (most recent call last):
        ...
        ValueError: bonds: bond 1 joins nodes (1, 0) again (bond 0, same kind)
    """
    a = {f: np.asarray(getattr(net, f)) for f in ("positions", "box", "bonds", "l0", "mu",
                                                  "lam", "kind", "intact", "bond_valid",
                                                  "node_valid", "in_sacrificial", "in_matrix")}
    if a["positions"].ndim != 2 or a["positions"].shape[1] != 2:
        raise ValueError(f"positions: shape must be (n, 2), got {a['positions'].shape}")
    if a["bonds"].ndim != 2 or a["bonds"].shape[1] != 2:
        raise ValueError(f"bonds: shape must be (b, 2), got {a['bonds'].shape}")
    n, b = a["positions"].shape[0], a["bonds"].shape[0]
    for f, size, of in (("l0", b, "bonds"), ("mu", b, "bonds"), ("lam", b, "bonds"),
                        ("kind", b, "bonds"), ("intact", b, "bonds"), ("bond_valid", b, "bonds"),
                        ("node_valid", n, "positions"), ("in_sacrificial", n, "positions"),
                        ("in_matrix", n, "positions")):
        if a[f].shape != (size,):
            raise ValueError(f"{f}: shape must be ({size},) to match {of}, got {a[f].shape}")
    box = a["box"]
    with np.errstate(over="ignore"):
        area = np.linalg.det(box) if box.shape == (2, 2) else 0.0
    if box.shape != (2, 2) or not np.all(np.isfinite(box)) or not area > 0:
        raise ValueError(f"box: must be a finite (2, 2) matrix of positive area, got "
                         f"{box.tolist()}")

    def first(bad, field, what):
        if np.any(bad):
            i = int(np.flatnonzero(bad)[0])
            raise ValueError(f"{field}: {what} at index {i}")

    nodes = a["node_valid"].astype(bool)
    pos = a["positions"]
    first(nodes & ~np.all(np.isfinite(pos), axis=1), "positions", "not finite")
    first(nodes & np.any((pos < 0) | (pos > 1), axis=1), "positions",
          "outside the box (fractional coordinates must lie in [0, 1])")
    valid = a["bond_valid"].astype(bool)
    ij = a["bonds"].astype(np.int64)
    first(valid & np.any((ij < 0) | (ij >= n), axis=1), "bonds", f"node index outside [0, {n})")
    first(valid & ~nodes[np.clip(ij, 0, max(n - 1, 0))].all(axis=1), "bonds",
          "endpoint is a padding node")
    first(valid & (ij[:, 0] == ij[:, 1]), "bonds", "a bond joins a node to itself")
    for f in ("l0", "mu", "lam"):
        first(valid & ~(np.isfinite(a[f]) & (a[f] > 0)), f, "must be finite and > 0")
    first(valid & ~np.isin(a["kind"], (SACRIFICIAL, MATRIX)), "kind",
          "must be 0 (sacrificial) or 1 (matrix)")
    idx = np.flatnonzero(valid)
    key = np.stack([np.minimum(ij[idx, 0], ij[idx, 1]), np.maximum(ij[idx, 0], ij[idx, 1]),
                    a["kind"][idx]], axis=1)
    if len(np.unique(key, axis=0)) < len(key):
        seen = {}
        for k, row in zip(idx, map(tuple, key)):
            if row in seen:
                raise ValueError(f"bonds: bond {k} joins nodes {tuple(int(x) for x in ij[k])} "
                                 f"again (bond {seen[row]}, same kind)")
            seen[row] = int(k)
    return net


def coordination(net) -> dict:
    """Coordination numbers, as measured, for each kind of bond (host-side).

    ``z = 2 B / N`` over the nodes that belong to each network (``in_sacrificial``,
    ``in_matrix``) and its active bonds; rattlers are member nodes with fewer than 3 active
    bonds of that kind (isolated nodes included).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> ring = make_network([[0.5, 1 / 6], [0.5, 0.5], [0.5, 5 / 6]], 3.0 * np.eye(2),
        ...                     [[0, 1], [1, 2], [2, 0]], l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> coordination(ring)
        {'n_nodes_s': 3, 'n_bonds_s': 3, 'z_s': 2.0, 'rattlers_s': 3}
    """
    bonds = np.asarray(net.bonds)
    kind = np.asarray(net.kind)
    active = _active(net)
    n = int(np.asarray(net.node_valid).sum())
    out = {}
    for k, name in KIND_NAMES.items():
        sel = (kind == k) & np.asarray(net.bond_valid)
        if not sel.any():
            continue
        members = np.asarray(net.in_sacrificial if k == SACRIFICIAL else net.in_matrix)[:n]
        deg = np.bincount(bonds[sel & active].ravel(), minlength=n)[:n]
        n_k, b_k, key = int(members.sum()), int((sel & active).sum()), name[0]
        out.update({f"n_nodes_{key}": n_k, f"n_bonds_{key}": b_k,
                    f"z_{key}": 2.0 * b_k / max(n_k, 1),
                    f"rattlers_{key}": int(((deg < 3) & members).sum())})
    return out


def intact_counts(net) -> tuple[int, int]:
    """Intact ``(sacrificial, matrix)`` bonds of ``net`` (padding excluded).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> intact_counts(net), intact_counts(net.with_intact(net.intact & False))
        ((1, 0), (0, 0))
    """
    active, kind = _active(net), np.asarray(net.kind)
    return int(np.sum(active & (kind == SACRIFICIAL))), int(np.sum(active & (kind == MATRIX)))


def _morton_keys(positions, bits: int = 16) -> np.ndarray:
    """Z-order keys of fractional positions: the bits of ``x`` and ``y`` (each cut to ``bits``
    bits of the unit cell) interleaved, so that nearby keys are nearby points."""
    q = np.floor(np.mod(np.asarray(positions, np.float64), 1.0) * (1 << bits)).astype(np.uint64)
    q = np.minimum(q, (1 << bits) - 1)

    def spread(x):  # 0b abcd -> 0b 0a0b0c0d
        for shift, mask in ((8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333),
                            (1, 0x55555555)):
            x = (x | (x << np.uint64(shift))) & np.uint64(mask)
        return x

    return spread(q[:, 0]) | (spread(q[:, 1]) << np.uint64(1))


def spatial_order(net) -> tuple[np.ndarray, np.ndarray]:
    """``(node_order, bond_order)``: the permutations that number the nodes along a Morton
    curve of their reference positions and sort the bonds by their lower and then higher end
    in that numbering, so that a pass over the bonds walks the node arrays nearly in order
    (docs/paper_size.md, "Numbering"). ``new[k] = old[order[k]]``.

    Blocks are kept: the sacrificial nodes (``in_sacrificial``) come first and the sacrificial
    bonds first, each block in curve order, and padding last. A double network's sacrificial
    part is then its seed's single sacrificial network node for node and bond for bond, as it
    was before renumbering.

    Examples:
        >>> import numpy as np
        >>> from types import SimpleNamespace
        >>> net = SimpleNamespace(positions=np.array([[0.9, 0.9], [0.1, 0.1], [0.6, 0.1]]),
        ...                       bonds=np.array([[0, 2], [1, 2]]), node_valid=np.ones(3, bool),
        ...                       bond_valid=np.ones(2, bool), kind=np.zeros(2, int),
        ...                       in_sacrificial=np.ones(3, bool))
        >>> [a.tolist() for a in spatial_order(net)]    # nodes 1, 2, 0; bond (1, 2) first
        [[1, 2, 0], [1, 0]]
    """
    if np.ndim(net.positions) != 2:
        raise ValueError(f"spatial_order numbers one network (positions (n, 2)), got positions "
                         f"of shape {np.shape(net.positions)}; renumber a batch member by member")
    node_valid, bond_valid = np.asarray(net.node_valid), np.asarray(net.bond_valid)
    keys = _morton_keys(net.positions)
    # (lexsort is stable: ties keep their order)
    node_order = np.lexsort((keys, ~np.asarray(net.in_sacrificial), ~node_valid))
    rank = np.empty_like(node_order)
    rank[node_order] = np.arange(len(node_order))
    ends = rank[np.asarray(net.bonds)]
    lo, hi = ends.min(axis=1), ends.max(axis=1)
    bond_order = np.lexsort((hi, lo, np.asarray(net.kind), ~bond_valid))
    return node_order, bond_order


def is_spatially_ordered(net) -> bool:
    """Whether ``net`` is numbered as `spatial_order` numbers it.

    Examples:
        >>> import numpy as np
        >>> from types import SimpleNamespace
        >>> net = SimpleNamespace(positions=np.array([[0.1, 0.1], [0.6, 0.1]]),
        ...                       bonds=np.array([[0, 1]]), node_valid=np.ones(2, bool),
        ...                       bond_valid=np.ones(1, bool), kind=np.zeros(1, int),
        ...                       in_sacrificial=np.ones(2, bool))
        >>> is_spatially_ordered(net)
        True
    """
    return is_identity(*spatial_order(net))


def is_identity(*orders) -> bool:
    """Whether every permutation in ``orders`` leaves its array as it is.

    Examples:
        >>> import numpy as np
        >>> is_identity(np.arange(3), np.array([1, 0]))
        False
    """
    return all(np.array_equal(o, np.arange(len(o))) for o in orders)


NODE_FIELDS = ("positions", "node_valid", "in_sacrificial", "in_matrix")
BOND_FIELDS = ("l0", "mu", "lam", "kind", "intact", "bond_valid")


def renumber_arrays(arrays: dict, node_order, bond_order) -> dict:
    """A network's arrays (a dict of the `network.Network` fields, numpy) renumbered:
    node fields taken in ``node_order``, bond fields in ``bond_order``, and the bonds' node
    indices mapped to the new numbering (each bond keeps its orientation, so its image and
    every bond quantity are unchanged).

    Examples:
        >>> import numpy as np
        >>> arrays = dict(positions=np.array([[0.6, 0.1], [0.1, 0.1]]), box=np.eye(2),
        ...               bonds=np.array([[0, 1]]), l0=np.array([0.5]), mu=np.ones(1),
        ...               lam=np.ones(1), kind=np.zeros(1, int), intact=np.ones(1, bool),
        ...               bond_valid=np.ones(1, bool), node_valid=np.ones(2, bool),
        ...               in_sacrificial=np.array([True, False]), in_matrix=np.ones(2, bool))
        >>> out = renumber_arrays(arrays, np.array([1, 0]), np.array([0]))
        >>> out["positions"].tolist(), out["bonds"].tolist(), out["in_sacrificial"].tolist()
        ([[0.1, 0.1], [0.6, 0.1]], [[1, 0]], [False, True])
    """
    node_order, bond_order = np.asarray(node_order), np.asarray(bond_order)
    rank = np.empty_like(node_order)
    rank[node_order] = np.arange(len(node_order))
    out = dict(arrays)
    for name in NODE_FIELDS:
        out[name] = np.asarray(arrays[name])[node_order]
    for name in BOND_FIELDS:
        out[name] = np.asarray(arrays[name])[bond_order]
    bonds = np.asarray(arrays["bonds"])[bond_order]
    valid = np.asarray(out["bond_valid"])[:, None]
    # padding bonds keep their ends (`network.pad` joins node 0 to itself)
    out["bonds"] = np.where(valid, rank[bonds], bonds).astype(bonds.dtype)
    return out
