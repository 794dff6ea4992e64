"""Quasistatic stretch to failure: the strict protocol of ``shared/MODEL.md``, one event per call.

Each call of :func:`advance` (pure, jitted, vmappable) moves a `StretchState` to its next
recorded equilibrium:

1. Trial step ``eps + d_eps`` (an affine change of box; fractional positions are the warm start),
   relaxed with FIRE from the last accepted state to rms force ``< force_tol``.
2. No bond over threshold: accept the step. Exactly one: break it at that strain. More than one:
   bisect the step (each trial relaxed from the last accepted state) on "any bond over
   threshold" until the bracket is below ``root_tol`` in strain, which locates the first
   crossing; if two bonds still cross within it, the most strained breaks first.
3. The cascade runs to completion by the protocol's rule (``breaking.CASCADE_RULES``; the
   default is the paper's quasistatic rule).
4. The new equilibrium is recorded in an `Event`.

The host loop :func:`stretch` calls :func:`advance` until the stress has fallen below
``stop_fraction`` of its peak, or ``max_strain`` is reached. The mask changes between
minimisations; no shape changes and nothing recompiles.
"""

from __future__ import annotations

import time

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..breaking import CASCADE_RULES, over_threshold
from ..energy import stress, strained_box
from ..network import MATRIX, SACRIFICIAL, Network
from ..relax import FireSettings, relax


class StretchProtocol(eqx.Module):
    """Settings of the quasistatic protocol; the defaults are the strict paper protocol.

    Attributes:
        d_eps: strain step.
        force_tol: rms node force at which a relaxation stops.
        root_tol: strain resolution of the bisection that isolates a single break.
        max_strain: stop at this strain.
        stop_fraction: stop once the stress after the peak falls below this fraction of it.
        max_fire_steps: FIRE step limit per relaxation (reported as non-convergence).
        cascade: ``"quasistatic"`` (break the most strained, relax, repeat: the paper's rule),
            ``"all"`` (break every over-threshold bond, relax, repeat: faster) or
            ``"overdamped"`` (overdamped dynamics after the first break: the authors' code).
    """

    d_eps: float = eqx.field(static=True, default=1e-3)
    force_tol: float = eqx.field(static=True, default=1e-6)
    root_tol: float = eqx.field(static=True, default=1e-8)
    max_strain: float = eqx.field(static=True, default=3.0)
    stop_fraction: float = eqx.field(static=True, default=1e-3)
    max_fire_steps: int = eqx.field(static=True, default=200_000)
    cascade: str = eqx.field(static=True, default="quasistatic")

    def __check_init__(self):
        checks = [
            (0 < self.d_eps <= 0.1, f"d_eps must lie in (0, 0.1], got {self.d_eps}"),
            (0 < self.force_tol < 1e-2, f"force_tol must lie in (0, 1e-2), got {self.force_tol}"),
            (0 < self.root_tol < self.d_eps,
             f"root_tol must lie in (0, d_eps = {self.d_eps}), got {self.root_tol}"),
            (self.max_strain > 0, f"max_strain must be > 0, got {self.max_strain}"),
            (0 <= self.stop_fraction < 1,
             f"stop_fraction must lie in [0, 1), got {self.stop_fraction}"),
            (self.cascade in CASCADE_RULES,
             f"cascade must be one of {sorted(CASCADE_RULES)}, got {self.cascade!r}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)

    @property
    def fire(self) -> FireSettings:
        return FireSettings(force_tol=self.force_tol, max_steps=self.max_fire_steps)


class StretchState(eqx.Module):
    """Where a stretch run stands: the network (with its intact mask), the relaxed fractional
    positions ``(n, 2)``, the strain of that equilibrium, and whether the run has stopped (a
    stopped member of a vmapped batch takes zero-length steps that cost a few force
    evaluations and change nothing)."""

    network: Network
    positions: Float[Array, "n 2"]
    eps: Float[Array, ""]
    done: Bool[Array, ""]
    break_ratio: Float[Array, " b"]


class Event(eqx.Module):
    """One recorded equilibrium (after a plain step, or after a break and its cascade).

    Attributes:
        eps: strain of the equilibrium.
        broke: whether a cascade happened at this strain.
        sigma_before: ``Sigma_yy`` (total, sacrificial, matrix) just before the first break.
        stress: stress tensors after the event, ``(3, 2, 2)``: total, sacrificial, matrix.
        energy: spring energy after the event.
        n_broken: bonds broken in this event, ``(2,)``: sacrificial, matrix.
        n_intact: intact bonds after the event, ``(2,)``: sacrificial, matrix.
        relaxations: FIRE relaxations used (trial step, bisection trials, cascade rounds).
        fire_steps: FIRE steps used in total.
        converged: every relaxation of the event met ``force_tol``.
        bracket: width of the final strain bracket of the bisection (0 if none was needed).
    """

    eps: Float[Array, ""]
    broke: Bool[Array, ""]
    sigma_before: Float[Array, " 3"]
    stress: Float[Array, "3 2 2"]
    energy: Float[Array, ""]
    n_broken: Int[Array, " 2"]
    n_intact: Int[Array, " 2"]
    relaxations: Int[Array, ""]
    fire_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    bracket: Float[Array, ""]


def _sigma(net, s, box):
    st = stress(net, s, box)
    return jnp.stack([st["total"], st["sacrificial"], st["matrix"]])


def advance(state: StretchState, protocol: StretchProtocol = StretchProtocol()):
    """Move to the next recorded equilibrium. Returns ``(new_state, event)``. Pure and jittable.
    """
    net, s_acc, eps0 = state.network, state.positions, state.eps
    fire = protocol.fire

    def trial(eps):
        box = strained_box(net.box, eps)
        r = relax(net, box, s_acc, fire)
        return r, jnp.sum(over_threshold(net, r.positions, box))

    eps_hi = eps0 + jnp.where(state.done, 0.0, protocol.d_eps)
    r_hi, n_hi = trial(eps_hi)

    # Bisection on "some bond over threshold" (lo has none, hi has some), run only when the full
    # step puts more than one bond over: it locates the first crossing to root_tol in strain.
    bisect = n_hi > 1

    def cond(c):
        lo, hi, r, n, k, ok = c
        return bisect & (hi - lo > protocol.root_tol)

    def body(c):
        lo, hi, r, n, k, ok = c
        mid = 0.5 * (lo + hi)
        r_mid, n_mid = trial(mid)
        none = n_mid == 0
        r = jax.tree_util.tree_map(lambda a, b: jnp.where(none, a, b), r, r_mid)
        return (jnp.where(none, mid, lo), jnp.where(none, hi, mid), r,
                jnp.where(none, n, n_mid), k + 1, ok & r_mid.converged)

    lo, eps_hi, r_hi, n_hi, k, ok = jax.lax.while_loop(
        cond, body, (eps0, eps_hi, r_hi, n_hi, jnp.zeros((), jnp.int32), r_hi.converged))
    bracket = jnp.where(k > 0, eps_hi - lo, 0.0)
    box = strained_box(net.box, eps_hi)
    sigma_before = _sigma(net, r_hi.positions, box)[:, 1, 1]

    # The cascade (a no-op when nothing is over threshold).
    c = CASCADE_RULES[protocol.cascade](net, r_hi.positions, box, fire,
                                        break_ratio=state.break_ratio)
    new = c.network
    kind = new.kind
    n_intact = jnp.stack([jnp.sum(new.active & (kind == SACRIFICIAL)),
                          jnp.sum(new.active & (kind == MATRIX))]).astype(jnp.int32)
    event = Event(
        eps=eps_hi, broke=n_hi > 0, sigma_before=sigma_before,
        stress=_sigma(new, c.relax.positions, box), energy=c.relax.energy,
        n_broken=c.n_broken, n_intact=n_intact,
        relaxations=1 + k + c.rounds, fire_steps=r_hi.steps + c.fire_steps,
        converged=ok & c.completed, bracket=bracket)
    return StretchState(new, c.relax.positions, eps_hi, state.done, c.break_ratio), event


advance_jit = jax.jit(advance)


def initial_state(net: Network, eps: float = 0.0) -> StretchState:
    """A stretch state at strain ``eps`` from the network's own (relaxed) positions."""
    return StretchState(net, net.positions, jnp.asarray(eps, net.positions.dtype),
                        jnp.zeros((), bool), jnp.full(net.l0.shape, jnp.nan, net.l0.dtype))


def stretch(net: Network, protocol: StretchProtocol = StretchProtocol(), state=None,
            callback=None, history=None):
    """Stretch one network to failure: call :func:`advance_jit` until :func:`should_stop`.

    Args:
        net: a relaxed network at zero strain.
        protocol: protocol settings.
        state: optional `StretchState` to continue from.
        callback: optional ``f(state, event, wall_s)`` called after every event (progress,
            writing).
        history: events already recorded before ``state`` (when continuing a run); they count
            for the stop rule and are returned with the new ones.

    Returns:
        ``(state, events)``: the final state and the list of `Event` records (host arrays).
    """
    state = initial_state(net) if state is None else state
    events = [] if history is None else list(history)
    if events and should_stop(events, protocol):
        return state, events
    while True:
        t = time.perf_counter()
        state, ev = advance_jit(state, protocol)
        ev = jax.device_get(ev)
        events.append(ev)
        if callback is not None:
            callback(state, ev, time.perf_counter() - t)
        if should_stop(events, protocol):
            break
    return eqx.tree_at(lambda s: s.done, state, jnp.ones((), bool)), events


def should_stop(events, protocol: StretchProtocol) -> bool:
    """Stop rule on a member's host-side event list: ``max_strain`` reached, or the stress has
    fallen below ``stop_fraction`` of its peak after at least one break."""
    last = events[-1]
    if float(last.eps) >= protocol.max_strain:
        return True
    peak = max(float(e.stress[0, 1, 1]) for e in events)
    broke = any(bool(e.broke) for e in events)
    return broke and peak > 0 and float(last.stress[0, 1, 1]) < protocol.stop_fraction * peak


advance_batch = jax.jit(jax.vmap(advance, in_axes=(0, None)))


def stretch_batch(nets: Network, protocol: StretchProtocol = StretchProtocol()):
    """Stretch a batch of networks (stacked along axis 0, e.g. by `network.stack` or by
    ``jax.vmap``-style parameter sets) with one vmapped event per call; each member follows
    its own events and stops by its own rule.

    Returns ``(states, histories)``: the batched final state and one event list per member.
    """
    b = nets.positions.shape[0]
    state = jax.vmap(initial_state)(nets)
    histories = [[] for _ in range(b)]
    done = [False] * b
    while not all(done):
        state, ev = advance_batch(state, protocol)
        ev = jax.device_get(ev)
        for i in range(b):
            if not done[i]:
                histories[i].append(jax.tree_util.tree_map(lambda x: x[i], ev))
                done[i] = should_stop(histories[i], protocol)
        state = eqx.tree_at(lambda s: s.done, state, jnp.asarray(done))
    return state, histories
