"""Bond breaking: over-threshold detection and the quasistatic cascade rule.

A bond breaks once its strain ``(l - l0) / l0`` exceeds its threshold ``lam`` (``lam_s`` or
``lam_m``); compression never breaks a bond, and broken bonds stay broken. Breaking flips the
``intact`` mask, so shapes never change and jitted code never recompiles.

The *quasistatic* cascade (the paper's rule, ``shared/MODEL.md`` step 3): while any intact bond
is over its threshold, break the most strained one (largest ``strain / lam``; ties go to the
lowest index) and relax fully with FIRE. Everything runs inside one jitted ``lax.while_loop``.
The *all* rule (:func:`all_cascade`) breaks every over-threshold bond at once before each
relaxation: faster, and never fewer breaks. These are the building blocks of the
stretch-to-failure protocol.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .energy import bond_strains
from .network import SACRIFICIAL, Network
from .relax import FireSettings, RelaxResult, relax


def load_ratio(net: Network, positions, box) -> Float[Array, " b"]:
    """``strain / lam`` for active bonds and ``-inf`` for broken or padding ones, shape ``(b,)``.

    A bond is over its threshold where this exceeds 1.
    """
    return jnp.where(net.active, bond_strains(net, positions, box) / net.lam, -jnp.inf)


def over_threshold(net: Network, positions, box) -> Bool[Array, " b"]:
    """Active bonds whose strain exceeds their threshold, shape ``(b,)``."""
    return load_ratio(net, positions, box) > 1.0


def most_strained(net: Network, positions, box):
    """``(index, over, ratio)``: the active bond with the largest ``strain / lam``, whether that
    ratio exceeds 1, and the ratio."""
    r = load_ratio(net, positions, box)
    i = jnp.argmax(r)
    return i, r[i] > 1.0, r[i]


class CascadeResult(eqx.Module):
    """Outcome of a cascade run to completion.

    Attributes:
        network: the network with its new intact mask.
        relax: the last relaxation (positions, energy, forces, converged).
        n_broken: bonds broken in this cascade, ``(2,)``: sacrificial, matrix.
        rounds: break-and-relax rounds.
        fire_steps: FIRE steps summed over the rounds.
        completed: True when no intact bond is over threshold and every relaxation converged
            (False if ``max_rounds`` ran out or a relaxation did not converge).
        break_ratio: ``strain / lam`` of each bond when it broke (NaN if it has not), ``(b,)``.
    """

    network: Network
    relax: RelaxResult
    n_broken: Int[Array, " 2"]
    rounds: Int[Array, ""]
    fire_steps: Int[Array, ""]
    completed: Bool[Array, ""]
    break_ratio: Float[Array, " b"]


def quasistatic_cascade(net: Network, positions, box, settings: FireSettings = FireSettings(),
                        max_rounds: int = 1_000_000, break_ratio=None) -> CascadeResult:
    """Break the most strained over-threshold bond and relax, until none is over threshold.

    ``positions`` should be a relaxed state in ``box``; ``break_ratio`` (``(b,)``, NaN for
    unbroken bonds) is carried over from earlier cascades. Jit-compatible and vmappable.
    """
    r0 = relax(net, box, positions, settings)
    ratios0 = jnp.full(net.l0.shape, jnp.nan) if break_ratio is None else break_ratio

    def cond(c):
        n, r, _, k, _, ok, _ = c
        return most_strained(n, r.positions, box)[1] & (k < max_rounds) & ok

    def body(c):
        n, r, broken, k, steps, ok, ratios = c
        i, _, ratio = most_strained(n, r.positions, box)
        n = n.with_intact(n.intact.at[i].set(False))
        broken = broken.at[jnp.where(n.kind[i] == SACRIFICIAL, 0, 1)].add(1)
        r = relax(n, box, r.positions, settings)
        return n, r, broken, k + 1, steps + r.steps, ok & r.converged, ratios.at[i].set(ratio)

    init = (net, r0, jnp.zeros(2, jnp.int32), jnp.zeros((), jnp.int32), r0.steps, r0.converged,
            ratios0)
    n, r, broken, k, steps, ok, ratios = jax.lax.while_loop(cond, body, init)
    done = ok & ~most_strained(n, r.positions, box)[1]
    return CascadeResult(network=n, relax=r, n_broken=broken, rounds=k, fire_steps=steps,
                         completed=done, break_ratio=ratios)


def all_cascade(net: Network, positions, box, settings: FireSettings = FireSettings(),
                max_rounds: int = 1_000_000, break_ratio=None) -> CascadeResult:
    """The faster ``all`` rule: break every over-threshold bond at once, relax, repeat.

    Fewer relaxations than the quasistatic rule, at the price of breaking bonds that the
    quasistatic rule would have unloaded first (it can only break more). Same result type.
    """
    r0 = relax(net, box, positions, settings)
    ratios0 = jnp.full(net.l0.shape, jnp.nan) if break_ratio is None else break_ratio

    def cond(c):
        n, r, _, k, _, ok, _ = c
        return jnp.any(over_threshold(n, r.positions, box)) & (k < max_rounds) & ok

    def body(c):
        n, r, broken, k, steps, ok, ratios = c
        ratio = load_ratio(n, r.positions, box)
        over = ratio > 1.0
        n = n.with_intact(n.intact & ~over)
        broken = broken + jnp.stack([jnp.sum(over & (n.kind == SACRIFICIAL)),
                                     jnp.sum(over & (n.kind != SACRIFICIAL))]).astype(jnp.int32)
        r = relax(n, box, r.positions, settings)
        return (n, r, broken, k + 1, steps + r.steps, ok & r.converged,
                jnp.where(over, ratio, ratios))

    init = (net, r0, jnp.zeros(2, jnp.int32), jnp.zeros((), jnp.int32), r0.steps, r0.converged,
            ratios0)
    n, r, broken, k, steps, ok, ratios = jax.lax.while_loop(cond, body, init)
    done = ok & ~jnp.any(over_threshold(n, r.positions, box))
    return CascadeResult(network=n, relax=r, n_broken=broken, rounds=k, fire_steps=steps,
                         completed=done, break_ratio=ratios)


CASCADE_RULES = {"quasistatic": quasistatic_cascade, "all": all_cascade}
