"""A differentiable toughness surrogate: how much stress a broken sacrificial bond sends to its
nearest sacrificial neighbours.

Failure strain is set by discrete breaking events and has no useful derivative. The paper's
mechanism gives a smooth stand-in: a sacrificial bond that breaks passes part of its stress to
the sacrificial bonds beside it along x (the stress propagator's value at ``x = +-1``, ``y = 0``,
paper Fig. 3e, f); the larger that share, the likelier the neighbours break next and a crack
runs. The surrogate is that share,

    A = 1/2 [P(-1, 0) + P(+1, 0)],   P = <delta sigma_sb / sigma_sb^0>  (propagator profile),

in the linear, ``eps0 -> 0`` limit. The discrete choices (origin bonds, which bonds fall in
which square) are fixed once from the geometry (:func:`neighbour_setup`); what remains
(:func:`neighbour_amplitude`) is a weighted sum of Sherman-Morrison removal responses, each a
CG solve, so ``jax.grad`` with respect to any bond stiffness costs one more batched CG.
Lower ``A`` means less stress propagation, which the paper links to diffuse damage and a larger
failure strain; ``scripts/surrogate_ranking.py`` measures how well ``A`` ranks real failure
strains.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..response.bond_removal import removal_propagators, stiffness_lu
from ..network import SACRIFICIAL, Network
from ..response.linear import CGSettings
from ..response.propagator import (PropagatorSettings, choose_origins, linear_prestrain_direct,
                         square_indices)


class NeighbourWeights(eqx.Module):
    """The fixed, discrete part of the surrogate.

    Attributes:
        origins: origin bond indices, shape ``(o,)``.
        weights: ``(o, b)``; ``A = sum(weights * delta_sigma_sb_per_unit_T0)``. Row ``o`` spreads
            ``1 / (n_squares * n_o(square))`` uniformly over the sacrificial bonds of each
            square, ``n_o`` being the number of origins with a bond in that square; this is
            exactly the origin-average of per-square bond means that ``propagator()`` reports.

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(NeighbourWeights)]
        ['origins', 'weights']
    """

    origins: Int[Array, " o"]
    weights: Float[Array, "o b"]


def neighbour_setup(net: Network, settings: PropagatorSettings = PropagatorSettings(),
                    squares=((-1, 0), (1, 0)), origins=None) -> NeighbourWeights:
    """Choose origins (as ``propagator()`` does, or take ``origins``) and the weights that
    average the propagator over ``squares`` (``(x, y)`` offsets in units of the square side).
    Host-side; depends on the geometry and bond kinds only, so the same weights serve every
    stiffness of the same network (a paired comparison).

    Examples:
        >>> from dnet_jax import toy
        >>> from dnet_jax.response.propagator import PropagatorSettings
        >>> net = toy.double_network()   # the stored N_M = 400 double network

        >>> setup = neighbour_setup(net, PropagatorSettings(n_origins=20, half_width=1))
        >>> setup.origins.shape, setup.weights.shape      # all 16 origins that qualify; every bond
        ((16,), (16, 1157))
        >>> round(float(setup.weights.sum()), 12)         # an average: the weights sum to 1
        1.0
    """
    s, box = linear_prestrain_direct(net, settings.eps0, stiffness_lu(net))
    if origins is None:
        origins = choose_origins(net, s, box, settings)
    origins = np.sort(np.asarray(origins, int))
    h = max(max(abs(x), abs(y)) for x, y in squares)
    ix, iy = square_indices(net, s, box, origins, h)
    use = (np.asarray(net.active) & (np.asarray(net.kind) == SACRIFICIAL))[None, :].repeat(
        len(origins), 0)
    use[np.arange(len(origins)), origins] = False
    w = np.zeros(use.shape)
    for x, y in squares:
        inside = use & (ix == x + h) & (iy == y + h)
        count = inside.sum(1)
        with_any = count > 0
        if not with_any.any():
            raise ValueError(f"no sacrificial bond in square {(x, y)} of any origin")
        w += np.where(inside, 1.0 / np.maximum(count, 1)[:, None], 0.0) / (
            len(squares) * with_any.sum())
    dtype = net.mu.dtype
    return NeighbourWeights(origins=jnp.asarray(origins), weights=jnp.asarray(w, dtype))


def neighbour_amplitude(net: Network, setup: NeighbourWeights,
                        cg: CGSettings = CGSettings(rtol=1e-10)):
    """The surrogate ``A`` of ``net`` (its stiffnesses may be traced: differentiable).

    Returns ``(A, converged)``; ``converged`` says every origin's CG solve reached ``cg.rtol``.

    Examples:
        ``A`` is the propagator's mean over the squares at ``x = -1`` and ``+1`` (``y = 0``), by
        CG instead of the propagator's sparse LU:

        >>> from dnet_jax import toy
        >>> from dnet_jax.response.propagator import PropagatorSettings, propagator
        >>> net = toy.double_network()   # the stored N_M = 400 double network
        >>> settings = PropagatorSettings(n_origins=20, half_width=1)

        >>> a, converged = neighbour_amplitude(net, neighbour_setup(net, settings))
        >>> p = propagator(net, settings)["dsigma_sb"]         # rows y = -1, 0, 1; columns x
        >>> mean_beside = (p[1, 0] + p[1, 2]) / 2
        >>> round(float(a), 4), bool(converged), bool(abs(float(a) - mean_beside) < 1e-9)
        (0.0769, True, True)
    """
    dt, sol = removal_propagators(net, setup.origins, cg)
    return jnp.sum(setup.weights * dt), jnp.all(sol.converged)
