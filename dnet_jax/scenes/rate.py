"""Stretch at a finite strain rate: overdamped dynamics of the nodes while the box is strained at
a constant rate, bonds breaking the moment they cross (the paper's Fig. 5).

The nodes move as ``zeta (dr/dt - v_affine) = F``: drag against the affinely deforming
background (the solvent moves with the gel), so in fractional coordinates ``r = B(t) s``

    ds/dt = B(t)^-1 F(B(t) s) / zeta,        eps(t) = eps0 + rate t,

with ``zeta = 1``: time is in units of ``tau = zeta l0 / mu_s`` (one bond's relaxation time)
and ``rate`` in strain per ``tau``. At ``rate -> 0`` the state follows the quasistatic
equilibrium branch; at a finite rate it lags, carrying a viscous stress (the virial stress of
the springs only is reported: the drag's own stress is not part of it).

The flow is integrated by second-order Runge-Kutta-Chebyshev steps (`minimise.rkc`, as the
overdamped cascade rule), the strain carried as one more coordinate (its rate is constant, so
every stage sees the box of its own time), with the local error estimate of Sommeijer et al.
held below ``atol`` (real length units) and the stage count set by the Gershgorin bound on the
stiffest decay rate. After every accepted step every bond over threshold breaks and the step
size restarts from ``dt_start``, so a cascade is followed in time. `advance_rate` integrates
from one grid strain (a multiple of ``d_eps``) to the next and records the state there as an
`Event`; `stretch_at_rate` drives it to the stop rule of the stretch (`scenes.stop`).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ..breaking.overdamped import (MAX_GROWTH, RKC_ERR_F, RKC_ERR_Y, RKC_MAX_STAGES, RKC_SAFETY,
                                   RKC_SHRINK, TINY, stable_dt)
from ..energy import bond_vectors, node_forces, total_energy
from ..minimise import rkc
from ..network import MATRIX, SACRIFICIAL, Network
from .advance import _sigma
from .parts import GRID_SLACK
from .protocol import StretchProtocol
from .state import Event, StretchState


class RateSettings(eqx.Module):
    """The finite-rate stretch's own settings.

    Attributes:
        rate: strain per unit time ``tau = zeta l0 / mu_s``, > 0 and finite.
        atol: the RKC step's local error tolerance (real length units), in (0, 0.1).
        dt_start: the first time step of an interval and after every break (units of tau).
        max_evals: force evaluations one strain interval may take before it is recorded as
            not converged, >= 1.

    Examples:
        >>> RateSettings(rate=1e-3).rate
        0.001
        >>> RateSettings(rate=0.0)
        Traceback (most recent call last):
        ...
        ValueError: rate must be > 0 and finite (strain per tau), got 0.0
    """

    rate: float = eqx.field(static=True)
    atol: float = eqx.field(static=True, default=1e-5)
    dt_start: float = eqx.field(static=True, default=1e-2)
    max_evals: int = eqx.field(static=True, default=5_000_000)

    def __check_init__(self):
        if not (isinstance(self.rate, (int, float)) and math.isfinite(self.rate)
                and self.rate > 0):
            raise ValueError(f"rate must be > 0 and finite (strain per tau), got {self.rate}")
        if not 0 < self.atol < 0.1:
            raise ValueError(f"atol must lie in (0, 0.1), got {self.atol}")
        if not self.dt_start > 0:
            raise ValueError(f"dt_start must be > 0, got {self.dt_start}")
        if not self.max_evals >= 1:
            raise ValueError(f"max_evals must be >= 1, got {self.max_evals}")

    def saved(self) -> dict:
        """``run.attrs["scene"]`` of a finite-rate run file.

        Examples:
            >>> RateSettings(rate=0.01).saved()["name"]
            'rate'
        """
        return {"name": "rate", "rate": self.rate, "atol": self.atol,
                "dt_start": self.dt_start, "max_evals": self.max_evals}

    @classmethod
    def from_saved(cls, saved: dict) -> "RateSettings":
        """The settings a run file saved (:meth:`saved`).

        Examples:
            >>> RateSettings.from_saved(RateSettings(rate=0.01).saved()) == RateSettings(0.01)
            True
        """
        return cls(**{k: v for k, v in saved.items() if k != "name"})


class _Flow(eqx.Module):
    network: Network
    y: Array  # (n + 1, 2): fractional positions, then (eps, 0)
    f: Array  # d y / dt at y
    dt: Array
    broken: Array  # (2,)
    steps: Array
    evals: Array
    ratios: Array  # strain / lam of each bond when it broke
    sigma_before: Array  # (3,) reported stress just before the interval's first break


def advance_rate(state: StretchState, protocol: StretchProtocol, settings: RateSettings):
    """Integrate from ``state`` to the next grid strain (``d_eps`` multiples, never past
    ``max_strain``) at the settings' rate; returns ``(new_state, event)``. Pure and jittable.

    The event's ``relaxations`` counts accepted time steps, ``fire_steps`` force evaluations;
    ``sigma_before`` is the reported stress just before the interval's first break (the stress
    at its end where nothing broke); ``energy_before`` and ``conjugate_before`` are those at its
    end (under the dynamics bonds break in time, not at a fixed strain).

    Examples:
        A ring of three springs along y (weak bond threshold 0.2), its box strained at rate 1:
        the affine flow carries the nodes, so the ring stays at its quasistatic stress, and the
        weak bond breaks in the interval that crosses 0.2.

        >>> from dnet_jax import toy
        >>> from dnet_jax.scenes import initial_state
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)
        >>> state, events = initial_state(toy.ring()), []
        >>> for _ in range(5):
        ...     state, ev = advance_rate_jit(state, protocol, RateSettings(rate=1.0))
        ...     events.append(ev)
        >>> [(round(float(e.eps), 6), bool(e.broke)) for e in events]
        [(0.05, False), (0.1, False), (0.15, False), (0.2, False), (0.25, True)]
    """
    net, loading = state.network, protocol.loading
    dtype = state.positions.dtype
    d = protocol.stepping.d_eps
    eps0 = state.eps
    target = jnp.minimum((jnp.floor(eps0 / d + GRID_SLACK) + 1.0) * d,
                         protocol.stop.max_strain).astype(dtype)
    target = jnp.where(state.done, eps0, target)
    rate = jnp.asarray(settings.rate, dtype)
    free = loading.constrained(net)
    n = net.n_nodes

    def flow(nw, y):  # d y / dt: the fractional velocity, then d eps / dt
        box = loading.box(net.box, y[n, 0])
        dv = bond_vectors(nw, y[:n], box)
        ln = jnp.sqrt(jnp.sum(dv * dv, axis=-1))
        f = node_forces(nw, dv, ln)
        f = jnp.where(free.node_valid[:, None], f, 0.0)
        v = f @ jnp.linalg.inv(box).T
        return jnp.concatenate([v, jnp.stack([rate, jnp.zeros((), dtype)])[None]]), dv, ln

    rho = 2.0 / stable_dt(net)  # a bound on the flow's largest decay rate
    h_max = rkc.BETA * RKC_MAX_STAGES**2 / rho

    def cond(c):
        return (c.y[n, 0] < target - GRID_SLACK * d) & (c.evals < settings.max_evals)

    def body(c):
        nw, y, f1 = c.network, c.y, c.f
        dt = jnp.minimum(c.dt, (target - y[n, 0]) / rate)
        stages = rkc.rkc_stages(dt, rho, RKC_MAX_STAGES)
        y_try = rkc.rkc_step(lambda x: flow(nw, x)[0], y, f1, dt, stages)
        last = (target - y[n, 0]) / rate <= c.dt
        y_try = y_try.at[n, 0].set(jnp.where(last, target, y_try[n, 0]))
        f_end, dv, ln = flow(nw, y_try)
        box = loading.box(net.box, y_try[n, 0])
        err = jnp.max(jnp.abs((RKC_ERR_Y * (y - y_try) + RKC_ERR_F * dt * (f1 + f_end))[:n]
                              @ box.T))
        ok = err <= settings.atol
        strain = ln / nw.l0 - 1.0
        ratio = jnp.where(nw.active, strain / nw.lam, -jnp.inf)
        over = ok & (ratio > 1.0)
        any_over = jnp.any(over)
        first = any_over & (jnp.sum(c.broken) == 0)
        sig = jax.lax.cond(first, lambda: loading.reported(_sigma(nw, y_try[:n], box)),
                           lambda: c.sigma_before)
        n_new = nw.with_intact(nw.intact & ~over)
        f_new = jax.lax.cond(any_over, lambda: flow(n_new, y_try)[0], lambda: f_end)
        grow = jnp.clip(RKC_SAFETY * jnp.sqrt(settings.atol / jnp.maximum(err, TINY)),
                        RKC_SHRINK, MAX_GROWTH)
        dt_next = jnp.where(any_over, settings.dt_start, jnp.minimum(dt * grow, h_max))
        broken = c.broken + jnp.stack([jnp.sum(over & (nw.kind == SACRIFICIAL)),
                                       jnp.sum(over & (nw.kind != SACRIFICIAL))]).astype(
                                           jnp.int32)
        keep = lambda a, b: jnp.where(ok, a, b)  # (a rejected step breaks nothing: n_new)
        return _Flow(n_new, keep(y_try, y),
                     keep(f_new, f1), jnp.where(ok, dt_next, dt * grow), broken,
                     c.steps + ok.astype(jnp.int32), c.evals + stages,
                     jnp.where(over, ratio, c.ratios), sig)

    y0 = jnp.concatenate([state.positions, jnp.stack([eps0, jnp.zeros((), dtype)])[None]])
    zero = jnp.zeros((), jnp.int32)
    init = _Flow(net, y0, flow(net, y0)[0], jnp.asarray(settings.dt_start, dtype),
                 jnp.zeros(2, jnp.int32), zero, zero, state.break_ratio,
                 jnp.full(3, jnp.nan, dtype))
    c = jax.lax.while_loop(cond, body, init)
    new, s = c.network, c.y[:n]
    box = loading.box(net.box, target)
    tensors = _sigma(new, s, box)
    broke = jnp.sum(c.broken) > 0
    kind = new.kind
    n_intact = jnp.stack([jnp.sum(new.active & (kind == SACRIFICIAL)),
                          jnp.sum(new.active & (kind == MATRIX))]).astype(jnp.int32)
    energy = total_energy(new, s, box)
    event = Event(
        eps=target, broke=broke,
        sigma_before=jnp.where(broke, c.sigma_before, loading.reported(tensors)),
        stress=tensors, energy=energy, n_broken=c.broken, n_intact=n_intact,
        relaxations=c.steps, fire_steps=c.evals, converged=c.evals < settings.max_evals,
        bracket=jnp.zeros((), dtype), n_over=zero, solves=zero, factorizations=zero,
        psd_retry=jnp.zeros((), bool), energy_before=energy,
        conjugate_before=loading.conjugate(tensors[0], target))
    new_state = StretchState(new, s, target, state.done, c.ratios, state.velocity)
    return new_state, event


advance_rate_jit = jax.jit(advance_rate)


def stretch_at_rate(net: Network, protocol: StretchProtocol, settings: RateSettings,
                    state=None, history=None, callback=None):
    """Stretch ``net`` at the settings' rate until the stretch's stop rule (`scenes.stop`:
    the stress fallen below ``stop_fraction`` of its peak after a break, ``max_strain``, ...),
    one `Event` per grid strain. ``state``, ``history``: continue a run. ``callback(state,
    event, wall_s)`` after every event. Returns ``(state, events)``.

    Examples:
        The ring's weak bond (threshold 0.2) breaks as the strain reaches 0.2; the open chain
        left is then drawn out by the background's flow alone, its tension ``~ zeta rate``
        (a viscous remnant, 3 % of the peak at 0.01 per tau), so the run goes to
        ``max_strain``:

        >>> from dnet_jax import toy
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)
        >>> state, events = stretch_at_rate(toy.ring(), protocol, RateSettings(rate=0.01))
        >>> [round(float(e.eps), 6) for e in events if e.broke], int(state.network.intact.sum())
        ([0.2], 2)
        >>> sigma = [float(e.stress[0, 1, 1]) for e in events]
        >>> round(sigma[-1] / max(sigma), 3)
        0.026
    """
    import time

    from .protocol import check_precision
    from .state import initial_state
    from .stop import StopRule

    state = initial_state(net) if state is None else state
    check_precision(protocol, state.positions.dtype)
    events = [] if history is None else list(history)
    rule = StopRule(protocol, events)
    while not rule.stop:
        t = time.perf_counter()
        state, ev = advance_rate_jit(state, protocol, settings)
        ev = jax.device_get(ev)
        events.append(ev)
        if callback is not None:
            callback(state, ev, time.perf_counter() - t)
        rule.update(ev)
    return eqx.tree_at(lambda s: s.done, state, jnp.ones((), bool)), events


def rate_to_file(net: Network, protocol: StretchProtocol, settings: RateSettings, path: str,
                 spec=None, checkpoint_every: int = 20, callback=None):
    """:func:`stretch_at_rate` writing every event to the run file at ``path``
    (`records.runfile`; the settings in ``run.attrs["scene"]``). A killed run resumes bit for
    bit (`resume_rate_file`): each interval's integration starts afresh from the state at its
    grid strain.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.records.runfile import read_run
        >>> where = os.path.join(tempfile.mkdtemp(), "rate.h5")
        >>> _ = rate_to_file(toy.ring(), StretchProtocol(d_eps=0.05, max_strain=0.3),
        ...                  RateSettings(rate=0.1), where)
        >>> run = read_run(where)
        >>> run["scene"]["rate"], run["events"]["eps"].round(6).tolist()
        (0.1, [0.05, 0.1, 0.15, 0.2, 0.25, 0.3])
    """
    from ..records.runfile import RunWriter, write_lock
    from .protocol import check_precision

    check_precision(protocol, net.positions.dtype)  # before the file appears
    with write_lock(path):
        writer = RunWriter(path, net, protocol, spec, checkpoint_every, scene=settings.saved())
        return _run_into(writer, net, protocol, settings, None, None, callback)


def _run_into(writer, net, protocol, settings, state, history, callback):
    def record(st, ev, wall):
        writer.write(st, ev, wall)
        if callback is not None:
            callback(st, ev, wall)

    with writer:
        state, _ = stretch_at_rate(net, protocol, settings, state, history, record)
        writer.finish()
    return state


def resume_rate_file(path: str, checkpoint_every: int = 20, callback=None):
    """Continue the finite-rate run file at ``path`` from its newest checkpoint (from its
    start if it has none) to its end; returns the final state."""
    from ..records.runfile import read_run, write_lock
    from ..records.runfile.reader import events_of
    from ..records.runfile.resuming import protocol_of, resume

    run = read_run(path)
    if run["scene"].get("name") != "rate":
        raise ValueError(f"{path}: a {run['scene'].get('name')} run, not a finite-rate one")
    settings = RateSettings.from_saved(run["scene"])
    protocol = protocol_of(run, StretchProtocol)
    if run["checkpoint"] is None:
        return rate_to_file(run["network"], protocol, settings, path, run["spec"] or None,
                            checkpoint_every, callback)
    with write_lock(path):
        writer, state, protocol = resume(path, StretchProtocol)
        writer.every = checkpoint_every
        history = events_of(read_run(path))
        return _run_into(writer, run["network"], protocol, settings, state, history, callback)
