"""Masked spring energy, real-space forces and the virial stress of a network.

Each active bond ``b`` (valid and intact) is a Hookean spring of rest length ``l0`` and
stiffness ``mu`` in stress units, with tension ``T = mu (l - l0) / l0`` and energy
``mu l0 / 2 ((l - l0) / l0)**2``: a spring constant ``k = mu / l0``. It is built as jax-md's
``energy.simple_spring_bond`` (``epsilon = k * active``, ``length = l0``) over
``space.periodic_general`` with fractional coordinates, each bond on the periodic image fixed
at generation (`network.bond_images`): positions are never wrapped back into the cell, so the
bond vector ``box @ (s_j - s_i + image)`` is exact for any motion, however far a node moves
from where it started, with no rounding per evaluation. A constant-area uniaxial stretch

    L_y = L_y0 (1 + eps),  L_x = L_x0 / (1 + eps)

is a change of box only (`dnet_jax.loading.strained_box`). A broken bond has ``epsilon = 0``: it
contributes exactly zero energy, force and stress, and no array changes shape.

The minimisers' hot loops take their forces from :func:`spring_forces`, the same gradient
written out analytically (segment sums over the bonds instead of autodiff's scatter, which is
slower on CPUs: benchmarks/LOG.md), tested equal to ``-jax.grad`` of the jax-md energy
to round-off; everything else (stress, gradients, the tangent) differentiates the jax-md energy.

The stress is the Irving-Kirkwood (virial) tensor, tension positive,

    Sigma = (1/A) sum_b T_b l_b (e_b outer e_b),

split into its sacrificial and matrix parts, which add up to the total. ``jax_md.quantity.stress``
gives the same tensor with the opposite (pressure-like) sign; the tests check the two agree and
that ``Sigma_yy - Sigma_xx = (1/A) dE/deps`` at fixed fractional positions.
"""

from __future__ import annotations


import jax
import jax.numpy as jnp
from ._jax_md import energy as jmd_energy
from ._jax_md import space
from ._jax_md import util as jmd_util
from jaxtyping import Array, Float

from .loading import UNIAXIAL, strained_box  # noqa: F401 (strained_box: the examples')
from .network import MATRIX, SACRIFICIAL, Network, bond_images


def spring_constants(net: Network) -> Float[Array, " b"]:
    """``k = mu / l0`` for active bonds, 0 for broken or padding bonds.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> np.asarray(spring_constants(net)).round(6).tolist()         # mu / l0
        [1.666667]
        >>> np.asarray(spring_constants(net.with_intact(net.intact & False))).tolist()
        [0.0]
    """
    return jnp.where(net.active, net.mu / net.l0, 0.0)


def energy_fn(net: Network, box, bond_mask=None):
    """The network's energy as a function of fractional positions, a jax-md bonded potential.

    jax-md's spring (``energy.simple_spring``, ``epsilon = k``, ``length = l0``) of each
    bond's length on ``space.periodic_general``, summed as ``smap.bond`` sums it, with each
    bond's periodic image taken from the network's reference state (:func:`image_shifts`).

    Args:
        net: the network (its bonds, ``l0``, ``mu`` and intact mask are used).
        box: the current box, shape ``(2, 2)``.
        bond_mask: optional extra boolean mask, shape ``(b,)`` (e.g. one kind of bond).

    Returns:
        ``E(positions, **kwargs)``: energy in units of ``mu_s * L_unit**2``; accepts jax-md's
        ``perturbation=`` keyword (used by ``quantity.stress``).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> e = energy_fn(net, strained_box(net.box, 0.1))     # 10 % stretch: l = 0.66
        >>> round(float(e(net.positions)), 12)                 # (1/2)(1 / 0.6)(0.06)**2
        0.003
    """
    k = spring_constants(net)
    if bond_mask is not None:
        k = jnp.where(bond_mask, k, 0.0)
    displacement, _ = space.periodic_general(box, fractional_coordinates=True)

    def energy(positions, perturbation=None, **kwargs):
        # jax-md's periodic_general displacement r_i - r_j, on each bond's fixed image
        raw = positions[net.bonds[:, 0]] - positions[net.bonds[:, 1]]
        d = space.transform(box, raw - bond_images(net))
        if perturbation is not None:
            d = space.raw_transform(perturbation, d)
        dr = space.distance(d)
        return jmd_util.high_precision_sum(jmd_energy.simple_spring(dr, length=net.l0,
                                                                    epsilon=k))

    return energy


def total_energy(net: Network, positions, box) -> Array:
    """Total spring energy at fractional ``positions`` (shape ``(n, 2)``) in ``box``:
    ``sum (1/2) (mu / l0) (l - l0)**2`` over intact bonds (units of ``mu_s`` times length).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.5, 0.1], [0.5, 0.4]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=0.6, mu=1.0, lam=0.5, kind=0)    # one bond along y
        >>> box = strained_box(net.box, 0.1)
        >>> round(float(total_energy(net, net.positions, box)), 12)   # 0.5 / 0.6 * 0.06**2
        0.003
    """
    return energy_fn(net, box)(positions)


def real_forces(net: Network, positions, box) -> Float[Array, "n 2"]:
    """Real-space node forces ``F = -dE/dr``, shape ``(n, 2)``.

    jax-md's ``space.transform`` (``r = box @ s``) carries a custom JVP that passes a
    fractional tangent through unchanged, so ``jax.grad`` with respect to fractional
    positions already is the real-space gradient ``dE/dr``. Every bond vector in this package
    is built with ``space.transform`` so that all derivatives share that convention: a tangent
    ``v`` of the fractional positions means the real displacement ``v``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> f = real_forces(net, net.positions, strained_box(net.box, 0.1))
        >>> (np.asarray(f) + 0.0).round(12).tolist()   # tension 0.1 pulls the nodes together
        [[0.0, 0.1], [0.0, -0.1]]
    """
    return -jax.grad(energy_fn(net, box))(positions)


def spring_forces(net: Network, positions, box, active=None):
    """Real node forces and bond strains from one pass over the bonds: ``(F (n, 2), strain (b,))``.

    The forces of :func:`real_forces` (``-jax.grad`` of the jax-md energy) written out, equal
    to round-off: a bond of spring constant ``k``, vector ``d = r_j - r_i`` and length ``l``
    pulls its node ``i`` by ``k (l - l0) d / l`` and node ``j`` by the opposite, summed per
    node by segment sums (a gather and two sums instead of autodiff's scatter). The strains come
    from the same bond vectors, so a loop that tests
    thresholds after every force evaluation (the overdamped rule) makes one pass, not two.
    ``active`` (boolean, ``(b,)``; default ``net.active``) picks the bonds that exert force:
    the strains before a break and the forces after it come from one pass. Forces on invalid
    (padding) nodes are zero.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> box = strained_box(net.box, 0.1)
        >>> f, strain = spring_forces(net, net.positions, box)
        >>> (np.asarray(f) + 0.0).round(12).tolist(), np.asarray(strain).round(12).tolist()
        ([[0.0, 0.1], [0.0, -0.1]], [0.1])
        >>> f, _ = spring_forces(net, net.positions, box, active=np.array([False]))
        >>> float(np.abs(np.asarray(f)).max())
        0.0
    """
    d = bond_vectors(net, positions, box)
    l = jnp.sqrt(jnp.sum(d * d, axis=-1))
    return node_forces(net, d, l, active), l / net.l0 - 1.0


def node_forces(net: Network, d, l, active=None) -> Float[Array, "n 2"]:
    """The node forces of :func:`spring_forces` from given bond vectors ``d`` (``r_j - r_i``,
    ``(b, 2)``) and lengths ``l`` (``(b,)``), for a loop that needs the strains before it
    knows which bonds exert force.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> d = bond_vectors(net, net.positions, strained_box(net.box, 0.1))
        >>> f = node_forces(net, d, np.linalg.norm(d, axis=-1))
        >>> (np.asarray(f) + 0.0).round(12).tolist()
        [[0.0, 0.1], [0.0, -0.1]]
    """
    on = net.active if active is None else active
    k = jnp.where(on, net.mu / net.l0, 0.0)
    pull = (k * (l - net.l0) / jnp.where(l > 0, l, 1.0))[:, None] * d
    n = net.positions.shape[0]
    f = (jax.ops.segment_sum(pull, net.bonds[:, 0], n)
         - jax.ops.segment_sum(pull, net.bonds[:, 1], n))
    return jnp.where(net.node_valid[:, None], f, 0.0)


def bond_vectors(net: Network, positions, box) -> Float[Array, "b 2"]:
    """Real bond vectors ``r_j - r_i`` on each bond's fixed image (`network.bond_images`),
    shape ``(b, 2)``: ``box @ (s_j - s_i + image)``, exact for any motion of the nodes.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> box = strained_box(net.box, 0.1)
        >>> np.asarray(bond_vectors(net, net.positions, box)).round(12).tolist()
        [[0.0, 0.66]]

        A bond of fractional extent 0.3 along x whose node moves on by 0.6 of the box keeps
        its image (a minimum image would have flipped to the other side at 0.5):

        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.2, 0.5], [0.5, 0.5]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=0.6, mu=1.0, lam=0.5, kind=0)
        >>> moved = net.positions.at[1, 0].set(1.1)            # unwrapped: past the cell
        >>> np.asarray(bond_vectors(net, moved, net.box)).round(12).tolist()
        [[1.8, 0.0]]
    """
    d = positions[net.bonds[:, 1]] - positions[net.bonds[:, 0]]
    return space.transform(box, d + bond_images(net))


def bond_lengths(net: Network, positions, box) -> Float[Array, " b"]:
    """Bond lengths ``|r_j - r_i|`` (real units), shape ``(b,)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> box = strained_box(net.box, 0.1)
        >>> np.asarray(bond_lengths(net, net.positions, box)).round(12).tolist()
        [0.66]
    """
    return jnp.linalg.norm(bond_vectors(net, positions, box), axis=-1)


def bond_strains(net: Network, positions, box) -> Float[Array, " b"]:
    """Bond strain ``(l - l0) / l0`` for every bond (broken ones included), shape ``(b,)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.5, 0.1], [0.5, 0.4]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=0.6, mu=1.0, lam=0.5, kind=0)    # one bond along y
        >>> box = strained_box(net.box, 0.1)
        >>> np.asarray(bond_strains(net, net.positions, box)).round(12).tolist()
        [0.1]
    """
    return bond_lengths(net, positions, box) / net.l0 - 1.0


def bond_tensions(net: Network, positions, box) -> Float[Array, " b"]:
    """Bond stress ``sigma_sb = T = mu (l - l0) / l0``, zero for broken bonds, shape ``(b,)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.5, 0.1], [0.5, 0.4]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=0.6, mu=1.0, lam=0.5, kind=0)    # one bond along y
        >>> box = strained_box(net.box, 0.1)
        >>> np.asarray(bond_tensions(net, net.positions, box)).round(12).tolist()
        [0.1]
        >>> broken = net.with_intact(np.array([False]))
        >>> np.asarray(bond_tensions(broken, net.positions, box)).tolist()
        [0.0]
    """
    return jnp.where(net.active, net.mu * bond_strains(net, positions, box), 0.0)


def area(box) -> Array:
    """Area ``|det box|`` of the periodic cell (real units squared).

    Examples:
        >>> import numpy as np
        >>> round(float(area(strained_box(2.0 * np.eye(2), 0.1))), 12)   # the stretch keeps it
        4.0
    """
    return jnp.abs(jnp.linalg.det(box))


def bond_stress_contributions(net: Network, positions, box) -> Float[Array, "b 2 2"]:
    """Each bond's Kirkwood term ``T l (e outer e) / A``, shape ``(b, 2, 2)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> c = bond_stress_contributions(net, net.positions, strained_box(net.box, 0.1))
        >>> np.asarray(c).round(12).tolist()     # T l / A = 0.1 * 0.66 / 4 along yy
        [[[0.0, 0.0], [0.0, 0.0165]]]
    """
    d = bond_vectors(net, positions, box)
    l = jnp.linalg.norm(d, axis=-1)
    t = jnp.where(net.active, net.mu * (l / net.l0 - 1.0), 0.0)
    safe_l = jnp.where(l > 0, l, 1.0)
    return (t / safe_l)[:, None, None] * d[:, :, None] * d[:, None, :] / area(box)


def stress(net: Network, positions, box) -> dict:
    """Virial stress tensors, tension positive, shape ``(2, 2)`` each.

    Returns a dict with ``total``, ``sacrificial`` and ``matrix``; the parts add up to the
    total. ``Sigma_yy = out["total"][1, 1]`` is "the stress" of the paper.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> s = stress(net, net.positions, strained_box(net.box, 0.1))
        >>> sorted(s), np.asarray(s["total"]).round(12).tolist()
        (['matrix', 'sacrificial', 'total'], [[0.0, 0.0], [0.0, 0.0165]])
        >>> float(s["matrix"][1, 1])           # the one bond is sacrificial
        0.0
    """
    c = bond_stress_contributions(net, positions, box)
    sac = jnp.sum(jnp.where((net.kind == SACRIFICIAL)[:, None, None], c, 0.0), axis=0)
    mat = jnp.sum(jnp.where((net.kind == MATRIX)[:, None, None], c, 0.0), axis=0)
    return {"total": sac + mat, "sacrificial": sac, "matrix": mat}


def stress_yy(net: Network, positions, box) -> Array:
    """``(Sigma_yy total, sacrificial, matrix)`` as a shape ``(3,)`` array (units of ``mu_s``;
    the Kirkwood sum ``T l e_y e_y / A`` over intact bonds of each kind).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.5, 0.1], [0.5, 0.4]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=0.6, mu=1.0, lam=0.5, kind=0)    # one bond along y
        >>> box = strained_box(net.box, 0.1)
        >>> np.asarray(stress_yy(net, net.positions, box)).round(12).tolist()   # 0.1 * 0.66 / 4
        [0.0165, 0.0165, 0.0]
    """
    s = stress(net, positions, box)
    return UNIAXIAL.reported(jnp.stack([s["total"], s["sacrificial"], s["matrix"]]))
