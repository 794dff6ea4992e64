"""The event kernel: one recorded equilibrium per call, along any loading, forward or backward.

Every scene drives this kernel. Each call of :func:`advance_warm` (pure, jitted, vmappable;
:func:`advance` without the warm start) moves a `StretchState` towards a target value of the
control parameter (the applied strain of the protocol's loading, `dnet_jax.loading`):

1. Step the control parameter by ``d_eps`` towards the target (never past it), which changes
   the boundary condition (the uniaxial stretch: the box only; fractional positions are the
   warm start, optionally extrapolated along the last step's non-affine velocity, or the
   minimiser's exact tangent ``ds/deps``; ``warm_start="chord"`` keeps a velocity through
   breaks), and relax with the protocol's minimiser to rms
   force ``< force_tol``. With ``max_skip > 1`` a step may jump several grid steps while no
   bond is predicted to cross; a jump that puts a bond over is searched back on the grid.
2. No bond over threshold: accept the step. Exactly one: break it at that grid value
   (``locate="multiple"``, the paper's wording) or locate its crossing (``locate="every"``).
   More than one: shrink the bracket [last accepted value, trial value] on "any bond over
   threshold" until it is below ``root_tol`` (by bisection, or by a safeguarded secant on each
   bond's ``strain / lam``), which locates the first crossing.
3. The cascade runs to completion by the protocol's rule (``breaking.CASCADE_RULES``).
4. The new equilibrium is recorded in an `Event`.

The event runs in the coordinate ``e = sgn eps``, which grows along the step whichever way the
loading goes, so one bracket logic serves both directions and the forward path is bit for bit
the one before backward steps existed. Nothing assumes the strain grows; stop rules are the
scene's (`scenes.stop` for the stretch). The minimiser owns its event start (``event_start``:
FIRE keeps the last velocity, Newton factorises and solves for the exact tangent) and its
host-side care (``run_event``, `scenes.stretch.advance_host`). The mask changes between
minimisations; no shape changes and nothing recompiles.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ..breaking.rules import load_ratio, work_counts
from ..minimise.result import unrelaxed
from ..energy import stress, total_energy
from ..network import MATRIX, SACRIFICIAL
from ..response.linear import affine_force
from .parts import GRID_SLACK, reached
from .protocol import DENSE_STRAIN, StretchProtocol
from .state import Event, StretchState


class _Search(eqx.Module):
    """The carry of an event's step-and-search loop (`advance_warm`): a bracket ``(lo, hi)``
    of strains with no bond over threshold at ``lo`` and some at ``hi``, and what the next
    probe needs."""

    lo: Array  # strain with no bond over threshold
    hi: Array  # strain with some over (before the first pass: the step's top)
    s_lo: Array  # relaxed positions at lo, (n, 2)
    q_lo: Array  # strain / lam of every bond at lo, (b,)
    r: Any  # the relaxation at hi (`minimise.RelaxResult`)
    q: Array  # strain / lam at hi
    n: Array  # bonds over threshold at hi
    k: Array  # probes so far
    ok: Array  # every relaxation so far converged
    sign: Array  # the side (+1, -1) of the last secant probe's shift
    w_ref: Array  # bracket width at its last halving
    j: Array  # probes since the bracket last halved (2: bisect)
    steps: Array  # minimiser steps so far
    need: Array  # the crossing must be located below the grid
    warm: Any  # the minimiser's warm start (Newton: the factor)
    work: Array  # solves and factorisations so far, (2,)
    first: Array  # the next pass is the step itself


GRID_BRACKET = 1.5
"""A bracket wider than this many grid steps ``d_eps`` spans several of them (its width is a
whole number of steps up to round-off, so any value strictly between 1 and 2 would do)."""
JUMP_REACH = 0.5
"""With ``max_skip > 1`` and no exact tangent, a jump goes at most this fraction of the way to
the predicted first crossing (the prediction extrapolates the last step linearly)."""
PROBE_OFFSETS = 3.0
"""A secant probe lies ``root_tol / PROBE_OFFSETS`` to one side of its predicted crossing, so
that two probes either side close a bracket below ``root_tol``."""
SUB_GRID = 0.5
"""A final bracket narrower than this many grid steps is a located crossing's (recorded)."""
SECANT_TRIES = 2
"""Secant probes that may fail to halve the bracket before a bisection step."""
CHORD_MIN = 0.05
"""``warm_start="chord"``: the shortest chord, in grid steps, taken as the velocity after a break
(a shorter one divides the relaxed states' residual differences by a small strain)."""
TINY = 1e-300
"""Guard of the secant's division by a load-ratio difference that is zero (float64; in float32
it is 0 and the division gives inf, which the clip to the bracket handles the same way)."""


def _sigma(net, s, box):
    st = stress(net, s, box)
    return jnp.stack([st["total"], st["sacrificial"], st["matrix"]])


def advance(state: StretchState, protocol: StretchProtocol = StretchProtocol()):
    """Move to the next recorded equilibrium. Returns ``(new_state, event)``. Pure and jittable.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes import StretchProtocol, initial_state
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)   # strict, coarse steps

        >>> state, event = advance(initial_state(ring), protocol)[:2]
        >>> round(float(event.eps), 12), bool(event.broke), bool(event.converged)
        (0.05, False, True)
    """
    return advance_warm(state, protocol)[:2]


def advance_warm(state: StretchState, protocol: StretchProtocol = StretchProtocol(), warm=None,
                 target=None):
    """:func:`advance` that also takes and returns the minimiser's warm start (Newton: the
    preconditioner, `linalg.factor.Preconditioner`, in use at the end of the event), so that
    the next event can start from it instead of a new factorisation. Returns
    ``(new_state, event, warm)``. FIRE: ``warm`` is None. Newton: a preconditioner, where
    `linalg.factor.empty` (no factor) starts afresh; ``warm=None`` starts afresh for any
    minimiser.

    ``target`` (default ``protocol.stop.max_strain``) is the control parameter the loading moves
    towards: above the state's strain the event steps forward, below it backward (unloading),
    by the same rules in either direction; a step never jumps past the grid step that reaches
    the target (the step that would pass it ends on it), and at the target (to ``GRID_SLACK``
    steps, `reached`) the event takes no step.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes import StretchProtocol, initial_state
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)
        >>> state, event, warm = advance_warm(initial_state(ring), protocol)
        >>> round(float(event.eps), 12), warm is None       # FIRE carries nothing
        (0.05, True)
        >>> back = advance_warm(state, protocol, target=0.0)[1]     # and back down
        >>> round(float(back.eps), 12) + 0.0, bool(back.broke)
        (0.0, False)
    """
    net, s_acc, eps0 = state.network, state.positions, state.eps
    warm = protocol.minimiser.no_warm(net, s_acc) if warm is None else warm
    loading = protocol.loading
    relaxer = protocol.minimiser
    step_s = protocol.stepping
    every = step_s.locate == "every"
    chord = step_s.warm_start == "chord"
    extrapolate = chord or step_s.warm_start == "extrapolate"
    # the step starts along the velocity (extrapolated, or the minimiser's exact tangent)
    follow = extrapolate or relaxer.exact_tangent
    secant = step_s.root_method == "secant"
    dtype = s_acc.dtype
    target = protocol.stop.max_strain if target is None else target
    # The event runs in the coordinate e = sgn eps, which grows along the step whichever way
    # the loading goes (a product with +-1 is exact: forward, e is eps bit for bit).
    sgn = jnp.where(jnp.asarray(target, dtype) < eps0, -1.0, 1.0).astype(dtype)
    e0 = sgn * eps0

    def box_at(e):
        return loading.box(net.box, sgn * e)

    box0 = box_at(e0)
    q_acc = load_ratio(net, s_acc, box0)
    # One start for the whole event (Newton: a factor of the tangent at this equilibrium or
    # the one carried over, which every relaxation of the event reuses while it preconditions
    # well, and the exact tangent ds/deps).
    warm0, velocity, start_solves, start_factors = relaxer.event_start(
        net, s_acc, box0, lambda: affine_force(net, s_acc, eps0, loading), state.velocity,
        warm)
    velocity = sgn * velocity  # ds/de

    free = loading.constrained(net)  # the network the minimiser moves (held nodes fixed)

    def trial(e, start, warm):
        box = box_at(e)
        r, warm = relaxer.relax_warm(free, box, start, warm)
        q = load_ratio(net, r.positions, box)
        return r, q, jnp.sum(q > 1.0), warm

    d = step_s.d_eps
    delta = step_s.root_tol / PROBE_OFFSETS
    m_left = jnp.maximum(jnp.ceil((sgn * target - e0) / d - GRID_SLACK), 1.0)
    if step_s.max_skip > 1 or every:
        # Each bond's strain / lam extrapolated linearly from the last step (Newton: along the
        # exact tangent): the predicted distance in e to the first crossing.
        q1 = load_ratio(net, s_acc + velocity * d, box_at(e0 + d))
        dq = (q1 - q_acc) / d
        # (zero, not negative, for a bond already over threshold at the start, as after a
        # cascade that did not converge: a crossing is never predicted behind the strain)
        dist = jnp.maximum(jnp.min(jnp.where(jnp.isfinite(q_acc) & (dq > 0),
                                             (1.0 - q_acc) / dq, jnp.inf)), 0.0)
    else:
        dist = jnp.inf
    if step_s.max_skip > 1:
        # Jump m grid steps at once, to at most half the predicted distance to the first
        # crossing (an exact tangent: the grid step before it).
        reach = dist if relaxer.exact_tangent else JUMP_REACH * dist
        m = jnp.clip(jnp.floor(reach / d), 1.0, jnp.minimum(float(step_s.max_skip), m_left))
        m = jnp.where(jnp.abs(eps0) < DENSE_STRAIN, 1.0, m)  # the branch that G is fitted on
    else:
        m = 1.0
    # never past the target: the last step ends on it
    step = jnp.minimum(m * d, sgn * target - e0)
    if every and follow:
        # A crossing predicted before the next grid strain: step just past it instead.
        step = jnp.where(dist + delta < step, dist + delta, step)
    # a stopped member of a batch, or a state at its target, takes a zero-length step
    at_target = reached(e0, sgn * target, d)
    step = jnp.where(state.done | at_target, 0.0, step).astype(dtype)
    start0 = s_acc + velocity * step if follow else s_acc

    # The step's relaxation at e0 + step, then root finding on "some bond over threshold"
    # (lo has none, hi has some). While the bracket spans several grid steps (after a jump),
    # probes lie on the grid and find the first step that puts a bond over; if that step puts
    # more than one over (locate="every": any), the crossing is located to root_tol. Without
    # jumps this is exactly the strict protocol's rule. The step itself is the loop's first
    # pass (``first``), so that the minimiser appears once in the compiled loop.
    several = GRID_BRACKET * d  # a bracket wider than this spans several grid steps

    def sub_step(lo, hi, n, need):
        """Whether the crossing must be located below the grid: once a one-step bracket has
        more than one bond over (any, with locate="every"), until the bracket is below
        root_tol."""
        return need | ((hi - lo < several) & (n > (0 if every else 1)))

    def left(lo, hi, n, need):
        grid = (hi - lo > several) & (n > 0)
        return grid | (sub_step(lo, hi, n, need) & (hi - lo > step_s.root_tol))

    def cond(c):
        return c.first | (left(c.lo, c.hi, c.n, c.need) & (c.k < step_s.max_root_trials))

    def body(c):
        lo, hi, s_lo, q_lo, r, q, n, k = c.lo, c.hi, c.s_lo, c.q_lo, c.r, c.q, c.n, c.k
        sign, w_ref, j, steps, warm, first = c.sign, c.w_ref, c.j, c.steps, c.warm, c.first
        ok = c.ok
        need = sub_step(lo, hi, n, c.need)
        if secant:
            # Per-bond linear interpolation of strain / lam between the bracket ends; the first
            # predicted crossing, shifted by delta to the side that the last probe did not
            # move, so that the bracket closes from both sides (else bisect: see w_ref).
            t = jnp.where(q > 1.0, (1.0 - q_lo) / jnp.maximum(q - q_lo, TINY), jnp.inf)
            x0 = lo + jnp.clip(jnp.min(t), 0.0, 1.0) * (hi - lo)
            x0 = jnp.where(j >= SECANT_TRIES, 0.5 * (lo + hi), x0)
            x = jnp.clip(x0 + sign * delta, lo + delta, hi - delta)
            p = jnp.where(j >= SECANT_TRIES, x0, x)
        else:
            x0 = p = 0.5 * (lo + hi)
        # on the grid while the bracket spans several steps: the grid point on the side of x0
        # that the last probe did not move
        n_steps = jnp.round((hi - lo) / d)
        g = (x0 - lo) / d
        g = jnp.clip(jnp.where(sign < 0, jnp.floor(g), jnp.ceil(g)), 1.0, n_steps - 1.0)
        p = jnp.where(hi - lo > several, lo + g * d, p)
        start = (s_lo + (p - lo) / (hi - lo) * (r.positions - s_lo)) if extrapolate \
            else s_acc
        p = jnp.where(first, e0 + step, p)
        start = jnp.where(first, start0, start)
        r_p, q_p, n_p, warm = trial(p, start, warm)
        none = n_p == 0
        pick = lambda a, b: jax.tree_util.tree_map(lambda u, v: jnp.where(none, u, v), a, b)
        lo_p, hi_p = jnp.where(none, p, lo), jnp.where(none, hi, p)
        halved = hi_p - lo_p <= 0.5 * w_ref
        probe = dict(
            lo=lo_p, hi=hi_p, s_lo=pick(r_p.positions, s_lo), q_lo=pick(q_p, q_lo),
            r=pick(r, r_p), q=pick(q, q_p), n=jnp.where(none, n, n_p), k=k + 1,
            ok=ok & r_p.converged, sign=jnp.where(none, 1.0, -1.0).astype(dtype),
            w_ref=jnp.where(halved, hi_p - lo_p, w_ref), j=jnp.where(halved, 0, j + 1),
            steps=steps + r_p.steps, need=need)
        # the step: the bracket (e0, e0 + step) with the step's state at its top
        stepped = dict(
            lo=e0, hi=e0 + step, s_lo=s_acc, q_lo=q_acc, r=r_p, q=q_p, n=n_p, k=k,
            ok=r_p.converged, sign=-jnp.ones((), dtype), w_ref=step, j=j, steps=r_p.steps,
            need=jnp.zeros((), bool))
        out = jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), stepped, probe)
        return _Search(**out, warm=warm, work=c.work + work_counts(r_p),
                       first=jnp.zeros((), bool))

    zero = jnp.zeros((), jnp.int32)
    none_over = jnp.sum(q_acc > jnp.inf)  # the dtype of a count of bonds over
    init = _Search(lo=e0, hi=e0 + step, s_lo=s_acc, q_lo=q_acc, r=unrelaxed(s_acc), q=q_acc,
                   n=none_over, k=zero, ok=jnp.ones((), bool), sign=-jnp.ones((), dtype),
                   w_ref=step, j=zero, steps=zero, need=jnp.zeros((), bool), warm=warm0,
                   work=jnp.zeros(2, jnp.int32), first=jnp.ones((), bool))
    found = jax.lax.while_loop(cond, body, init)
    lo, e_hi, r_hi, n_hi, k, ok = found.lo, found.hi, found.r, found.n, found.k, found.ok
    steps, need, warm, work = found.steps, found.need, found.warm, found.work
    unfinished = left(lo, e_hi, n_hi, need)
    # the bracket of a located crossing (below the grid step; a grid search's is not recorded)
    bracket = jnp.where((k > 0) & (e_hi - lo < SUB_GRID * d), e_hi - lo, 0.0)
    eps_hi = sgn * e_hi
    box = box_at(e_hi)
    tensors_before = _sigma(net, r_hi.positions, box)
    sigma_before = loading.reported(tensors_before)

    # The cascade (a no-op when nothing is over threshold), by the protocol's rule.
    over = n_hi > 0
    rule, cascade_relaxer, extra = protocol.cascade_parts(dtype)
    c = rule(free, r_hi.positions, box, cascade_relaxer, break_ratio=state.break_ratio,
             warm=warm, **extra)
    if loading.clamps:  # the held nodes are nodes of the network again
        c = eqx.tree_at(lambda c: c.network.node_valid, c, net.node_valid)
    # The overdamped rule counts time steps in `rounds`; its dynamics is one relaxation.
    cascade_relax = over.astype(jnp.int32) if protocol.cascade.rule == "overdamped" \
        else c.rounds
    # A cascade happened if it broke a bond: a bond over threshold in a state that was not
    # converged can fall back below it when the cascade's first pass relaxes that state.
    broke = jnp.sum(c.n_broken) > 0
    new = c.network
    kind = new.kind
    n_intact = jnp.stack([jnp.sum(new.active & (kind == SACRIFICIAL)),
                          jnp.sum(new.active & (kind == MATRIX))]).astype(jnp.int32)
    event = Event(
        eps=eps_hi, broke=broke, sigma_before=sigma_before,
        stress=_sigma(new, c.relax.positions, box), energy=c.relax.energy,
        n_broken=c.n_broken, n_intact=n_intact,
        relaxations=1 + k + cascade_relax, fire_steps=steps + c.fire_steps,
        converged=ok & c.completed & ~unfinished,
        bracket=bracket, n_over=n_hi.astype(jnp.int32),
        solves=work[0] + c.solves + start_solves,
        factorizations=work[1] + c.factorizations + start_factors,
        psd_retry=jnp.zeros((), bool), energy_before=total_energy(net, r_hi.positions, box),
        conjugate_before=loading.conjugate(tensors_before[0], eps_hi))
    # Non-affine velocity ds/deps of a plain step, for the next warm start, unchanged for a
    # stopped member. After a break: zero ("extrapolate"), or ("chord") the chord from the
    # event's start to the crossing, both relaxed before the cascade, over at least
    # CHORD_MIN grid steps (else the last velocity): the broken bonds change it near them only.
    if chord:
        w = e_hi - e0
        after = jnp.where(w >= CHORD_MIN * d,
                          (r_hi.positions - s_acc) / (sgn * jnp.where(w > 0, w, 1.0)),
                          state.velocity)
    else:
        after = 0.0
    velocity = jnp.where(state.done, state.velocity,
                         jnp.where(broke, after, (c.relax.positions - s_acc)
                                   / (sgn * jnp.where(step > 0, step, 1.0))))
    new_state = StretchState(new, c.relax.positions, eps_hi, state.done, c.break_ratio,
                             velocity)
    return new_state, event, c.warm


advance_jit = jax.jit(advance)
advance_warm_jit = jax.jit(advance_warm)
