"""The quasistatic cascade with its rounds relaxed in a patch around each broken bond.

In the quasistatic rule (`breaking.rules.quasistatic_cascade`) every round of a cascade (break
the most strained bond, relax) is a relaxation of the whole network, although a broken bond
moves the nodes near it most: the stress it carried goes to its neighbourhood and decays away
from it. Here a round relaxes first only the nodes within ``radius`` (real units, the
sacrificial bond length ``L_unit = 1``) of the broken bond's midpoint, the rest held where they
are (FIRE on the patch: held nodes are simply not degrees of freedom, and the compiled FIRE
step sweeps only the patch's bonds). The patch state stands in for the round's equilibrium
only when it decides the next round as a full relaxation would, by a margin ``margin`` in
``strain / lam``:

* every bond outside the patch is below ``1 - margin`` (the held far field breaks nothing),
* the most strained bond is above ``1 + margin`` (the cascade goes on), and
* the next most strained bond is more than ``margin`` below it (the same bond breaks next).

Otherwise, and always at the end of a cascade, the round relaxes the whole network (from the
patch state, which has done the near-field work), so a cascade ends on a full equilibrium to
``force_tol``, exactly as the quasistatic rule's. Rounds whose patch was accepted are counted
(``CascadeResult.patches``); nothing is accepted silently. A margin above the error of a patch
state's bond strains makes the break sequence the quasistatic rule's; docs/engine.md, "Patch
relaxations", measures it break for break against `accurate`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..minimise.fire import FireSettings
from ..minimise.result import relax_result, unrelaxed
from ..network import SACRIFICIAL, Network
from .rules import CascadeResult, load_ratio, most_strained


class _Rounds(eqx.Module):
    """The carry of the patch cascade's rounds."""

    network: Network
    relax: object  # the last relaxation (a patch state or a full equilibrium)
    broken: jax.Array  # bonds broken, (2,): sacrificial, matrix
    rounds: jax.Array
    steps: jax.Array  # FIRE steps, patches included
    ok: jax.Array  # every relaxation converged
    ratios: jax.Array  # strain / lam of each bond when it broke, (b,)
    patches: jax.Array  # rounds whose patch state was accepted
    fresh: jax.Array  # the next pass is the first relaxation, of the given state


def patch_nodes(net: Network, positions, box, bond, radius) -> jax.Array:
    """The nodes within ``radius`` (real units) of the midpoint of ``bond`` (an index), across
    the periodic boundary, valid ones only: shape ``(n,)``, boolean.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.1, 0.5], [0.3, 0.5], [0.95, 0.5]], 10.0 * np.eye(2),
        ...                    [[0, 1], [1, 2]], l0=2.0, mu=1.0, lam=0.5, kind=0)
        >>> np.asarray(patch_nodes(net, net.positions, net.box, 0, 1.5)).tolist()
        [True, True, False]
        >>> np.asarray(patch_nodes(net, net.positions, net.box, 0, 2.6)).tolist()  # periodic
        [True, True, True]
    """
    i, j = net.bonds[bond, 0], net.bonds[bond, 1]
    image = 0.0 - jnp.round(net.positions[j] - net.positions[i])
    mid = positions[i] + 0.5 * (positions[j] + image - positions[i])
    u = positions - mid
    d = (u - jnp.round(u)) @ box.T
    return (jnp.sum(d * d, axis=-1) < radius**2) & net.node_valid


def patch_decides(net: Network, positions, box, free, margin) -> jax.Array:
    """Whether a patch state decides the next round as a full relaxation would (module
    docstring): bonds outside the patch below ``1 - margin``, the most strained above
    ``1 + margin`` and the next more than ``margin`` below it.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.loading import strained_box
        >>> ring = toy.ring()      # a ring of 3 along y, one weak (threshold 0.2)
        >>> box, every = strained_box(ring.box, 0.3), np.ones(3, bool)
        >>> bool(patch_decides(ring, ring.positions, box, every, 0.02))     # 1.5 against 0.6
        True
        >>> bool(patch_decides(ring, ring.positions, box, every, 0.95))     # within the margin
        False
    """
    q = load_ratio(net, positions, box)
    inside = free[net.bonds[:, 0]] | free[net.bonds[:, 1]]
    outside = jnp.max(jnp.where(inside, -jnp.inf, q), initial=-jnp.inf)
    top = jax.lax.top_k(jnp.where(inside, q, -jnp.inf), 2)[0]
    return (outside < 1.0 - margin) & (top[0] > 1.0 + margin) & (top[1] < top[0] - margin)


def patch_cascade(net: Network, positions, box, settings: FireSettings = FireSettings(),
                  max_rounds: int = 1_000_000, break_ratio=None, warm=None, *,
                  radius: float, margin: float) -> CascadeResult:
    """The quasistatic cascade with each round relaxed in a patch first (module docstring).

    Same arguments and result as `breaking.rules.quasistatic_cascade` (FIRE minimisers only:
    ``warm`` must be None), plus the patch ``radius`` (real units) and decision ``margin``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.loading import strained_box
        >>> c = patch_cascade(ring, ring.positions, strained_box(ring.box, 0.3),
        ...                   FireSettings(force_tol=1e-10), radius=1.0, margin=0.02)
        >>> np.asarray(c.network.intact).tolist(), bool(c.completed), int(c.patches)
        ([True, False, True], True, 0)
    """
    ratios0 = jnp.full(net.l0.shape, jnp.nan) if break_ratio is None else break_ratio
    zero = jnp.zeros((), jnp.int32)

    def unfinished(n, s):
        return most_strained(n, s, box)[1]

    def cond(c):
        return c.fresh | (unfinished(c.network, c.relax.positions) & (c.rounds < max_rounds)
                          & c.ok)

    def body(c):
        n, r, fresh = c.network, c.relax, c.fresh
        i, _, ratio = most_strained(n, r.positions, box)
        over = jnp.zeros(n.l0.shape, bool).at[i].set(~fresh)
        n = n.with_intact(n.intact & ~over)

        def patch():  # FIRE on the patch alone: the held nodes are not degrees of freedom
            free = patch_nodes(n, r.positions, box, i, radius)
            held = eqx.tree_at(lambda m: m.node_valid, n, n.node_valid & free)
            rp = settings.relax(held, box, r.positions)
            return rp, rp.converged & patch_decides(n, rp.positions, box, free, margin)

        def first():  # the first pass relaxes the given state in full
            z = jnp.zeros((), r.positions.dtype)
            return relax_result(r.positions, z, z, z, 0, False), jnp.zeros((), bool)

        rp, good = jax.lax.cond(fresh, first, patch)
        patch_steps = rp.steps
        new = jax.lax.cond(good, lambda: rp, lambda: settings.relax(n, box, rp.positions))
        new = eqx.tree_at(lambda m: m.steps, new, jnp.where(good, 0, new.steps))
        broken = c.broken + jnp.stack([jnp.sum(over & (n.kind == SACRIFICIAL)),
                                       jnp.sum(over & (n.kind != SACRIFICIAL))]).astype(jnp.int32)
        return _Rounds(n, new, broken, c.rounds + (~fresh).astype(jnp.int32),
                       c.steps + patch_steps + new.steps, (c.ok | fresh) & new.converged,
                       jnp.where(over, ratio, c.ratios), c.patches + good.astype(jnp.int32),
                       jnp.zeros((), bool))

    init = _Rounds(net, unrelaxed(positions), jnp.zeros(2, jnp.int32), zero, zero,
                   jnp.ones((), bool), ratios0, zero, jnp.ones((), bool))
    c = jax.lax.while_loop(cond, body, init)
    done = c.ok & ~unfinished(c.network, c.relax.positions)
    return CascadeResult(network=c.network, relax=c.relax, n_broken=c.broken, rounds=c.rounds,
                         fire_steps=c.steps, completed=done, break_ratio=c.ratios, solves=zero,
                         factorizations=zero, warm=None, patches=c.patches)
