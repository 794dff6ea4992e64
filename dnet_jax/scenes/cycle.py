"""Cyclic loading: load to each strain in turn, unload to zero stress, reload past the last
maximum (the Mullins softening and the hysteresis of double-network gels).

The path is a sequence of *legs* on the event kernel (`scenes.advance`): leg ``2k`` loads
cycle ``k`` to ``strains[k]``, leg ``2k + 1`` unloads it until the stress work-conjugate to the
strain (`Loading.conjugate`, the force on the loading device per unit length) is zero; the
next cycle reloads from there. Bonds break by the protocol's rules on every leg, loading or
unloading (a bond along x is stretched when a uniaxial stretch is undone past zero).

* **Loading legs** step on the grid of ``d_eps`` multiples (a reload from an off-grid zero
  first steps to the next grid strain), the grid of a virgin run's steps (a located crossing
  lies off it, in either run).
* **Unloading legs** step down by ``d_eps`` until the conjugate stress of an event is at or
  below zero, then locate the zero-stress point between the last two states by the Illinois
  variant of regula falsi, each probe an event from the last state above zero (pure: the
  probes that miss are dropped, their minimiser steps counted in the event kept), to
  ``|c| <= zero_tol * max c`` of the cycle's loading or a bracket below ``root_tol`` (else
  the closest probe, flagged not converged). A step whose breaks take the stress through
  zero at a fixed strain is recorded and the zero sought above it, on the new branch. A
  damaged network may reach zero stress below zero strain; none down to ``min_strain``
  stops the run (``no_zero_stress``).
* Every grid step is relaxed (``max_skip = 1``): the work is integrated step by step
  (`analysis.work`), and a jump over several steps could also land on another branch.

Stop reasons (`CYCLE_STOPS`): ``done`` (every cycle), ``failed`` (on a loading leg the stress
fell below ``stop_fraction`` of its peak after a break), ``no_zero_stress``, ``stalled``
(``max_unconverged`` unconverged events in a row), ``no_intact_bonds``.

`cycle` runs the path; `cycle_report` turns it into the per-cycle observables of the JSON
summary (work, dissipation by breaks and by snap-throughs, residual energy and strain, reload
modulus, whether the reload rejoins the virgin curve).
"""

from __future__ import annotations

import dataclasses
import math
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..network import Network
from .advance import advance_warm_jit
from .parts import GRID_SLACK, reached
from .protocol import StretchProtocol, check_precision
from .state import initial_state

CYCLE_STOPS = ("done", "failed", "no_zero_stress", "stalled", "no_intact_bonds")
"""Why a cyclic run stopped (module docstring)."""


class CycleSettings(eqx.Module):
    """What a cyclic test does beyond its protocol: the strains of its cycles and how it finds
    zero stress.

    Attributes:
        strains: the maximum strain of each cycle, increasing, each > 0.
        min_strain: the unloading looks for zero stress down to this strain, in (-0.5, 0).
        zero_tol: the zero-stress point is located to ``|c| <= zero_tol`` times the cycle's
            largest conjugate stress, in (0, 0.1).
        max_probes: probes of the zero-stress search, >= 1.

    Examples:
        >>> CycleSettings(strains=(0.6, 1.0, 1.4)).strains
        (0.6, 1.0, 1.4)
        >>> CycleSettings(strains=(0.6, 0.5))
        Traceback (most recent call last):
        ...
        ValueError: strains must be increasing, each > 0, got (0.6, 0.5)
    """

    strains: tuple = eqx.field(static=True)
    min_strain: float = eqx.field(static=True, default=-0.2)
    zero_tol: float = eqx.field(static=True, default=1e-6)
    max_probes: int = eqx.field(static=True, default=40)

    def __init__(self, strains, min_strain=-0.2, zero_tol=1e-6, max_probes=40):
        self.strains = tuple(float(x) for x in strains)
        self.min_strain, self.zero_tol = float(min_strain), float(zero_tol)
        self.max_probes = max_probes

    def __check_init__(self):
        s = self.strains
        if not s or not all(math.isfinite(x) and x > 0 for x in s) or any(
                b <= a for a, b in zip(s, s[1:])):
            raise ValueError(f"strains must be increasing, each > 0, got {s}")
        checks = [(-0.5 < self.min_strain < 0, "min_strain must lie in (-0.5, 0)",
                   self.min_strain),
                  (0 < self.zero_tol < 0.1, "zero_tol must lie in (0, 0.1)", self.zero_tol),
                  (isinstance(self.max_probes, int) and self.max_probes >= 1,
                   "max_probes must be an integer >= 1", self.max_probes)]
        for ok, msg, got in checks:
            if not ok:
                raise ValueError(f"{msg}, got {got}")

    def saved(self) -> dict:
        """What a run file stores (``run.attrs["scene"]``), read back by ``from_saved``.

        Examples:
            >>> s = CycleSettings(strains=(0.5, 1.0))
            >>> CycleSettings.from_saved(s.saved()) == s
            True
        """
        return {"name": "cycle", **{f.name: getattr(self, f.name)
                                    for f in dataclasses.fields(self)}}

    @classmethod
    def from_saved(cls, saved: dict) -> "CycleSettings":
        """The settings a run file saved (:meth:`saved`; example there). ``snap_tol``, which
        files of 2026-12-22 saved with them, is the summary's (`cycle_files.cycle_summary`)."""
        return cls(**{k: v for k, v in saved.items() if k not in ("name", "snap_tol")})


def cycle_protocol(protocol: StretchProtocol, settings: CycleSettings) -> StretchProtocol:
    """The protocol a cyclic run runs: ``protocol`` with every grid step relaxed
    (``max_skip = 1``) and ``max_strain`` the last cycle's strain.

    Examples:
        >>> from dnet_jax.scenes import preset
        >>> p = cycle_protocol(preset("fast"), CycleSettings(strains=(0.5, 0.8)))
        >>> p.stepping.max_skip, p.stop.max_strain
        (1, 0.8)
    """
    return protocol.replace(max_skip=1, max_strain=settings.strains[-1])


@dataclasses.dataclass(frozen=True)
class CyclePath:
    """A cyclic run's path (immutable): the state after its last event, the events (host
    records), and each event's leg (``legs``) and whether it ends its leg (``leg_ends``), as
    tuples; ``reason`` (`CYCLE_STOPS`) once it stopped, None while it goes on.

    Examples:
        >>> CyclePath(None, (), (), ()).reason is None
        True
    """

    state: object
    events: tuple
    legs: tuple
    leg_ends: tuple
    reason: str | None = None


def _conjugate(loading, event) -> float:
    return float(loading.conjugate(np.asarray(event.stress)[0], float(event.eps)))


def _sigma(loading, event) -> float:
    return float(loading.reported(np.asarray(event.stress))[0])


class _Watch:
    """The stop rules of a cyclic run but ``done`` and ``no_zero_stress``, fed one event at a
    time: the stretch's (`scenes.stop.StopRule`: ``no_intact_bonds``, ``stalled``) and
    ``failed``, the stretch's stress drop judged on loading legs past the previous maximum."""

    def __init__(self, protocol):
        from .stop import StopRule

        self.protocol, self.peak, self.broke = protocol, -np.inf, False
        self.rule = StopRule(protocol)  # (its stress drop and strain limit are the legs')

    def update(self, event, loading_leg: bool, previous_max: float = 0.0) -> str | None:
        """The rule that stops the run after ``event`` (None: none). ``failed`` is judged on
        loading legs past ``previous_max``, the last cycle's maximum strain (a reload starts
        from zero stress, far below the peak, and fails only where it breaks new ground)."""
        sig = _sigma(self.protocol.loading, event)
        self.peak = max(self.peak, sig)
        self.broke = self.broke or bool(event.broke)
        self.rule.update(event)
        if self.rule.reason in ("no_intact_bonds", "stalled"):
            return self.rule.reason
        fresh = loading_leg and float(event.eps) > previous_max
        if fresh and self.broke and self.peak > 0 and \
                sig < self.protocol.stop.stop_fraction * self.peak:
            return "failed"
        return None


def replay(path: CyclePath, protocol, settings: CycleSettings):
    """The stop rules fed a recorded path: ``(watch, reason)``, the rules' state to go on with
    and why the path stopped (None: it goes on; "done" only once every leg is done).

    Examples:
        >>> path = CyclePath(None, (), (0, 0, 1), (False, True, True))
        >>> replay(path, StretchProtocol(), CycleSettings(strains=(0.1,)))[1]
        'done'
    """
    watch, reason = _Watch(protocol), None
    for ev, leg in zip(path.events, path.legs):
        reason = watch.update(ev, leg % 2 == 0, _previous_max(settings, leg)) or reason
    legs_done = (path.legs[-1] + int(path.leg_ends[-1])) if path.legs else 0
    if reason is None and legs_done >= 2 * len(settings.strains):
        reason = "done"
    if reason is None and legs_done % 2 and path.legs and path.legs[-1] == legs_done and \
            reached(-float(path.events[-1].eps), -settings.min_strain, protocol.stepping.d_eps):
        reason = "no_zero_stress"  # an unloading that found none, read back
    return watch, reason


def _previous_max(settings: CycleSettings, leg: int) -> float:
    """The maximum strain of the cycle before leg ``leg``'s (0 for the first)."""
    k = leg // 2
    return settings.strains[k - 1] if k > 0 else 0.0


def _next_grid(eps: float, d: float) -> float:
    """The first grid strain (a multiple of ``d``) above ``eps`` by more than the slack."""
    return math.floor(eps / d + GRID_SLACK) * d + d


def _with_cost(event, extra_steps: int, extra_relax: int):
    return eqx.tree_at(lambda e: (e.fire_steps, e.relaxations), event,
                       (event.fire_steps + extra_steps, event.relaxations + extra_relax))


class _Unload(eqx.Module):
    """What one unloading call gives: the state and event to record, whether they end the
    leg (the zero-stress point), and whether the strain floor was reached without it."""

    state: object
    event: object
    at_zero: bool
    floor: bool


def _locate_zero(start, c_start: float, first, protocol, tol: float, max_probes: int):
    """Illinois regula falsi for zero conjugate stress between the recorded state ``start``
    (``c_start``) and the event ``first`` from it, whose stress has the other sign; every probe
    is an event from ``start`` (pure: the misses are dropped, their cost added to the kept
    one). Returns ``(state, event)``: the probe with the smallest ``|c|``, flagged not
    converged unless ``|c| <= tol`` or the bracket closed below ``root_tol``."""
    loading = protocol.loading
    new, ev = first[0], first[1]
    e_a, c_a = float(start.eps), c_start
    e_b, c_b = float(ev.eps), _conjugate(loading, ev)
    best = (abs(c_b), new, ev)
    steps, relax, side, closed = 0, 0, 0, False
    for _ in range(max_probes):
        if abs(e_a - e_b) <= protocol.stepping.root_tol:
            closed = True
            break
        steps, relax = steps + int(ev.fire_steps), relax + int(ev.relaxations)
        target = e_b - c_b * (e_b - e_a) / (c_b - c_a)
        new, ev, _ = advance_warm_jit(start, protocol, None, target)
        e, c = float(ev.eps), _conjugate(loading, ev)  # where the kernel ended, not the target
        if abs(c) < best[0]:
            best = (abs(c), new, ev)
        if abs(c) <= tol:
            break
        if (c > 0) == (c_a > 0):
            e_a, c_a = e, c
            c_b = c_b / 2 if side == 1 else c_b
            side = 1
        else:
            e_b, c_b = e, c
            c_a = c_a / 2 if side == -1 else c_a
            side = -1
    err, new, ev = best
    ev = _with_cost(ev, steps - int(ev.fire_steps), relax - int(ev.relaxations))
    if not (err <= tol or closed):
        ev = eqx.tree_at(lambda e: e.converged, ev, np.zeros((), bool))
    return new, ev


def _unload_event(state, c_state: float, protocol, settings, c_max: float) -> _Unload:
    """One unloading event from ``state`` (conjugate stress ``c_state``, recorded): a step
    down, a step that breaks through zero stress (recorded; the search goes on from the state
    after it), or the located zero-stress point."""
    loading, d = protocol.loading, protocol.stepping.d_eps
    tol = settings.zero_tol * c_max
    locate = lambda first, c0: _Unload(*_locate_zero(state, c0, first, protocol, tol,
                                                     settings.max_probes), True, False)
    if abs(c_state) <= tol:  # the loading ended at zero stress (a network that carries none)
        new, ev, _ = advance_warm_jit(state, protocol, None, state.eps)
        return _Unload(new, ev, True, False)
    if c_state < -tol:
        # a break took the stress below zero at a fixed strain: zero lies above, on the new
        # branch; step back up (by d_eps at a time, towards the cycle's maximum) to bracket it
        up = advance_warm_jit(state, protocol, None, float(state.eps) + d)
        c_up = _conjugate(loading, up[1])
        if c_up >= -tol:
            return locate(up, c_state) if c_up > tol else _Unload(up[0], up[1], True, False)
        return _Unload(up[0], up[1], False, False)
    new, ev, _ = advance_warm_jit(state, protocol, None, settings.min_strain)
    c_hi = _conjugate(loading, ev)
    if c_hi > tol:
        return _Unload(new, ev, False, bool(reached(-float(new.eps), -settings.min_strain, d)))
    if c_hi >= -tol:
        return _Unload(new, ev, True, False)
    if bool(ev.broke) and float(ev.conjugate_before) > tol:
        return _Unload(new, ev, False, False)  # broke through zero: no zero on this branch
    return locate((new, ev), c_state)


def cycle(net: Network, protocol: StretchProtocol, settings: CycleSettings, path=None,
          callback=None) -> CyclePath:
    """Run the cyclic test (module docstring) on ``net``, or continue ``path``.

    Args:
        net: a relaxed network at zero strain (ignored when ``path`` is given).
        protocol: the stretch protocol of every leg (`cycle_protocol` sets ``max_skip = 1``).
        settings: the cycles' strains and the zero-stress search.
        path: a `CyclePath` read back from a run file (its state, events and legs), to go on
            from; None starts afresh.
        callback: ``f(state, event, wall_s, leg, leg_end)`` after every event (writing a run
            file, progress).

    Returns:
        The `CyclePath` to its end, with ``reason`` (`CYCLE_STOPS`).

    Examples:
        A chain of six springs along y (threshold 0.5) loaded to 0.1 and 0.2: nothing breaks, so
        each unloading ends at zero strain and the reload retraces the first loading.

        >>> from dnet_jax.network import make_network
        >>> import numpy as np
        >>> pos = np.stack([np.full(6, 0.5), (np.arange(6) + 0.5) / 6], axis=1)
        >>> chain = make_network(pos, 6 * np.eye(2), [[i, (i + 1) % 6] for i in range(6)],
        ...                      1.0, 1.0, 0.5, 0)
        >>> run = cycle(chain, StretchProtocol(d_eps=0.05), CycleSettings(strains=(0.1, 0.2)))
        >>> run.reason, [round(float(e.eps), 9) + 0.0 for e, end in zip(run.events,
        ...                                                  run.leg_ends) if end]
        ('done', [0.1, 0.0, 0.2, 0.0])
    """
    protocol = cycle_protocol(protocol, settings)
    if path is None:
        path = CyclePath(initial_state(net), (), (), ())
    check_precision(protocol, path.state.positions.dtype)
    loading, d = protocol.loading, protocol.stepping.d_eps
    watch, reason = replay(path, protocol, settings)
    events, legs, ends = list(path.events), list(path.legs), list(path.leg_ends)
    leg = 0 if not legs else legs[-1] + int(ends[-1])
    c_max = max([_conjugate(loading, e) for e, g in zip(events, legs)
                 if g == 2 * (leg // 2)] + [0.0])  # over this cycle's loading, as it ran
    state = path.state
    while reason is None and leg < 2 * len(settings.strains):
        k, unloading = divmod(leg, 2)
        t = time.perf_counter()
        if unloading:
            u = _unload_event(state, _conjugate(loading, events[-1]), protocol, settings,
                              c_max)
            state, ev, end, floor = u.state, u.event, u.at_zero, u.floor
        else:
            target = settings.strains[k]
            if abs(float(state.eps) / d - round(float(state.eps) / d)) > GRID_SLACK:
                target = min(target, _next_grid(float(state.eps), d))  # back on the grid
            state, ev, _ = advance_warm_jit(state, protocol, None, target)
            end, floor = bool(reached(float(state.eps), settings.strains[k], d)), False
        ev = jax.device_get(ev)
        events.append(ev)
        legs.append(leg)
        ends.append(bool(end))
        if callback is not None:
            callback(state, ev, time.perf_counter() - t, leg, bool(end))
        c_max = max(c_max, _conjugate(loading, ev)) if not unloading else c_max
        reason = watch.update(ev, not unloading, _previous_max(settings, leg))
        if reason is None and floor:
            reason = "no_zero_stress"
        if end:
            leg += 1
            c_max = 0.0 if unloading else c_max
    return CyclePath(eqx.tree_at(lambda s: s.done, state, jnp.ones((), bool)), tuple(events),
                     tuple(legs), tuple(ends), reason or "done")

