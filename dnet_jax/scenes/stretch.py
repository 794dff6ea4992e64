"""Quasistatic stretch to failure: the strict protocol of ``docs/model.md``, run event by event.

:func:`stretch` calls `advance_host` (one event: `scenes.advance`) until the stop rule
(`scenes.stop.StopRule`) ends the run: the stress has fallen below ``stop_fraction``
of its peak, or ``max_strain`` is reached; :func:`stretch_batch` does the same for a vmapped
batch, each member by its own rule. Each event, as `scenes.advance` describes it:

1. Trial step ``eps + d_eps`` (an affine change of box; fractional positions are the warm start,
   optionally extrapolated along the last step's non-affine velocity), relaxed by the
   protocol's minimiser (FIRE or Newton) to rms force ``< force_tol``, possibly jumping
   several steps while no bond is predicted to cross.
2. No bond over threshold: accept the step. Otherwise break at the grid strain
   (``locate="multiple"``, the paper's wording) or at the located crossing.
3. The cascade runs to completion by the protocol's rule (``breaking.CASCADE_RULES``).
4. The new equilibrium is recorded in an `Event` (`scenes.state`).

The state, the record, the event functions and the protocol are re-exported here, so
``from dnet_jax.scenes.stretch import advance_jit, preset, StretchState`` keeps working.
"""

from __future__ import annotations

import dataclasses
import time

import equinox as eqx
import jax
import jax.numpy as jnp

from ..network import Network
from .advance import advance, advance_jit, advance_warm, advance_warm_jit  # noqa: F401
from .protocol import (DENSE_STRAIN, FACTORS, PRESETS, ROOT_METHODS, WARM_STARTS, StopRule,  # noqa: F401
                       StretchProtocol, check_precision, preset, should_stop)
from .state import Event, StretchState, initial_state  # noqa: F401


_advance_batch = jax.jit(jax.vmap(advance, in_axes=(0, None)))


def advance_batch(state: StretchState, protocol: StretchProtocol):
    """:func:`advance` of every member of a batch (leading axis of ``state``), jitted, with no
    cascade factor limit: under ``vmap`` the switch to FIRE would run both branches."""
    cascade = dataclasses.replace(protocol.cascade, factor_limit=0)
    return _advance_batch(state, eqx.tree_at(lambda p: p.cascade, protocol, cascade))


def advance_host(state: StretchState, protocol: StretchProtocol, batched: bool = False,
                 warm=None, carry: bool = False):
    """:func:`advance_jit` (or :data:`advance_batch`) run by the protocol's minimiser
    (``minimiser.run_event``: Newton recomputes an event whose factor CHOLMOD refused with a
    safer one and flags it ``psd_retry``; FIRE needs nothing).

    With ``carry`` (single runs) the event starts from ``warm`` (:func:`advance_warm`) and
    ``(new_state, event, warm)`` is returned.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes import StretchProtocol, initial_state
        >>> state, event = advance_host(initial_state(ring), StretchProtocol(d_eps=0.05,
        ...                                                                   max_strain=0.5))[:2]
        >>> round(float(event.eps), 12), bool(event.psd_retry)
        (0.05, False)
    """
    def event(minimiser, start):
        p = eqx.tree_at(lambda q: q.minimiser, protocol, minimiser)
        if batched:
            return (*advance_batch(state, p), None)
        # the warm start's shapes in every call (Newton: `factor.empty`): one compilation
        start = minimiser.no_warm(state.network, state.positions) if start is None else start
        return advance_warm_jit(state, p, start)

    new, ev, w = protocol.minimiser.run_event(event, state.positions.shape[-2], warm)
    return (new, ev, w) if carry else (new, ev)


RENEW_EVERY = 20
"""Events between renewals of the Newton factor carried from event to event (:func:`stretch`)."""


def stretch(net: Network, protocol: StretchProtocol = StretchProtocol(), state=None,
            callback=None, history=None, renew_every: int = RENEW_EVERY):
    """Stretch one network to failure: call :func:`advance_host` until :func:`should_stop`.

    Args:
        net: a relaxed network at zero strain.
        protocol: protocol settings.
        state: optional `StretchState` to continue from.
        callback: optional ``f(state, event, wall_s)`` called after every event (progress,
            writing).
        history: events already recorded before ``state`` (when continuing a run); they count
            for the stop rule and are returned with the new ones.
        renew_every: a minimiser that carries its warm start (Newton with ``renew_cg > 0``,
            ``minimiser.carries_warm``): each event starts from the
            preconditioner the last one ended with (:func:`advance_warm`), except at event
            numbers divisible by this, which factorise afresh. A run continued from event
            ``n`` (a checkpoint) repeats the uninterrupted run's arithmetic bit for bit when
            ``n`` is such an event; results otherwise differ at round-off level
            (:mod:`dnet_jax.records.runfile` checkpoints at multiples of it).

    Returns:
        ``(state, events)``: the final state and the list of `Event` records (host arrays).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes import StretchProtocol
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)   # strict, coarse steps

        >>> state, events = stretch(ring, protocol)
        >>> [(round(float(e.eps), 6), bool(e.broke)) for e in events]   # found over at 0.25
        [(0.05, False), (0.1, False), (0.15, False), (0.2, False), (0.25, True)]
        >>> [round(float(e.stress[0, 1, 1]), 6) + 0.0 for e in events]  # 3 T l / A, then open
        [0.0175, 0.036667, 0.0575, 0.08, 0.0]
        >>> np.asarray(state.network.intact).tolist()
        [True, False, True]
    """
    state = initial_state(net) if state is None else state
    check_precision(protocol, state.positions.dtype)
    events = [] if history is None else list(history)
    rule = StopRule(protocol, events)
    if rule.stop:
        return state, events
    if not (isinstance(renew_every, int) and renew_every >= 1):
        raise ValueError(f"renew_every must be an integer >= 1, got {renew_every!r}")
    warm = None
    while True:
        t = time.perf_counter()
        if len(events) % renew_every == 0 or not protocol.minimiser.carries_warm:
            warm = None
        state, ev, warm = advance_host(state, protocol, warm=warm, carry=True)
        ev = jax.device_get(ev)
        events.append(ev)
        if callback is not None:
            callback(state, ev, time.perf_counter() - t)
        if rule.update(ev):
            break
    return eqx.tree_at(lambda s: s.done, state, jnp.ones((), bool)), events


def stretch_batch(nets: Network, protocol: StretchProtocol = StretchProtocol(),
                  compact: bool = True, callback=None):
    """Stretch a batch of networks (stacked along axis 0, e.g. by `network.stack` or by
    ``jax.vmap``-style parameter sets) with one vmapped event per call; each member follows
    its own events and stops by its own rule.

    A vmapped ``while_loop`` iterates until its slowest member is done, and a stopped member
    still rides along (zero-length steps). With ``compact`` the batch is cut down to its
    running members whenever at most half of it is still running, so finished members stop
    costing work; that recompiles ``advance_batch`` at most ``log2(batch)`` times.

    ``callback``: optional ``f(i, state, event, wall_s)`` called after each event of member
    ``i`` with its state (host arrays, padded as in ``nets``; `StretchState.unpad`), its
    event and the wall time of the batched call (writing run files, progress).

    Returns ``(states, histories)``: the batched final state (all members, in input order) and
    one event list per member.

    Examples:
        Two rings whose weak bond breaks at strain 0.2 and 0.33, stretched as one vmapped batch:
        each member is found over threshold at its own grid step and stops by its own rule.

        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.network import stack
        >>> from dnet_jax.scenes import StretchProtocol

        >>> states, histories = stretch_batch(stack([toy.ring(0.2), toy.ring(0.33)]),
        ...                                   StretchProtocol(d_eps=0.05, max_strain=0.5))
        >>> [[round(float(e.eps), 6) for e in h if e.broke] for h in histories]
        [[0.25], [0.35]]
        >>> np.asarray(states.network.intact).tolist()
        [[True, False, True], [True, False, True]]
    """
    check_precision(protocol, nets.positions.dtype)
    b = nets.positions.shape[0]
    final = jax.vmap(initial_state)(nets)
    state, members = final, list(range(b))  # the running batch and its members' indices
    histories = [[] for _ in range(b)]
    done = [False] * b
    rules = [StopRule(protocol) for _ in range(b)]
    take = lambda tree, idx: jax.tree_util.tree_map(lambda x: x[jnp.asarray(idx)], tree)

    def store(final, state, members):
        return jax.tree_util.tree_map(lambda f, x: f.at[jnp.asarray(members)].set(x),
                                      final, state)

    while not all(done):
        t = time.perf_counter()
        state, ev = advance_host(state, protocol, batched=True)
        ev = jax.device_get(ev)
        wall = time.perf_counter() - t
        host = jax.device_get(state) if callback is not None else None
        for j, i in enumerate(members):
            if not done[i]:
                histories[i].append(jax.tree_util.tree_map(lambda x: x[j], ev))
                done[i] = rules[i].update(histories[i][-1])
                if callback is not None:
                    callback(i, jax.tree_util.tree_map(lambda x: x[j], host), histories[i][-1],
                             wall)
        state = eqx.tree_at(lambda s: s.done, state, jnp.asarray([done[i] for i in members]))
        running = [j for j, i in enumerate(members) if not done[i]]
        if compact and running and 2 * len(running) <= len(members):
            final = store(final, state, members)
            state, members = take(state, running), [members[j] for j in running]
    return store(final, state, members), histories
