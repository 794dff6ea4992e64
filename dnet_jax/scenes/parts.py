"""The parts of a protocol that the event kernel reads: how the control parameter steps and how
crossings are found (`Stepping`), how a cascade runs (`Cascade`), and when a scene stops
(`StopSettings`). With a loading (`dnet_jax.loading`) and a minimiser (`FireSettings`,
`NewtonSettings`) they make up a `StretchProtocol`.

Fields that choose what the computation does are static (a change recompiles); those that
only enter its arithmetic (``d_eps``, ``root_tol``, ``max_strain``, ``stop_fraction``, the
overdamped rule's ``handoff``, ``handoff_margin``, ``atol``) are traced values, so protocols
that differ only in them share one compiled event.
"""

from __future__ import annotations

import equinox as eqx

from ..breaking import CASCADE_RULES, OVERDAMPED_SCHEMES

ROOT_METHODS = ("bisect", "secant")
LOCATES = ("multiple", "every")
WARM_STARTS = ("affine", "extrapolate", "chord")
CASCADE_MINIMISERS = ("same", "fire")

GRID_SLACK = 1e-6
"""Slack of the count of grid steps left to the target: a target on the grid, reached up to
round-off, counts as reached."""



def reached(eps, target, d_eps):
    """Whether a forward path at ``eps`` has reached ``target``, up to ``GRID_SLACK`` grid
    steps (grid strains are sums of steps, off by round-off): the kernel takes no step there,
    and a scene's stop rule must agree (`scenes.stop.StopRule` for the stretch calls this).

    Examples:
        >>> bool(reached(0.49999999999999994, 0.5, 0.05)), bool(reached(0.45, 0.5, 0.05))
        (True, False)
    """
    return target - eps <= GRID_SLACK * d_eps


def _check(checks):
    for ok, msg in checks:
        if not ok:
            raise ValueError(msg)


def _count(value, name, low):
    return (isinstance(value, int) and value >= low,
            f"{name} must be an integer >= {low}, got {value}")


class Stepping(eqx.Module):
    """How an event moves the control parameter and finds the first crossing.

    Attributes:
        d_eps: the grid step of the control parameter (strain).
        root_tol: strain resolution to which a crossing is located.
        locate: ``"multiple"`` (the paper's wording: a single bond over threshold breaks at the
            grid strain where it was found; only several over are resolved to ``root_tol``) or
            ``"every"`` (every first crossing is located to ``root_tol``, as the authors' code
            does; a step ends at the predicted crossing when it comes before the next grid
            strain).
        root_method: ``"bisect"`` or ``"secant"`` (per-bond linear interpolation of
            ``strain / lam`` between the bracket ends, probing just either side of the
            predicted crossing, with a bisection step whenever two probes fail to halve the
            bracket). Both stop at the same ``root_tol``.
        warm_start: ``"affine"`` (each relaxation starts from the last accepted state),
            ``"extrapolate"`` (a step starts along the last step's non-affine velocity
            ``ds/deps``, zero after a break; a probe from the interpolation between its
            bracket ends) or ``"chord"`` (the same, but after a break the step starts along
            the chord of the event's relaxed states before its cascade, from its start to
            the crossing: the velocity of the network as it was, which the few broken bonds
            change only near them; at ``N_M = 320**2`` it cuts a step's FIRE steps from 250
            to 45 and a probe's from 24 to 1.4, docs/paper_size.md).
        max_skip: most grid steps one relaxation may jump while no bond is predicted to cross
            (1: every step is relaxed and recorded, the strict protocol). Breaks happen at the
            same grid strains: a jump that puts a bond over is searched back on the grid.
        max_root_trials: limit on probes per event (reported as non-convergence).

    Examples:
        >>> Stepping(d_eps=5e-3).root_method
        'bisect'
        >>> Stepping(d_eps=1e-3, root_tol=1e-2)
        Traceback (most recent call last):
        ...
        ValueError: root_tol must lie in (0, d_eps = 0.001), got 0.01
    """

    d_eps: float = 1e-3
    root_tol: float = 1e-8
    locate: str = eqx.field(static=True, default="multiple")
    root_method: str = eqx.field(static=True, default="bisect")
    warm_start: str = eqx.field(static=True, default="affine")
    max_skip: int = eqx.field(static=True, default=1)
    max_root_trials: int = eqx.field(static=True, default=200)

    def __check_init__(self):
        _check([
            (0 < self.d_eps <= 0.1, f"d_eps must lie in (0, 0.1], got {self.d_eps}"),
            (0 < self.root_tol < self.d_eps,
             f"root_tol must lie in (0, d_eps = {self.d_eps}), got {self.root_tol}"),
            (self.root_method in ROOT_METHODS,
             f"root_method must be one of {list(ROOT_METHODS)}, got {self.root_method!r}"),
            (self.warm_start in WARM_STARTS,
             f"warm_start must be one of {list(WARM_STARTS)}, got {self.warm_start!r}"),
            (self.locate in LOCATES,
             f"locate must be one of {list(LOCATES)}, got {self.locate!r}"),
            _count(self.max_skip, "max_skip", 1),
            _count(self.max_root_trials, "max_root_trials", 1)])


class Cascade(eqx.Module):
    """How a cascade runs once a bond is over threshold (`breaking.CASCADE_RULES`).

    Attributes:
        rule: ``"quasistatic"`` (break the most strained, relax, repeat: the paper's rule),
            ``"all"`` (break every over-threshold bond, relax, repeat) or ``"overdamped"``
            (overdamped dynamics after the first break: the authors' code).
        minimiser: ``"same"`` (the cascade relaxes with the protocol's minimiser) or
            ``"fire"`` (FIRE relaxes the cascades: a hybrid with Newton, for large cascades).
        factor_limit: the most sparse factorisations one cascade may make before its later
            relaxations run on FIRE (0: no limit), for minimisers that hold factors to the end
            of a jitted event (Newton: `NewtonSettings.holds_factors`). Not applied in vmapped
            batches, where both branches of the switch would run.
        handoff, handoff_margin: overdamped only: the rms force below which, with every bond
            below ``1 - handoff_margin`` of its threshold, the integration hands the rest of
            the cascade to the minimiser (`breaking.overdamped_cascade`; 0: integrate to the
            end).
        scheme: overdamped only: ``"rkc"`` (Runge-Kutta-Chebyshev, the default: 2.8x to 6x
            faster than Heun at 48^2 to 128^2 with the same failure point) or ``"heun"``
            (explicit Euler-Heun, the default before dnet_jax 0.2.0: a saved overdamped protocol
            without the field ran it, `scenes.protocol.saved_protocol`).
        atol: overdamped only: the integrator's error tolerance per step (real units); 0 takes
            the scheme's own (``breaking.OVERDAMPED_SCHEMES``).
        coarse_tol, coarse_margin: quasistatic with FIRE only: each round relaxes to rms force
            ``coarse_tol`` first (0: off) and breaks the next bond from there when the most
            strained bond is over its threshold, and ahead of the next, by more than
            ``coarse_margin`` in ``strain / lam``; else it relaxes on to the force tolerance
            (`breaking.quasistatic_cascade`). The cascade's last round always ends at the
            force tolerance. For single runs: in a vmapped batch both relaxations run.

    Examples:
        >>> Cascade().rule, Cascade(rule="overdamped", scheme="rkc").scheme
        ('quasistatic', 'rkc')
        >>> Cascade(rule="avalanche")
        Traceback (most recent call last):
        ...
        ValueError: cascade must be one of ['all', 'overdamped', 'quasistatic'], got 'avalanche'
    """

    rule: str = eqx.field(static=True, default="quasistatic")
    minimiser: str = eqx.field(static=True, default="same")
    factor_limit: int = eqx.field(static=True, default=64)
    handoff: float = 1e-4
    handoff_margin: float = 0.0
    scheme: str = eqx.field(static=True, default="rkc")
    atol: float = 0.0
    coarse_tol: float = eqx.field(static=True, default=0.0)
    coarse_margin: float = 0.01

    def __check_init__(self):
        _check([
            (self.rule in CASCADE_RULES,
             f"cascade must be one of {sorted(CASCADE_RULES)}, got {self.rule!r}"),
            (self.minimiser in CASCADE_MINIMISERS,
             f"cascade_minimiser must be one of {list(CASCADE_MINIMISERS)}, "
             f"got {self.minimiser!r}"),
            (isinstance(self.factor_limit, int) and self.factor_limit >= 0,
             f"cascade_factor_limit must be an integer >= 0 (0: no limit), "
             f"got {self.factor_limit}"),
            (0 <= self.handoff < 1, f"handoff must lie in [0, 1), got {self.handoff}"),
            (0 <= self.handoff_margin < 1,
             f"handoff_margin must lie in [0, 1), got {self.handoff_margin}"),
            (self.scheme in OVERDAMPED_SCHEMES,
             f"overdamped_scheme must be one of {list(OVERDAMPED_SCHEMES)}, "
             f"got {self.scheme!r}"),
            (0 <= self.atol < 1,
             f"overdamped_atol must lie in [0, 1) (0: the scheme's own), got {self.atol}"),
            (0 <= self.coarse_tol < 1,
             f"cascade_coarse_tol must lie in [0, 1) (0: off), got {self.coarse_tol}"),
            (self.coarse_tol == 0 or self.rule == "quasistatic",
             f"cascade_coarse_tol needs the quasistatic cascade, got {self.rule!r}"),
            (0 < self.coarse_margin < 1,
             f"cascade_coarse_margin must lie in (0, 1), got {self.coarse_margin}")])


class StopSettings(eqx.Module):
    """When a stretch stops (`scenes.stop.StopRule` applies them, event by event).

    Attributes:
        max_strain: stop at this strain (and the kernel's default target).
        stop_fraction: stop once the stress after a break falls below this fraction of its
            peak.
        max_unconverged: stop after this many consecutive events whose relaxations did not
            converge (0: never): past a large cascade a nearly broken network can creep with
            no equilibrium in reach.

    Examples:
        >>> StopSettings().max_strain, StopSettings(stop_fraction=0.5).stop_fraction
        (3.0, 0.5)
    """

    max_strain: float = 3.0
    stop_fraction: float = 1e-3
    max_unconverged: int = eqx.field(static=True, default=3)

    def __check_init__(self):
        _check([
            (self.max_strain > 0, f"max_strain must be > 0, got {self.max_strain}"),
            (0 <= self.stop_fraction < 1,
             f"stop_fraction must lie in [0, 1), got {self.stop_fraction}"),
            _count(self.max_unconverged, "max_unconverged", 0)])
