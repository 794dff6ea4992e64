"""The overdamped cascade rule, the one of the authors' code: after the first break, the
overdamped dynamics ``dr/dt = F`` (drag 1), testing and breaking bonds at every time step, by
adaptive Euler-Heun or Runge-Kutta-Chebyshev (`dnet_jax.minimise.rkc`) steps, its slow tail
optionally
handed to a minimiser. `dnet_jax.breaking` holds the other rules and re-exports this one.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ..minimise import rkc
from ..minimise.result import unrelaxed
from .rules import CascadeResult, most_strained, work_counts
from ..energy import bond_vectors, node_forces, spring_forces, total_energy
from ..network import SACRIFICIAL, Network
from ..minimise.fire import FireSettings, Minimiser, force_norms, relax_result

OVERDAMPED_SCHEMES = {"heun": 1e-3, "rkc": 1e-5}
"""The overdamped rule's integration schemes and each one's default error tolerance ``atol``."""
DT_CAP = 0.5
"""The time step is capped at ``DT_CAP / max_i sum_b k_b``, below the explicit scheme's stability
limit by Gershgorin (docstring of `overdamped_cascade`)."""
HEUN_SAFETY, HEUN_SHRINK = 0.9, 0.2
"""Euler-Heun's step control: the next step is the last times ``HEUN_SAFETY sqrt(atol / err)``
(its local error is second order in the step), clipped to ``[HEUN_SHRINK, MAX_GROWTH]``."""
RKC_SAFETY, RKC_SHRINK = 0.8, 0.1
"""RKC's step control, the same with the constants of Sommeijer, Shampine & Verwer's RKC."""
MAX_GROWTH = 5.0
"""The most a step may grow from one accepted step to the next."""
RKC_ERR_Y, RKC_ERR_F = 0.8, 0.4
"""RKC's local error estimate ``0.8 (y_n - y_n+1) + 0.4 h (F_n + F_n+1)`` (Sommeijer et al.)."""
TINY = 1e-300
"""Guard of divisions by an error or a stiffness that is zero (float64; in float32 it is 0 and
the division gives inf, which the clips bound)."""
RKC_MAX_STAGES = 1000
"""The most stages of one RKC step (a step size limit ``BETA RKC_MAX_STAGES**2 / lambda_max``)."""


def stable_dt(net: Network):
    """The explicit time step cap ``DT_CAP / max_i sum_b k_b`` of the overdamped flow (the
    Gershgorin bound of `overdamped_cascade`'s docstring; ``2 / stable_dt`` bounds the largest
    decay rate, which sets an RKC step's stage count).

    Examples:
        >>> from dnet_jax import toy
        >>> float(stable_dt(toy.ring()))      # each node of the ring: two springs, mu / l0 = 1
        0.25
    """
    k = net.mu / net.l0 * net.active
    k_node = (jax.ops.segment_sum(k, net.bonds[:, 0], net.n_nodes)
              + jax.ops.segment_sum(k, net.bonds[:, 1], net.n_nodes))
    return DT_CAP / jnp.maximum(jnp.max(k_node), TINY)


class _Flow(eqx.Module):
    """The carry of the overdamped integration."""

    network: Network  # with the bonds broken so far
    s: Array  # fractional positions, (n, 2)
    f: Array  # real forces at s, (n, 2)
    rms: Array  # rms force at s
    top: Array  # largest strain / lam of the intact bonds at s
    dt: Array  # the next time step
    broken: Array  # bonds broken, (2,): sacrificial, matrix
    steps: Array  # accepted time steps
    evals: Array  # force evaluations (and the minimiser's steps after a hand-off)
    ratios: Array  # strain / lam of each bond when it broke, (b,)
    allow: Array  # a hand-off may still be tried
    done: Array  # a hand-off was accepted
    relax: Any  # the hand-off's relaxation
    warm: Any  # the minimiser's warm start
    work: Array  # solves and factorisations of the hand-off, (2,)


def overdamped_cascade(net: Network, positions, box, settings: Minimiser = FireSettings(),
                       max_rounds: int = 1_000_000, break_ratio=None, warm=None,
                       atol: float | None = None, dt_reset: float = 1e-4,
                       max_steps: int = 2_000_000, handoff: float = 0.0,
                       handoff_margin: float = 0.0, scheme: str = "rkc") -> CascadeResult:
    """The rule of the authors' own code: after the first break, overdamped dynamics.

    The most strained over-threshold bond breaks; then ``dr/dt = F`` (drag 1) is integrated with
    an adaptive scheme (``scheme``, below; time step reset to ``dt_reset`` after every break),
    breaking every over-threshold bond after each accepted step, until the rms force is below
    ``settings.force_tol`` (or ``max_steps`` force evaluations). ``rounds`` counts accepted
    steps; ``fire_steps`` counts force evaluations (plus the minimiser's steps after a
    hand-off).

    ``scheme = "heun"``: explicit Euler-Heun, absolute error tolerance ``atol`` (default 1e-3)
    on the step's displacement. ``scheme = "rkc"`` (the default since dnet_jax 0.2.0): second-order
    Runge-Kutta-Chebyshev (`dnet_jax.minimise.rkc`), as many stages per step as its stability needs,
    tolerance ``atol`` (default 1e-5) on its local error estimate (real units): the stiff tail
    costs about ``sqrt(lambda_max)`` instead of ``lambda_max`` force evaluations per unit time
    (``docs/engine.md`` measures both).

    The time step is also capped at ``1 / (2 max_i sum_b k_b)``: by Gershgorin, with the
    tension terms ``T / l <= k`` of stretched bonds, ``lambda_max <= 4 max_i sum_b k_b``, so the
    cap stays below the explicit scheme's stability limit ``2 / lambda_max``. An absolute error
    test alone cannot see an instability at small force amplitude, and without the cap the rms
    force stalls near ``atol / dt``.

    **Hand-off** (``handoff > 0``). The dynamics matters while it decides which bonds break;
    its slow tail (the softest modes relax at the rate ``lambda_min``, after of order
    ``lambda_max / lambda_min`` capped steps) only settles an equilibrium. Once the rms force is
    below ``handoff`` and every intact bond is below ``1 - handoff_margin`` of its threshold,
    the minimiser (``settings``, from ``warm``) relaxes the rest. Its equilibrium is accepted if no
    bond is over threshold there
    and it converged; otherwise the integration goes on from the hand-off state to the end, as
    without hand-off. What this leaves out: a bond that the remaining flow would carry over
    threshold and back below it (a transient overshoot) breaks in the full integration and not
    after a hand-off; at rms force ``handoff`` the remaining motion is slow and near-monotone,
    and ``docs/engine.md`` measures the difference (the margin keeps bonds near threshold under
    the dynamics). ``handoff = 0`` integrates to the end.

    Examples:
        The ring stretched to 0.3: its weak bond breaks and the open chain relaxes, as under the
        quasistatic rule. At 0.6 every bond is over threshold: the quasistatic rule breaks one
        and the relaxation unloads the others, but the dynamics breaks them all before they have
        moved (each bond's strain relaxes in time, not at once).

        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.loading import strained_box
        >>> from dnet_jax.minimise.fire import FireSettings
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> c = overdamped_cascade(ring, ring.positions, strained_box(ring.box, 0.3),
        ...                        FireSettings(force_tol=1e-10))
        >>> np.asarray(c.network.intact).tolist(), bool(c.completed)
        ([True, False, True], True)
        >>> c = overdamped_cascade(ring, ring.positions, strained_box(ring.box, 0.6),
        ...                        FireSettings(force_tol=1e-10))
        >>> np.asarray(c.n_broken).tolist()
        [3, 0]
    """
    if scheme not in OVERDAMPED_SCHEMES:
        raise ValueError(f"scheme must be one of {list(OVERDAMPED_SCHEMES)}, got {scheme!r}")
    atol = OVERDAMPED_SCHEMES[scheme] if atol is None else atol
    tol = settings.force_tol
    ratios0 = jnp.full(net.l0.shape, jnp.nan) if break_ratio is None else break_ratio
    i, first, ratio = most_strained(net, positions, box)
    n0 = net.with_intact(jnp.where(first, net.intact.at[i].set(False), net.intact))
    broken0 = jnp.where(first, jnp.zeros(2, jnp.int32).at[
        jnp.where(net.kind[i] == SACRIFICIAL, 0, 1)].set(1), jnp.zeros(2, jnp.int32))
    ratios0 = jnp.where(first, ratios0.at[i].set(ratio), ratios0)
    inv_box_t = jnp.linalg.inv(box).T
    to_frac = lambda d: d @ inv_box_t
    dt_cap = stable_dt(net)
    handoff = jnp.asarray(handoff, positions.dtype)
    below = 1.0 - jnp.asarray(handoff_margin, positions.dtype)
    warm = settings.prepare(net, positions, box) if warm is None else warm

    def force(n, s):
        return spring_forces(n, s, box)[0]

    def top_ratio(n, strain):  # the largest strain / lam of the intact bonds
        return jnp.max(jnp.where(n.active, strain / n.lam, -jnp.inf))

    # The loop carries the rms force and the largest load ratio of the current state, so the
    # tests of `cond` and `ready` cost no pass over the bonds; a step makes two passes (the
    # Heun predictor's force, then the strains and the force at the new state together).
    def cond(c):
        return first & ~c.done & (c.rms >= tol) & (c.evals < max_steps)

    def settle(c, ok, s_new, d, l, dt_grown, dt_max, cost, f_intact=None):
        """The carry after a step to ``s_new`` (kept where ``ok``; ``d``, ``l``: its bond
        vectors and lengths): the strains there decide the breaks, the force there is that of
        the bonds still intact after them (``f_intact``: the force before any break, where the
        step already has it), one pass."""
        n, f1, rms, top, broken = c.network, c.f, c.rms, c.top, c.broken
        strain = l / n.l0 - 1.0
        ratio = jnp.where(n.active, strain / n.lam, -jnp.inf)
        over = ok & (ratio > 1.0)
        any_over = jnp.any(over)
        n_new = n.with_intact(n.intact & ~over)
        f_new = (node_forces(n_new, d, l) if f_intact is None else
                 jax.lax.cond(any_over, lambda: node_forces(n_new, d, l), lambda: f_intact))
        broken = broken + jnp.stack([jnp.sum(over & (n.kind == SACRIFICIAL)),
                                     jnp.sum(over & (n.kind != SACRIFICIAL))]).astype(jnp.int32)
        dt_new = jnp.minimum(jnp.where(any_over, dt_reset, dt_grown), dt_max)
        f_new = jnp.where(ok, f_new, f1)
        rms = jnp.where(ok, force_norms(n_new, f_new)[0], rms)
        top = jnp.where(ok, top_ratio(n_new, strain), top)
        return eqx.tree_at(
            lambda c: (c.network, c.s, c.f, c.rms, c.top, c.dt, c.broken, c.steps, c.evals,
                       c.ratios), c,
            (n_new, s_new, f_new, rms, top, dt_new, broken, c.steps + ok.astype(jnp.int32),
             c.evals + cost, jnp.where(over, ratio, c.ratios)))

    def step(c):  # Euler-Heun
        n, s, f1, dt = c.network, c.s, c.f, c.dt
        s_e = s + to_frac(dt * f1)
        f2 = force(n, s_e)
        err = jnp.max(jnp.abs(0.5 * dt * (f2 - f1)))
        ok = err <= atol
        s_new = jnp.where(ok, s + to_frac(0.5 * dt * (f1 + f2)), s)
        d = bond_vectors(n, s_new, box)
        l = jnp.sqrt(jnp.sum(d * d, axis=-1))
        grow = jnp.clip(HEUN_SAFETY * jnp.sqrt(atol / jnp.maximum(err, TINY)), HEUN_SHRINK,
                        MAX_GROWTH)
        return settle(c, ok, s_new, d, l, dt * grow, dt_cap, 2)

    rho = 2.0 / dt_cap  # the Gershgorin bound on lambda_max (see above)
    real = lambda v: v @ box.T
    h_max = rkc.BETA * RKC_MAX_STAGES**2 / rho

    def step_rkc(c):  # one RKC step of as many stages as its stability needs
        n, s, f1, dt = c.network, c.s, c.f, c.dt
        stages = rkc.rkc_stages(dt, rho, RKC_MAX_STAGES)
        s_try = rkc.rkc_step(lambda x: force(n, x), s, f1, dt, stages, to_frac)
        d = bond_vectors(n, s_try, box)
        l = jnp.sqrt(jnp.sum(d * d, axis=-1))
        f_end = node_forces(n, d, l)  # before any break: the error estimate's
        err = jnp.max(jnp.abs(RKC_ERR_Y * real(s - s_try) + RKC_ERR_F * dt * (f1 + f_end)))
        ok = err <= atol
        grow = jnp.clip(RKC_SAFETY * jnp.sqrt(atol / jnp.maximum(err, TINY)), RKC_SHRINK,
                        MAX_GROWTH)
        return settle(c, ok, jnp.where(ok, s_try, s), d, l, dt * grow, h_max, stages, f_end)

    advance_one = step_rkc if scheme == "rkc" else step

    def hand_off(c):
        n, s, f, rms, top = c.network, c.s, c.f, c.rms, c.top
        r, warm = settings.relax_warm(n, box, s, c.warm)
        f_take, strain = spring_forces(n, r.positions, box)
        top_take = top_ratio(n, strain)
        take = r.converged & (top_take <= 1.0)   # converged, and no bond over threshold
        # accepted: the minimiser's equilibrium ends the cascade; refused: integrate on from s
        f = jnp.where(take, f_take, f)
        rms = jnp.where(take, force_norms(n, f_take)[0], rms)
        top = jnp.where(take, top_take, top)
        return _Flow(n, jnp.where(take, r.positions, s), f, rms, top, c.dt, c.broken, c.steps,
                     c.evals + r.steps, c.ratios, jnp.zeros((), bool), take, r, warm,
                     c.work + work_counts(r))

    def ready(c):
        return c.allow & (handoff > 0) & (c.rms < handoff) & (c.top <= below)

    def body(c):  # integrate until done or ready for the hand-off, then hand off once
        c = jax.lax.while_loop(lambda c: cond(c) & ~ready(c), advance_one, c)
        return jax.lax.cond(cond(c) & ready(c), hand_off, lambda c: c, c)

    zero = jnp.zeros((), jnp.int32)
    f0, strain0 = spring_forces(n0, positions, box)
    init = _Flow(n0, positions, f0, force_norms(n0, f0)[0], top_ratio(n0, strain0),
                 jnp.asarray(dt_reset, positions.dtype), broken0, zero, zero, ratios0,
                 jnp.ones((), bool), jnp.zeros((), bool), unrelaxed(positions), warm,
                 jnp.zeros(2, jnp.int32))
    c = jax.lax.while_loop(cond, body, init)
    n, s, f, rms, top, broken, k, evals = c.network, c.s, c.f, c.rms, c.top, c.broken, \
        c.steps, c.evals
    ratios, handed, r_h, warm, work = c.ratios, c.done, c.relax, c.warm, c.work
    fmax = force_norms(n, f)[1]
    r = relax_result(s, total_energy(n, s, box), rms, fmax, evals,
                     jnp.where(handed, r_h.converged, rms < tol))
    done = r.converged & (top <= 1.0)   # the carried largest load ratio of the final state
    return CascadeResult(network=n, relax=r, n_broken=broken, rounds=k, fire_steps=evals,
                         completed=done, break_ratio=ratios, solves=work[0],
                         factorizations=work[1], warm=warm)
