"""Settings of the stretch-to-failure protocol: the strict defaults, the knobs that trade speed
for accuracy, named presets, and the stop rule.

The strict protocol (``docs/model.md``) steps the strain by ``d_eps``, relaxes to rms force
``force_tol``, locates a multiple crossing to ``root_tol`` in strain and runs cascades by the
quasistatic rule. The other knobs keep those tolerances and save work: ``root_method="secant"``
(fewer root-finding probes), ``warm_start="extrapolate"`` (fewer FIRE steps per relaxation),
``max_skip`` (fewer relaxations on elastic stretches). The settings that choose what the
computation does are static pytree fields (a change recompiles); those that only enter its
arithmetic (``d_eps``, ``root_tol``, ``max_strain``, ``stop_fraction``, ``handoff``,
``handoff_margin``, ``overdamped_atol``) are traced values, so
protocols that differ only in them share one compiled event. A new network of the same shape
does not recompile. Settings are saved with every run file.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..breaking import CASCADE_RULES, OVERDAMPED_SCHEMES
from ..loading import UNIAXIAL, Loading, as_loading
from ..newton import CHOLMOD_MODES
from ..relax import FireSettings

ROOT_METHODS = ("bisect", "secant")
MINIMISERS = ("fire", "newton")
CASCADE_MINIMISERS = ("same", "fire")
LOCATES = ("multiple", "every")
FACTORS = ("exact", "equilibrium", "tensile")
DENSE_STRAIN = 0.01
"""Below this strain every step is relaxed and recorded even with ``max_skip > 1``: the initial
slope ``G`` is fitted there (``analysis.failure``'s ``g_strain``)."""
WARM_STARTS = ("affine", "extrapolate")


class StretchProtocol(eqx.Module):
    """Settings of the quasistatic protocol; the defaults are the strict paper protocol.

    Attributes:
        d_eps: strain step.
        force_tol: rms node force at which a relaxation stops.
        root_tol: strain resolution of the bisection that isolates a single break.
        max_strain: stop at this strain.
        stop_fraction: stop once the stress after the peak falls below this fraction of it.
        max_fire_steps: FIRE step limit per relaxation (reported as non-convergence).
        fire_alpha: FIRE's initial velocity mixing ``alpha_start`` (Bitzek et al.: 0.1, the
            default). 0.2 took 20 to 37 % fewer FIRE steps to failure at N_M = 48^2 and 64^2
            (``docs/stretch_speed.md``); a different value can pick the other equilibrium
            where a state has two (at 64^2 it did once: f moved by 1.7e-3).
        max_unconverged: stop after this many consecutive events whose relaxations did not
            converge (0: never). Past a large cascade a nearly broken
            network can creep with no equilibrium in reach: FIRE stalls at the step limit while
            the strain advances by ``root_tol`` per event, and the run would crawl on.
        cascade: ``"quasistatic"`` (break the most strained, relax, repeat: the paper's rule),
            ``"all"`` (break every over-threshold bond, relax, repeat: faster) or
            ``"overdamped"`` (overdamped dynamics after the first break: the authors' code).
        handoff: overdamped only: rms force below which, with every bond below
            ``1 - handoff_margin`` of its threshold, the overdamped integration hands the rest
            of the cascade to the minimiser (`breaking.overdamped_cascade`; 0: integrate to
            the end). The default 1e-4 was 4.6x faster than 0 at N_M = 32^2 with the same 88
            break events (``docs/engine.md``).
        handoff_margin: overdamped only: see ``handoff``.
        overdamped_scheme: overdamped only: the integrator of the dynamics, ``"heun"``
            (explicit Euler-Heun, the default) or ``"rkc"`` (Runge-Kutta-Chebyshev: stable
            steps grow as the square of its stage count, so the stiff tail costs far fewer
            force evaluations at large sizes; ``docs/engine.md``).
        overdamped_atol: overdamped only: the integrator's error tolerance per step (real
            units: sacrificial bond lengths); 0 (the default) takes the scheme's own,
            ``breaking.OVERDAMPED_SCHEMES`` (Heun 1e-3, RKC 1e-5). Time against error:
            ``docs/engine.md``.
        root_method: ``"bisect"`` (plain bisection) or ``"secant"`` (per-bond linear
            interpolation of ``strain / lam`` between the bracket ends, probing just either side
            of the predicted first crossing, with a bisection step whenever two probes fail to
            halve the bracket). Both stop at the same ``root_tol``.
        warm_start: ``"affine"`` (each relaxation starts from the last accepted state, strained
            affinely) or ``"extrapolate"`` (a trial step starts from the last plain step's
            non-affine velocity ``ds/deps`` times the step; a root-finding probe starts from the
            linear interpolation between its bracket ends). Same tolerances, fewer FIRE steps.
        max_root_trials: limit on root-finding probes per event (reported as non-convergence).
        max_skip: largest number of strain steps one relaxation may jump over while no bond is
            predicted to cross (to half the predicted distance; 1: every step is relaxed and
            recorded, the strict protocol). Breaks happen at the same grid strains as with 1: a
            jump that puts a bond over is searched back on the grid. Fewer relaxations, and
            fewer recorded equilibria on the elastic stretches between breaks (not below
            ``DENSE_STRAIN``).
        minimiser: ``"fire"`` (jax-md FIRE: runs everywhere, GPUs included) or ``"newton"``
            (:mod:`dnet_jax.newton`: sparse Cholesky-preconditioned Newton, float64 CPU; one
            factor per event reused by every relaxation of it, and the exact strain tangent
            ``ds/deps`` as the warm start and the crossing prediction).
        cascade_minimiser: ``"same"`` (the cascades relax with ``minimiser``) or ``"fire"``
            (Newton steps and locates, FIRE relaxes the cascades: a hybrid for large
            cascades, where each break moves the geometry and Newton refactorises often).
        cascade_factor_limit: Newton only: the most CHOLMOD factorisations one cascade may
            make; its later relaxations run on FIRE (0: no limit). sparsax holds every factor
            of a jitted event until the event returns (`factor.release_factors`), so this
            bounds an event's memory: about 7 MB a factor at N_M = 64^2 and 28 MB at 128^2,
            where a double network's failure cascade with no limit took the process past
            23 GB (docs/engine.md). Ordinary events make 2 to 43 factorisations in all at
            128^2; the default 64 leaves them alone. Not applied in vmapped batches (where
            both branches of the switch would run).
        locate: ``"multiple"`` (the paper's wording: a single bond over threshold breaks at the
            grid strain where it was found, so its break strain carries an error of up to
            ``d_eps``; only several bonds over are resolved to ``root_tol``) or ``"every"``
            (every first crossing is located to ``root_tol``, as the authors' code does: break
            strains do not depend on ``d_eps``; a step ends at the predicted crossing when it
            comes before the next grid strain).
        factor: Newton only, which tangent is factorised: ``"exact"`` the exact tangent at the
            event's equilibrium and at every refactorisation where CG saw no negative
            curvature; ``"equilibrium"`` the exact tangent at the event's equilibrium only, the
            tensile part (compressed bonds' geometric term dropped, positive definite at every
            state) at refactorisations; ``"tensile"`` the tensile part always (never rejected,
            the most CG iterations). An event at which CHOLMOD rejects a factor as not positive
            definite is recomputed with the next safer choice and flagged ``psd_retry``.
        cholmod: Newton only: CHOLMOD's factorisation kind, ``"by_size"`` (default:
            ``"simplicial"``, whose solves are faster, below 10,000 nodes and ``"supernodal"``,
            whose factorisations are faster, from there on; `factor.cholmod_for`),
            ``"simplicial"``, ``"supernodal"`` or ``"auto"`` (CHOLMOD's own choice).
        low_rank: Newton only: Woodbury columns that remove bonds broken in a cascade from the
            event's factor without refactorising (two per bond, `dnet_jax.factor`); 0 keeps
            the stale factor until CG needs a new one.
        forcing: Newton only: Eisenstat-Walker forcing factor of the inexact solves
            (`newton.NewtonSettings.forcing`; 0: off).
        renew_cg: Newton only: 0 (default) factorises afresh at every event; above 0 an event
            keeps the factor carried over from the last event while its ``ds/deps`` solve takes
            at most this many CG iterations (`newton.NewtonSettings.renew_cg`).

    Examples:
        >>> p = StretchProtocol(d_eps=5e-3, max_strain=1.0)     # the strict protocol otherwise
        >>> p.cascade, p.locate, p.minimiser
        ('quasistatic', 'multiple', 'fire')
        >>> StretchProtocol(cascade="avalanche")
        Traceback (most recent call last):
        ...
        ValueError: cascade must be one of ['all', 'overdamped', 'quasistatic'], got 'avalanche'
    """

    # fields added after protocols were first saved, left out of the saved protocol at these
    # values (`io.spec_dict`): earlier run files, sweep manifests and point ids stay valid
    quiet_defaults = (("fire_alpha", 0.1), ("overdamped_scheme", "heun"),
                      ("overdamped_atol", 0.0), ("cascade_factor_limit", 64),
                      ("loading", UNIAXIAL))

    d_eps: float = 1e-3
    force_tol: float = eqx.field(static=True, default=1e-6)
    root_tol: float = 1e-8
    max_strain: float = 3.0
    stop_fraction: float = 1e-3
    handoff: float = 1e-4
    handoff_margin: float = 0.0
    max_fire_steps: int = eqx.field(static=True, default=200_000)
    fire_alpha: float = eqx.field(static=True, default=0.1)
    overdamped_scheme: str = eqx.field(static=True, default="heun")
    overdamped_atol: float = 0.0
    max_unconverged: int = eqx.field(static=True, default=3)
    cascade: str = eqx.field(static=True, default="quasistatic")
    root_method: str = eqx.field(static=True, default="bisect")
    warm_start: str = eqx.field(static=True, default="affine")
    max_root_trials: int = eqx.field(static=True, default=200)
    max_skip: int = eqx.field(static=True, default=1)
    minimiser: str = eqx.field(static=True, default="fire")
    cascade_minimiser: str = eqx.field(static=True, default="same")
    cascade_factor_limit: int = eqx.field(static=True, default=64)
    locate: str = eqx.field(static=True, default="multiple")
    factor: str = eqx.field(static=True, default="exact")
    cholmod: str = eqx.field(static=True, default="by_size")
    low_rank: int = eqx.field(static=True, default=16)
    forcing: float = eqx.field(static=True, default=0.0)
    renew_cg: int = eqx.field(static=True, default=0)
    loading: Loading = eqx.field(static=True, default=UNIAXIAL, converter=as_loading)

    def __check_init__(self):
        checks = [
            (0 < self.d_eps <= 0.1, f"d_eps must lie in (0, 0.1], got {self.d_eps}"),
            (0 < self.force_tol < 1e-2, f"force_tol must lie in (0, 1e-2), got {self.force_tol}"),
            (0 < self.root_tol < self.d_eps,
             f"root_tol must lie in (0, d_eps = {self.d_eps}), got {self.root_tol}"),
            (self.max_strain > 0, f"max_strain must be > 0, got {self.max_strain}"),
            (0 <= self.stop_fraction < 1,
             f"stop_fraction must lie in [0, 1), got {self.stop_fraction}"),
            (0 <= self.handoff < 1, f"handoff must lie in [0, 1), got {self.handoff}"),
            (0 <= self.handoff_margin < 1,
             f"handoff_margin must lie in [0, 1), got {self.handoff_margin}"),
            (self.cascade in CASCADE_RULES,
             f"cascade must be one of {sorted(CASCADE_RULES)}, got {self.cascade!r}"),
            (self.root_method in ROOT_METHODS,
             f"root_method must be one of {list(ROOT_METHODS)}, got {self.root_method!r}"),
            (self.warm_start in WARM_STARTS,
             f"warm_start must be one of {list(WARM_STARTS)}, got {self.warm_start!r}"),
            (self.minimiser in MINIMISERS,
             f"minimiser must be one of {list(MINIMISERS)}, got {self.minimiser!r}"),
            (self.cascade_minimiser in CASCADE_MINIMISERS,
             f"cascade_minimiser must be one of {list(CASCADE_MINIMISERS)}, "
             f"got {self.cascade_minimiser!r}"),
            (self.locate in LOCATES,
             f"locate must be one of {list(LOCATES)}, got {self.locate!r}"),
            (self.cholmod in CHOLMOD_MODES,
             f"cholmod must be one of {list(CHOLMOD_MODES)}, got {self.cholmod!r}"),
            (self.factor in FACTORS,
             f"factor must be one of {list(FACTORS)}, got {self.factor!r}"),
            (isinstance(self.max_fire_steps, int) and self.max_fire_steps >= 1,
             f"max_fire_steps must be an integer >= 1, got {self.max_fire_steps}"),
            (0 < self.fire_alpha < 1, f"fire_alpha must lie in (0, 1), got {self.fire_alpha}"),
            (self.overdamped_scheme in OVERDAMPED_SCHEMES,
             f"overdamped_scheme must be one of {list(OVERDAMPED_SCHEMES)}, "
             f"got {self.overdamped_scheme!r}"),
            (0 <= self.overdamped_atol < 1,
             f"overdamped_atol must lie in [0, 1) (0: the scheme's own), "
             f"got {self.overdamped_atol}"),
            (isinstance(self.max_unconverged, int) and self.max_unconverged >= 0,
             f"max_unconverged must be an integer >= 0, got {self.max_unconverged}"),
            (isinstance(self.max_skip, int) and self.max_skip >= 1,
             f"max_skip must be an integer >= 1, got {self.max_skip}"),
            (isinstance(self.low_rank, int) and self.low_rank >= 0,
             f"low_rank must be an integer >= 0, got {self.low_rank}"),
            (isinstance(self.cascade_factor_limit, int) and self.cascade_factor_limit >= 0,
             f"cascade_factor_limit must be an integer >= 0 (0: no limit), "
             f"got {self.cascade_factor_limit}"),
            (isinstance(self.renew_cg, int) and self.renew_cg >= 0,
             f"renew_cg must be an integer >= 0, got {self.renew_cg}"),
            (0 <= self.forcing < 1, f"forcing must lie in [0, 1), got {self.forcing}"),
            (isinstance(self.max_root_trials, int) and self.max_root_trials >= 1,
             f"max_root_trials must be an integer >= 1, got {self.max_root_trials}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)

    @property
    def fire(self) -> FireSettings:
        return FireSettings(force_tol=self.force_tol, max_steps=self.max_fire_steps,
                            alpha_start=self.fire_alpha)

    @property
    def relaxer(self):
        """The minimiser settings object of this protocol (`FireSettings` or
        `newton.NewtonSettings`, same force tolerance; FIRE's step limit also bounds a Newton
        relaxation's FIRE fallback)."""
        if self.minimiser == "fire":
            return self.fire
        from ..newton import NewtonSettings

        return NewtonSettings(force_tol=self.force_tol, fallback_steps=self.max_fire_steps,
                              compression=0.0 if self.factor == "tensile" else 1.0,
                              refactor_exact=self.factor == "exact", low_rank=self.low_rank,
                              forcing=self.forcing, renew_cg=self.renew_cg)

    def cascade_parts(self, dtype):
        """``(rule, minimiser, keyword arguments)`` of the cascade (`breaking.CASCADE_RULES`):
        the protocol's minimiser, or FIRE (``cascade_minimiser``; FIRE passes a Newton factor
        through untouched). A minimiser that holds factors goes on by FIRE after
        ``cascade_factor_limit`` factorisations: each is held to the end of the jitted event.
        """
        relaxer = self.relaxer
        extra = {}
        if self.cascade == "overdamped":
            atol = jnp.where(self.overdamped_atol > 0, self.overdamped_atol,
                             OVERDAMPED_SCHEMES[self.overdamped_scheme]).astype(dtype)
            extra = dict(handoff=self.handoff, handoff_margin=self.handoff_margin,
                         scheme=self.overdamped_scheme, atol=atol)
        cascade_relaxer = self.fire if self.cascade_minimiser == "fire" else relaxer
        if relaxer.holds_factors and self.cascade_minimiser == "same" \
                and self.cascade != "overdamped":
            extra = dict(fallback=self.fire, factor_limit=self.cascade_factor_limit)
        return CASCADE_RULES[self.cascade], cascade_relaxer, extra

    def replace(self, **changes) -> "StretchProtocol":
        """A copy with some fields changed (checked like a new protocol)."""
        return dataclasses.replace(self, **changes)


PRESETS = {
    "strict": {},
    "fast": {"root_method": "secant", "warm_start": "extrapolate", "max_skip": 50},
    "accurate": {"force_tol": 1e-8, "root_method": "secant", "warm_start": "extrapolate",
                 "locate": "every"},
    "newton": {"force_tol": 1e-8, "root_method": "secant", "warm_start": "extrapolate",
               "locate": "every", "minimiser": "newton", "max_skip": 50},
}
"""Named protocol settings (overrides of the strict defaults); see :func:`preset`. Speed and
error of each against the strict protocol and a converged reference are in
``docs/stretch_speed.md`` (``scripts/bench_protocol.py``).

* ``strict``: the paper's protocol (``docs/model.md``).
* ``fast``: the strict tolerances with the three speed-ups that keep them (secant root
  finding, extrapolated warm starts, jumps of up to 50 steps over elastic stretches).
* ``accurate``: force tolerance 1e-8 with the secant and the warm start, every step relaxed
  (no jumps: a jump can land on the other branch where the network has two equilibria at one
  strain), every crossing located to ``root_tol`` (``locate="every"``): the path agrees with a
  force-tolerance 1e-10 reference to about 1e-7 in stress.
* ``newton``: the accurate tolerances on the Newton minimiser, with jumps of up to 50 steps
  over elastic stretches, to the grid strain before the crossing that the exact strain tangent
  predicts (every step relaxed and jumps of 10 or 50 gave the same breaks to 1e-11 at
  N_M = 48^2, docs/engine.md).
"""


def preset(name: str = "strict", **overrides) -> StretchProtocol:
    """The protocol of a named preset (``PRESETS``), with any field overridden.

    Examples:
        >>> p = preset("fast", max_strain=1.0)
        >>> p.force_tol, p.root_method, p.max_skip, p.max_strain
        (1e-06, 'secant', 50, 1.0)
        >>> sorted(PRESETS)
        ['accurate', 'fast', 'newton', 'strict']
    """
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {sorted(PRESETS)}, got {name!r}")
    return StretchProtocol(**{**PRESETS[name], **overrides})


def check_precision(protocol: StretchProtocol, dtype) -> None:
    """Raise if ``root_tol`` is below the strain resolution of ``dtype`` at ``max_strain``
    (float32 resolves about 1e-7 in strain at eps ~ 1; a tighter bracket cannot close), or if
    the Newton minimiser is asked for in another precision than float64.

    Examples:
        >>> import jax.numpy as jnp
        >>> check_precision(StretchProtocol(root_tol=1e-5), jnp.float32)    # fine: returns None
        >>> check_precision(StretchProtocol(), jnp.float32)
        Traceback (most recent call last):
        ...
        ValueError: root_tol = 1e-08 is below the strain resolution of float32 ... >= 3e-06
    """
    if protocol.minimiser == "newton" and jnp.dtype(dtype) != jnp.float64:
        raise ValueError(f"minimiser 'newton' needs float64 (CHOLMOD is double precision), "
                         f"got {jnp.dtype(dtype).name}; use minimiser 'fire'")
    resolution = 8 * float(jnp.finfo(dtype).eps) * max(1.0, protocol.max_strain)
    if protocol.root_tol < resolution:
        raise ValueError(f"root_tol = {protocol.root_tol:g} is below the strain resolution of "
                         f"{jnp.dtype(dtype).name} up to max_strain = {protocol.max_strain:g}; "
                         f"use root_tol >= {resolution:.1g}")


STOP_REASONS = ("no_intact_bonds", "stalled", "stress_drop", "max_strain")
"""Why a stretch stopped (`StopRule.reason`), in the order the rule tests them: no intact bond
is left; ``max_unconverged`` consecutive unconverged events (the minimiser cannot follow the
network); the stress fell below ``stop_fraction`` of its peak after a break; ``max_strain``
reached."""


class StopRule:
    """The stop rule, fed one event at a time (constant cost per event): stop when no intact
    bond is left, at ``max_strain``, once the stress has fallen below ``stop_fraction`` of its
    peak after at least one break, or after ``max_unconverged`` consecutive unconverged events
    (before or after the first break: a relaxation that misses its tolerance is no
    equilibrium, whether or not a bond broke). ``reason`` names the rule that stopped the
    run (`STOP_REASONS`; ``None`` while it runs).

    Examples:
        >>> from types import SimpleNamespace
        >>> import numpy as np
        >>> rule = StopRule(StretchProtocol(max_strain=0.02))
        >>> def event(eps, sigma, broke=False):
        ...     return SimpleNamespace(eps=eps, stress=np.full((3, 2, 2), sigma), broke=broke,
        ...                            converged=True, n_intact=np.array([10, 20]))
        >>> rule.update(event(0.01, 1.0)), rule.reason
        (False, None)
        >>> rule.update(event(0.02, 2.0)), rule.reason
        (True, 'max_strain')
    """

    def __init__(self, protocol: StretchProtocol, events=()):
        self.protocol = protocol
        self.peak, self.broke, self.stop = -float("inf"), False, False
        self.unconverged = 0
        self.reason = None
        for e in events:
            self.update(e)

    def update(self, event) -> bool:
        sig = float(event.stress[0, 1, 1])
        self.peak = max(self.peak, sig)
        self.broke = self.broke or bool(event.broke)
        p = self.protocol
        self.unconverged = 0 if bool(event.converged) else self.unconverged + 1
        tests = {
            "no_intact_bonds": int(np.sum(event.n_intact)) == 0,
            "stalled": p.max_unconverged > 0 and self.unconverged >= p.max_unconverged,
            "stress_drop": self.broke and self.peak > 0 and sig < p.stop_fraction * self.peak,
            "max_strain": float(event.eps) >= p.max_strain}
        self.reason = next((name for name in STOP_REASONS if tests[name]), None)
        self.stop = self.reason is not None
        return self.stop


def should_stop(events, protocol: StretchProtocol) -> bool:
    """The stop rule on a whole event list (see `StopRule`).

    Examples:
        >>> from types import SimpleNamespace
        >>> import numpy as np
        >>> ev = lambda eps, s, broke: SimpleNamespace(eps=eps, stress=np.full((3, 2, 2), s),
        ...                                           broke=broke, converged=True,
        ...                                           n_intact=np.array([5, 9]))
        >>> should_stop([ev(0.1, 1.0, False), ev(0.2, 2.0, True)], StretchProtocol())
        False
        >>> should_stop([ev(0.1, 1.0, False), ev(0.2, 2.0, True), ev(0.3, 1e-4, True)],
        ...             StretchProtocol())                   # below 1e-3 of the peak
        True
    """
    return StopRule(protocol, events).stop
