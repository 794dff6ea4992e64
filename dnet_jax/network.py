"""The `Network` pytree: a 2D periodic spring network with a bond mask.

A network is a set of nodes in a periodic box joined by Hookean springs. Node positions are
stored in *fractional* coordinates ``s`` in the unit square, so the real position is
``r = box @ s``; a macroscopic deformation changes the box only (jax-md's
``space.periodic_general`` convention). Each bond carries its rest length ``l0``, stiffness
``mu`` (tension ``T = mu (l - l0) / l0``), breaking threshold ``lam`` on the bond strain
``(l - l0) / l0``, its kind (0 = sacrificial, 1 = matrix) and an ``intact`` flag.

Breaking a bond flips ``intact``; array shapes never change, so jitted code never recompiles.
``node_valid`` and ``bond_valid`` mark real entries, so networks of different sizes can be padded
to one shape (:func:`pad`) and stacked for ``jax.vmap`` (:func:`stack`).

Each bond has a fixed periodic image (:func:`bond_images`), that of its minimum-image
separation in the reference positions ``net.positions``; relaxed positions are never wrapped
back into the cell, so the bond vector ``s_j - s_i + image`` stays exact at any strain and for
any non-affine motion (a node may travel past the cell's edge).
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .topology import (KIND_NAMES, MATRIX, SACRIFICIAL, coordination,  # noqa: F401 (re-exported)
                       intact_counts, is_identity, is_spatially_ordered, renumber_arrays,
                       spatial_order, validate)


class Network(eqx.Module):
    """A periodic 2D spring network (immutable pytree).

    Attributes:
        positions: the reference fractional node coordinates, in ``[0, 1)``, shape ``(n, 2)``
            (they fix each bond's image; relaxed states are unwrapped, and may leave the cell).
        box: reference box at zero strain, shape ``(2, 2)``; columns are the cell vectors,
            in units of the sacrificial bond length (``L = sqrt(N_S)`` for a square box).
        bonds: node indices ``(i, j)`` of each bond, shape ``(b, 2)``, int32.
        l0: rest lengths, shape ``(b,)``.
        mu: spring stiffness (stress units, ``mu_s = 1``), shape ``(b,)``.
        lam: breaking threshold on the bond strain, shape ``(b,)``.
        kind: 0 for sacrificial, 1 for matrix bonds, shape ``(b,)``, int32.
        intact: False once a bond has broken, shape ``(b,)``.
        bond_valid: False for padding bonds, shape ``(b,)``.
        node_valid: False for padding nodes, shape ``(n,)``.
        in_sacrificial: node belongs to the sacrificial network, shape ``(n,)``.
        in_matrix: node belongs to the matrix network, shape ``(n,)``. In a double network
            the sacrificial nodes belong to both.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest
        >>> net.n_nodes, net.n_bonds, net.positions.shape, np.asarray(net.kind).tolist()
        (2, 1, (2, 2), [0])
        >>> np.asarray(net.with_intact(net.intact & False).active).tolist()   # broken: inactive
        [False]
    """

    positions: Float[Array, "n 2"]
    box: Float[Array, "2 2"]
    bonds: Int[Array, "b 2"]
    l0: Float[Array, " b"]
    mu: Float[Array, " b"]
    lam: Float[Array, " b"]
    kind: Int[Array, " b"]
    intact: Bool[Array, " b"]
    bond_valid: Bool[Array, " b"]
    node_valid: Bool[Array, " n"]
    in_sacrificial: Bool[Array, " n"]
    in_matrix: Bool[Array, " n"]

    @property
    def n_nodes(self) -> int:
        return self.positions.shape[-2]

    @property
    def n_bonds(self) -> int:
        return self.bonds.shape[-2]

    @property
    def active(self) -> Bool[Array, " b"]:
        """Bonds that carry load: valid and intact."""
        return self.intact & self.bond_valid

    def with_intact(self, intact: Bool[Array, " b"]) -> "Network":
        """A copy with a new intact mask (same shapes: no recompilation)."""
        return eqx.tree_at(lambda n: n.intact, self, jnp.asarray(intact, bool))

    def with_params(self, *, mu=None, lam=None) -> "Network":
        """A copy with new per-bond ``mu`` and/or ``lam`` (arrays of shape ``(b,)``)."""
        net = self
        for field, value in (("mu", mu), ("lam", lam)):
            if value is not None:
                old = getattr(net, field)
                new = jnp.broadcast_to(value, old.shape).astype(old.dtype)
                net = eqx.tree_at(lambda n, f=field: getattr(n, f), net, new)
        return net

    def astype(self, dtype) -> "Network":
        """A copy with every floating-point array cast to ``dtype`` (e.g. ``jnp.float32``)."""
        return jax.tree_util.tree_map(
            lambda x: x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x, self)

    def only_kind(self, kind: int) -> "Network":
        """The same network with every bond of the other kind switched off (one network alone)."""
        return self.with_intact(self.intact & (self.kind == kind))


def make_network(positions, box, bonds, l0, mu, lam, kind, intact=None, in_sacrificial=None,
                 in_matrix=None, dtype=None) -> Network:
    """Build a `Network` from array-likes, checking shapes and values on the host.

    ``in_sacrificial`` / ``in_matrix`` default to the nodes touched by a bond of that kind, or
    to every node when the network has bonds of one kind only. ``dtype`` defaults to the
    current default float (float64 when x64 is enabled).

    Args:
        positions: fractional node positions in ``[0, 1]``, shape ``(n, 2)``.
        box: box matrix (columns are the box vectors), shape ``(2, 2)``; lengths in the
            model's unit (about one sacrificial bond).
        bonds: node index pairs, shape ``(b, 2)``.
        l0, mu, lam: rest length, stiffness (units of ``mu_s``) and breaking threshold of the
            bond strain, per bond ``(b,)`` or one value for all.
        kind: 0 (sacrificial) or 1 (matrix), per bond or one value.

    Examples:
        A ring of three unit springs that wraps a box of side 3 along y:

        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> ring = make_network([[0.5, 1 / 6], [0.5, 0.5], [0.5, 5 / 6]], 3.0 * np.eye(2),
        ...                     [[0, 1], [1, 2], [2, 0]], l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> ring.n_nodes, ring.n_bonds, bool(ring.intact.all())
        (3, 3, True)
    """
    dtype = dtype or jnp.zeros(()).dtype
    positions = np.asarray(positions, np.float64)
    bonds = np.asarray(bonds, np.int64).reshape(-1, 2)
    n, b = positions.shape[0], bonds.shape[0]
    if positions.ndim != 2 or positions.shape[1] != 2:
        raise ValueError(f"positions must have shape (n, 2), got {positions.shape}")
    if b and (bonds.min() < 0 or bonds.max() >= n):
        raise ValueError(f"bond endpoints must lie in [0, {n}), got [{bonds.min()}, {bonds.max()}]")
    arrays = {k: np.broadcast_to(np.asarray(v, np.float64), (b,)) for k, v in
              dict(l0=l0, mu=mu, lam=lam).items()}
    for name, v in arrays.items():
        if not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ValueError(f"{name} must be finite and > 0 for every bond")
    kind = np.broadcast_to(np.asarray(kind, np.int64), (b,))
    if not np.all((kind == SACRIFICIAL) | (kind == MATRIX)):
        raise ValueError("kind must be 0 (sacrificial) or 1 (matrix)")
    intact = np.ones(b, bool) if intact is None else np.broadcast_to(np.asarray(intact, bool), (b,))
    member = {}
    for k, given in ((SACRIFICIAL, in_sacrificial), (MATRIX, in_matrix)):
        if given is not None:
            member[k] = np.broadcast_to(np.asarray(given, bool), (n,))
        elif np.all(kind == k):
            member[k] = np.ones(n, bool)
        else:
            member[k] = np.zeros(n, bool)
            member[k][bonds[kind == k].ravel()] = True
    return Network(
        positions=jnp.asarray(np.mod(positions, 1.0), dtype),
        box=jnp.asarray(box, dtype).reshape(2, 2),
        bonds=jnp.asarray(bonds, jnp.int32),
        l0=jnp.asarray(arrays["l0"], dtype),
        mu=jnp.asarray(arrays["mu"], dtype),
        lam=jnp.asarray(arrays["lam"], dtype),
        kind=jnp.asarray(kind, jnp.int32),
        intact=jnp.asarray(intact),
        bond_valid=jnp.ones(b, bool),
        node_valid=jnp.ones(n, bool),
        in_sacrificial=jnp.asarray(member[SACRIFICIAL]),
        in_matrix=jnp.asarray(member[MATRIX]),
    )


def pad(net: Network, n_nodes: int, n_bonds: int) -> Network:
    """Pad a network to ``n_nodes`` nodes and ``n_bonds`` bonds.

    Padding nodes sit at the origin with no bonds; padding bonds join node 0 to itself, have
    ``l0 = mu = lam = 1`` (harmless values) and are neither valid nor intact, so they contribute
    exactly zero energy, force and stress.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> p = pad(net, n_nodes=4, n_bonds=3)
        >>> p.positions.shape, np.asarray(p.node_valid).tolist(), np.asarray(p.bond_valid).tolist()
        ((4, 2), [True, True, False, False], [True, False, False])
    """
    dn, db = n_nodes - net.n_nodes, n_bonds - net.n_bonds
    if dn < 0 or db < 0:
        raise ValueError(f"cannot pad a network of {net.n_nodes} nodes / {net.n_bonds} bonds "
                         f"to {n_nodes} / {n_bonds}")

    def grow(x, k, fill):
        return jnp.concatenate([x, jnp.full((k,) + x.shape[1:], fill, x.dtype)])

    return Network(
        positions=grow(net.positions, dn, 0.0), box=net.box,
        bonds=grow(net.bonds, db, 0), l0=grow(net.l0, db, 1.0), mu=grow(net.mu, db, 1.0),
        lam=grow(net.lam, db, 1.0), kind=grow(net.kind, db, MATRIX),
        intact=grow(net.intact, db, False), bond_valid=grow(net.bond_valid, db, False),
        node_valid=grow(net.node_valid, dn, False),
        in_sacrificial=grow(net.in_sacrificial, dn, False),
        in_matrix=grow(net.in_matrix, dn, False),
    )


def stack(nets: list[Network]) -> Network:
    """Pad networks to a common shape and stack them along a new leading axis (for vmap).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> batch = stack([net, pad(net, 3, 2)])      # padded to the larger, then stacked
        >>> batch.positions.shape, batch.bonds.shape
        ((2, 3, 2), (2, 2, 2))
    """
    n = max(x.n_nodes for x in nets)
    b = max(x.n_bonds for x in nets)
    padded = [pad(x, n, b) for x in nets]
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *padded)


def unpad(net: Network) -> Network:
    """Drop padding entries (host-side; inverse of :func:`pad` for unstacked networks).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> back = unpad(pad(net, n_nodes=4, n_bonds=3))
        >>> back.positions.shape, back.bonds.shape
        ((2, 2), (1, 2))
    """
    nv = np.asarray(net.node_valid)
    bv = np.asarray(net.bond_valid)
    if not nv[: nv.sum()].all() or not bv[: bv.sum()].all():
        raise ValueError("padding must come after the real entries")
    n, b = int(nv.sum()), int(bv.sum())
    return Network(net.positions[:n], net.box, net.bonds[:b], net.l0[:b], net.mu[:b],
                   net.lam[:b], net.kind[:b], net.intact[:b], net.bond_valid[:b],
                   net.node_valid[:n], net.in_sacrificial[:n], net.in_matrix[:n])


def reference_separations(net: Network) -> Array:
    """Minimum-image fractional separations ``s_j - s_i`` of the bonds in the reference
    positions ``net.positions``, shape ``(b, 2)``; no derivative flows through them (the
    example of `bond_images` shows one)."""
    ref = net.positions[net.bonds[:, 1]] - net.positions[net.bonds[:, 0]]
    return jax.lax.stop_gradient(ref + bond_images(net))


def bond_images(net: Network) -> Array:
    """Each bond's fixed periodic image, shape ``(b, 2)`` (whole cell vectors, fractional): the
    image of its minimum-image separation in the reference positions ``net.positions``, where
    every bond spans well under half the cell. A bond's fractional vector is ``s_j - s_i +
    image`` at any state moved continuously from the reference (the minimisers never wrap
    positions back into the cell; `unwrap` brings wrapped ones back). It depends on the
    reference only, so no motion flips it.

    Examples:
        >>> import numpy as np
        >>> net = make_network([[0.1, 0.5], [0.9, 0.5]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=0.4, mu=1.0, lam=0.5, kind=0)    # across the boundary
        >>> images, ref = bond_images(net), reference_separations(net)
        >>> np.asarray(images).tolist(), np.asarray(ref).round(6).tolist()
        ([[-1.0, 0.0]], [[-0.2, 0.0]])
    """
    ref = net.positions[net.bonds[:, 1]] - net.positions[net.bonds[:, 0]]
    return jax.lax.stop_gradient(0.0 - jnp.round(ref))  # (0.0 -: no negative zeros)


def unwrap(net: Network, positions) -> Array:
    """Fractional positions wrapped into the cell (as run files before fixed images stored
    them) moved by whole cells to the copy nearest each node's reference position: the
    positions `bond_images` expects, where no node has moved half a cell from its reference.

    Examples:
        >>> import numpy as np
        >>> net = make_network([[0.1, 0.5], [0.9, 0.5]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=0.4, mu=1.0, lam=0.5, kind=0)
        >>> np.asarray(unwrap(net, np.array([[0.95, 0.5], [0.9, 0.5]]))).round(6).tolist()
        [[-0.05, 0.5], [0.9, 0.5]]
    """
    d = positions - net.positions
    return net.positions + (d - jnp.round(d))


def spatially_ordered(net: Network) -> Network:
    """``net`` with its nodes numbered along a Morton curve and its bonds sorted to match
    (`topology.spatial_order`): the same network (every bond keeps its ends, image, length and
    parameters), numbered so that a pass over the bonds walks memory nearly in order: the
    compiled FIRE step (``FireSettings(step="compiled")``) at ``N_M = 320**2`` runs 1.4x
    faster on it (docs/paper_size.md). Host-side (numpy); a network already in order is
    returned as it is.

    Examples:
        >>> import numpy as np
        >>> net = make_network([[0.6, 0.1], [0.1, 0.1]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> out = spatially_ordered(net)
        >>> np.asarray(out.positions).tolist(), np.asarray(out.bonds).tolist()
        ([[0.1, 0.1], [0.6, 0.1]], [[1, 0]])
        >>> spatially_ordered(out) is out
        True
    """
    node_order, bond_order = spatial_order(net)
    if is_identity(node_order, bond_order):
        return net
    arrays = {f.name: np.asarray(getattr(net, f.name)) for f in dataclasses.fields(net)}
    out = renumber_arrays(arrays, node_order, bond_order)
    return Network(**{k: jnp.asarray(v, dtype=getattr(net, k).dtype) for k, v in out.items()})
