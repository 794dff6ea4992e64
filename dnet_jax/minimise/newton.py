"""Newton relaxation on sparse direct solves: the fast minimiser on CPUs.

FIRE needs hundreds of force evaluations per relaxation, more the larger the network. A spring
network's tangent stiffness ``K`` (the Hessian, `dnet_jax.linalg.tangent`) is sparse with a
pattern that never changes, so Newton's method ``K du = F`` converges in a few iterations where each
costs a sparse solve. Three things make it robust here:

* **A factor that always exists.** ``K`` is indefinite wherever compressed bonds (negative
  geometric stiffness) or an unstable state make it so, and a Cholesky factorisation of it would
  fail. The factorised matrix is the tensile part ``K+`` (compressed bonds' geometric term
  dropped, :func:`tangent.tangent_values` with ``psd=True``) plus a small diagonal shift
  (``shift`` times the mean diagonal), which is positive definite by construction: the zero
  modes (global translation, rattlers, parts that came loose after breaks) get the shift, on
  which no force acts. It is used as the preconditioner of conjugate gradients on the *exact*
  Hessian (Hessian-vector products), so the Newton step is exact to ``cg_rtol`` and the factor
  can be reused across iterations while it preconditions well: it is refactorised only when a
  solve needs more than ``refactor_after`` CG iterations.
* **Negative curvature is detected, never factorised.** When CG meets a direction with
  ``p.K p <= 0`` the state is unstable along it (a saddle, a snap-through). The step then adds
  that direction, downhill, as long as a preconditioned force step, and the iteration is
  counted in ``RelaxResult.indefinite``.
* **A globalised step.** Each step is capped at ``max_displacement`` (largest node move, length
  units) and backtracked until the energy falls (Armijo), or, at round-off level of the energy,
  until the rms force falls. If Newton runs out of iterations or finds no descent, FIRE finishes
  the relaxation from where Newton stopped (``fallback``), and the result says so.

The sparse Cholesky factorisation is CHOLMOD through ``sparsax`` (an XLA FFI call, so it runs
inside ``jit`` and ``lax.while_loop``; the symbolic analysis of the pattern is cached). It is
float64 only. A factor is an opaque token valid inside one jitted computation.

The example of :func:`relax` relaxes a chain of four springs; `tests/test_newton.py` checks the
engine against ``jax.hessian`` and FIRE.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp

from ..linalg import factor as fct
from ..linalg.cg import factor_solve
from ..linalg.factor import CHOLMOD_MODES, release_factors, use_cholmod  # noqa: F401 (re-exported)
from ..network import Network
from . import newton_engine as engine
from .fire import FireSettings, RelaxResult
from .result import NotFlatError, only_flat


FACTORS = ("exact", "equilibrium", "tensile")
"""The tangents a Newton minimiser can factorise, from the fastest to the safest (flat names):
``exact`` the exact tangent at every factorisation where CG saw no negative curvature
(``compression = 1``, ``refactor_exact``), ``equilibrium`` the exact tangent at an event's
equilibrium and the tensile part inside relaxations, ``tensile`` the tensile part always
(positive definite at every state: never rejected)."""
_FACTOR_FIELDS = {"exact": (1.0, True), "equilibrium": (1.0, False), "tensile": (0.0, False)}
_FLAT_NAMES = {"force_tol": "force_tol", "fallback_steps": "max_fire_steps",
               "fallback_alpha": "fire_alpha", "cholmod": "cholmod", "low_rank": "low_rank",
               "forcing": "forcing", "renew_cg": "renew_cg"}
"""`NewtonSettings` field -> its name in the flat protocol form (``factor`` stands for
``compression`` and ``refactor_exact``, `_FACTOR_FIELDS`)."""
NEWTON_FLAT_DEFAULTS = {"factor": "exact", "cholmod": "by_size", "low_rank": 16,
                        "forcing": 0.0, "renew_cg": 0}
"""Newton's fields of the flat protocol form (`scenes.protocol`) and their defaults there."""


TANGENT_RTOL = 1e-5
"""Relative residual of the solve for an event's strain tangent ``ds/deps``: a warm start and a
crossing prediction, not a result, so a loose solve does."""


class NewtonSettings(eqx.Module):
    """Settings of the Newton relaxer (static: a change recompiles, a new network does not).

    Attributes:
        force_tol: stop when the rms node force is below this (as for FIRE).
        max_iter: Newton iterations before giving up (then FIRE takes over if ``fallback``).
        cg_rtol: tightest relative residual of an inexact Newton solve; each solve asks for
            what brings the force to a third of ``force_tol`` in one step, between this and
            0.1 (Eisenstat-Walker-like forcing).
        max_cg: CG iterations per Newton step.
        refactor_after: refactorise the preconditioner at the new state when a solve took
            more CG iterations than this (or met negative curvature, or did not converge).
        max_displacement: trust radius, the largest node displacement of one step (length
            units; the sacrificial bond length is about 1).
        shift: diagonal shift of the factorised matrix, relative to its mean diagonal.
        compression: weight of the compressed bonds' negative geometric stiffness in the
            factor that :meth:`prepare` takes at an equilibrium: 1 (default) factorises the
            exact tangent, positive definite at a stable equilibrium but rejected by CHOLMOD
            at an unstable one (the stretch protocol then reruns the event with a safer factor);
            0 factorises the tensile part only, positive definite at every state, a weaker
            preconditioner (more CG iterations: benchmarks/LOG.md). Factors taken inside a
            relaxation (at its start when none is given,
            and every refactorisation) are of the tensile part, so :func:`relax` never meets a
            rejection, unless ``refactor_exact``.
        refactor_exact: refactorise inside a relaxation with ``compression`` too, and only where
            the last CG solve met no negative curvature (while it does, the old factor stays).
            Fewer CG iterations; CHOLMOD may then reject a state that is unstable along a
            direction CG did not explore, which the stretch protocol handles by recomputing
            the event with a safer factor.
        low_rank: Woodbury columns of the preconditioner (two per broken bond,
            `dnet_jax.linalg.factor`): bonds broken since the factorisation are removed from it
            without refactorising, as long as they fit; 0 leaves them in (the factor goes
            stale and the refactorisation policy above takes over).
        forcing: Eisenstat-Walker factor (0: off): a solve also stops at a relative residual
            of ``forcing * (rms / rms_prev)^2`` (capped at 0.1), so that the steps of a slowly
            converging phase (after a break, under the line search) are solved loosely.
        renew_cg: 0 (default): every event of the stretch protocol factorises the tangent at
            its first equilibrium. Above 0, an event starts from the factor the last event
            ended with and keeps it if the solve for ``ds/deps`` took at most this many CG
            iterations (fewer factorisations, no gain in time where it was measured:
            benchmarks/LOG.md).
        line_search: largest number of step halvings.
        fallback: finish by FIRE when Newton fails.
        fallback_steps: FIRE step limit of the fallback.
        fallback_alpha: FIRE's ``alpha_start`` in the fallback and in the FIRE relaxations a
            protocol runs beside Newton (`fire`).
        cholmod: CHOLMOD's factorisation kind, set on the host before each event
            (`factor.use_cholmod`): ``"by_size"`` (``"simplicial"`` below 10,000 nodes,
            ``"supernodal"`` from there on), ``"simplicial"``, ``"supernodal"`` or ``"auto"``.

    Examples:
        >>> s = NewtonSettings(force_tol=1e-10)
        >>> s.force_tol, s.fallback, s.max_displacement
        (1e-10, True, 0.3)
    """

    force_tol: float = eqx.field(static=True, default=1e-6)
    max_iter: int = eqx.field(static=True, default=100)
    cg_rtol: float = eqx.field(static=True, default=1e-4)
    max_cg: int = eqx.field(static=True, default=200)
    refactor_after: int = eqx.field(static=True, default=30)
    max_displacement: float = eqx.field(static=True, default=0.3)
    shift: float = eqx.field(static=True, default=1e-8)
    compression: float = eqx.field(static=True, default=1.0)
    refactor_exact: bool = eqx.field(static=True, default=False)
    low_rank: int = eqx.field(static=True, default=16)
    forcing: float = eqx.field(static=True, default=0.0)
    renew_cg: int = eqx.field(static=True, default=0)
    line_search: int = eqx.field(static=True, default=30)
    fallback: bool = eqx.field(static=True, default=True)
    fallback_steps: int = eqx.field(static=True, default=200_000)
    fallback_alpha: float = eqx.field(static=True, default=0.1)
    cholmod: str = eqx.field(static=True, default="by_size")

    def __check_init__(self):
        checks = [
            (0 < self.force_tol < 1, f"force_tol must lie in (0, 1), got {self.force_tol}"),
            (isinstance(self.max_iter, int) and self.max_iter >= 1,
             f"max_iter must be an integer >= 1, got {self.max_iter}"),
            (0 < self.cg_rtol < 1, f"cg_rtol must lie in (0, 1), got {self.cg_rtol}"),
            (isinstance(self.max_cg, int) and self.max_cg >= 1,
             f"max_cg must be an integer >= 1, got {self.max_cg}"),
            (isinstance(self.refactor_after, int) and self.refactor_after >= 1,
             f"refactor_after must be an integer >= 1, got {self.refactor_after}"),
            (self.max_displacement > 0,
             f"max_displacement must be > 0, got {self.max_displacement}"),
            (0 < self.shift < 1e-2, f"shift must lie in (0, 1e-2), got {self.shift}"),
            (isinstance(self.low_rank, int) and self.low_rank >= 0,
             f"low_rank must be an integer >= 0, got {self.low_rank}"),
            (isinstance(self.renew_cg, int) and self.renew_cg >= 0,
             f"renew_cg must be an integer >= 0, got {self.renew_cg}"),
            (isinstance(self.line_search, int) and self.line_search >= 1,
             f"line_search must be an integer >= 1, got {self.line_search}"),
            (self.cholmod in CHOLMOD_MODES,
             f"cholmod must be one of {list(CHOLMOD_MODES)}, got {self.cholmod!r}"),
            (0 < self.fallback_alpha < 1,
             f"fallback_alpha (flat: fire_alpha) must lie in (0, 1), got {self.fallback_alpha}"),
            (0 <= self.forcing < 1, f"forcing must lie in [0, 1), got {self.forcing}"),
            (0 <= self.compression <= 1,
             f"compression must lie in [0, 1], got {self.compression}"),
            (isinstance(self.fallback_steps, int) and self.fallback_steps >= 1,
             f"fallback_steps (flat: max_fire_steps) must be an integer >= 1, "
             f"got {self.fallback_steps}"),
        ]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)

    @property
    def fire(self) -> FireSettings:
        """The FIRE settings of the fallback (same force tolerance)."""
        return FireSettings(force_tol=self.force_tol, max_steps=self.fallback_steps,
                            alpha_start=self.fallback_alpha)

    def relax(self, net: Network, box, positions=None) -> RelaxResult:
        """The minimiser interface: relax ``net`` in ``box`` by Newton (see :func:`relax`)."""
        return relax(net, box, positions, self)

    def prepare(self, net: Network, positions, box):
        """What the next relaxations start from: a factor of the tangent at ``positions``."""
        return fct.build(net, positions, box, self.shift, self.compression, self.low_rank)

    def relax_warm(self, net: Network, box, positions, warm):
        """Relax from ``warm`` (from :meth:`prepare` or the last relaxation, same jitted
        computation); returns ``(RelaxResult, warm)``."""
        return relax_warm(net, box, positions, warm, self)

    holds_factors = True
    """Whether its warm starts hold sparse factors that live to the end of a jitted call (the
    cascades bound how many: `scenes.parts.Cascade.factor_limit`)."""

    name = "newton"
    needs_float64 = True
    """CHOLMOD factorises in double precision."""
    batchable = False
    """CHOLMOD has no batched solve: a vmapped batch would factorise member by member."""

    @property
    def carries_warm(self) -> bool:
        """Whether an event may start from the factor the last one ended with (``renew_cg``)."""
        return self.renew_cg > 0

    @property
    def factor(self) -> str | None:
        """The flat name of the factorised tangent (`FACTORS`), None if it has none."""
        return next((k for k, v in _FACTOR_FIELDS.items()
                     if v == (self.compression, self.refactor_exact)), None)

    def flat(self) -> dict:
        """The flat protocol fields of this minimiser (`scenes.protocol`); raises
        ``ValueError`` for settings the flat form has no field for.

        Examples:
            >>> NewtonSettings(force_tol=1e-8).flat()["factor"]
            'equilibrium'
        """
        only_flat(self, {*_FLAT_NAMES, "compression", "refactor_exact"})
        if self.factor is None:
            raise NotFlatError(f"compression = {self.compression} has no flat name; the flat "
                               f"form factorises one of {list(FACTORS)}")
        return {"minimiser": self.name, "factor": self.factor,
                **{name: getattr(self, field) for field, name in _FLAT_NAMES.items()}}

    @classmethod
    def from_flat(cls, flat: dict) -> "NewtonSettings":
        """The Newton minimiser of flat protocol fields (the rest at their defaults).

        Examples:
            >>> m = NewtonSettings.from_flat({"force_tol": 1e-8, "factor": "tensile"})
            >>> m.force_tol, m.compression, m.refactor_exact
            (1e-08, 0.0, False)
        """
        factor = flat.get("factor", NEWTON_FLAT_DEFAULTS["factor"])
        if factor not in FACTORS:
            raise ValueError(f"factor must be one of {list(FACTORS)}, got {factor!r}")
        compression, refactor_exact = _FACTOR_FIELDS[factor]
        kw = {field: flat[name] for field, name in _FLAT_NAMES.items() if name in flat}
        return cls(compression=compression, refactor_exact=refactor_exact, **kw)

    def safer(self) -> list:
        """This minimiser and the ones with each safer factor after it (`FACTORS`): the
        chain an event goes down when CHOLMOD rejects a factor (:meth:`run_event`)."""
        if self.factor is None:
            return [self]
        return [dataclasses.replace(self, compression=_FACTOR_FIELDS[f][0],
                                    refactor_exact=_FACTOR_FIELDS[f][1])
                for f in FACTORS[FACTORS.index(self.factor):]]

    def run_event(self, event, n_nodes: int, warm=None):
        """Run one jitted event, ``event(minimiser, warm) -> (state, event, warm)``, with the
        Newton minimiser's host-side safeguard. CHOLMOD rejects a tangent that is not positive
        definite by raising, which no jitted code can catch, so an event at which a factor is
        refused is recomputed from the same state with the next safer factor
        (``"exact"`` -> ``"equilibrium"`` -> ``"tensile"``, the last positive definite by
        construction), from a new factor, and flagged ``psd_retry``. CHOLMOD's kind is set
        for ``n_nodes`` first, and its factors are freed when memory calls for it
        (`factor.release_factors`), which invalidates every factor: only where no ``warm`` is
        carried in.
        """
        use_cholmod(self.cholmod, n_nodes=n_nodes)
        if warm is None:
            release_factors()
        chain = self.safer()
        for k, minimiser in enumerate(chain):
            start = warm if k == 0 else None
            try:  # the FFI's error surfaces when the result is materialised: block inside
                new, ev, w = jax.block_until_ready(event(minimiser, start))
            except Exception as err:  # jax.errors.JaxRuntimeError from the FFI call
                if k == len(chain) - 1 or "not positive definite" not in str(err):
                    raise
                continue
            if k:
                ev = eqx.tree_at(lambda e: e.psd_retry, ev, jnp.ones_like(ev.psd_retry))
            return new, ev, w

    exact_tangent = True
    """The event kernel's warm starts and crossing predictions follow the exact strain
    tangent ``ds/deps`` that :meth:`event_start` solves for."""

    def no_warm(self, net: Network, positions):
        """The warm start of an event that factorises afresh: `factor.empty` (a factor's
        shapes, so that the event compiles once)."""
        return fct.empty(net, positions, self.low_rank)

    def event_start(self, net: Network, positions, box, affine_force, velocity, warm):
        """``(warm, ds/deps, solves, factorisations)`` at the start of an event.

        Without a factor in ``warm`` (``warm.valid`` False), or with ``renew_cg = 0``, the
        tangent at the equilibrium ``positions`` is factorised (:meth:`prepare`). A factor
        carried over from the last event (with the Woodbury columns of the bonds broken since)
        is kept if it is of the same tangent as ``prepare``'s (not a tensile refactorisation
        from inside a relaxation, which preconditions 2 to 3 times worse) and solves for
        ``ds/deps`` in at most ``renew_cg`` CG iterations, and replaced otherwise. ``ds/deps``
        (fractional, ``(n, 2)``) is the exact non-affine velocity, the solve of ``K u =
        affine_force()`` (the force per unit control parameter of an affine step, ``(n, 2)``);
        zero where that solve fails (an unstable state has no linear response). ``velocity``
        (the last step's) is not used.
        """
        one = jnp.ones((), jnp.int32)
        inv_box_t = jnp.linalg.inv(box).T

        def tangent(w):
            u, k, ok = factor_solve(net, positions, box, affine_force(), w, TANGENT_RTOL,
                                    self.max_cg)
            return jnp.where(ok, u @ inv_box_t, 0.0), k, ok

        def fresh(_):
            w = self.prepare(net, positions, box)
            v, k, _ = tangent(w)
            return w, v, k, one

        def carried(w):
            w, extra, overflow = fct.remove_broken(w, net, box)
            v, k, ok = tangent(w)
            renew = overflow | ~ok | (k > self.renew_cg) | (w.compression != self.compression)
            w, v, k2, f = jax.lax.cond(renew, fresh, lambda _: (w, v, 0 * k, 0 * one), None)
            return w, v, extra + k + k2, f

        if self.renew_cg == 0:  # no carried factor: one compiled path
            return fresh(None)
        return jax.lax.cond(warm.valid, carried, fresh, warm)


def relax(net: Network, box, positions=None, settings: NewtonSettings = NewtonSettings()
          ) -> RelaxResult:
    """Minimise the spring energy over node positions at fixed ``box`` by Newton's method.

    Args:
        net: network; its ``positions`` are the start unless ``positions`` is given.
        box: current box, shape ``(2, 2)``.
        positions: optional fractional start positions, shape ``(n, 2)``, float64.
        settings: Newton settings.

    Returns:
        A `RelaxResult`: ``steps`` counts Newton iterations (plus FIRE steps of a fallback),
        ``solves`` and ``factorizations`` the sparse work, ``indefinite`` the iterations that
        met negative curvature, ``fallback`` whether FIRE had to finish. Jit-compatible.

    Examples:
        >>> import jax, numpy as np
        >>> jax.config.update("jax_enable_x64", True)
        >>> from dnet_jax.energy import bond_strains
        >>> from dnet_jax.loading import strained_box
        >>> from dnet_jax.network import make_network
        >>> pos = np.array([[0.5, 0.125], [0.5, 0.3], [0.5, 0.625], [0.5, 0.875]])
        >>> net = make_network(pos, 4 * np.eye(2), [[0, 1], [1, 2], [2, 3], [3, 0]],
        ...                    1.0, 1.0, 10.0, 0)
        >>> box = strained_box(net.box, 0.1)            # a chain of 4 springs, node 1 displaced

        >>> res = relax(net, box, settings=NewtonSettings(force_tol=1e-12))
        >>> bool(res.converged), np.asarray(bond_strains(net, res.positions, box)).round(6).tolist()
        (True, [0.1, 0.1, 0.1, 0.1])
    """
    return relax_warm(net, box, positions, None, settings)[0]


def relax_warm(net: Network, box, positions, factor, settings: NewtonSettings = NewtonSettings()):
    """:func:`relax` starting from a given preconditioner (a `factor.Preconditioner` made in
    the same jitted computation, e.g. at the last equilibrium; ``None``: factorise at the
    start). Bonds broken since it was made are removed from it by Woodbury columns
    (`factor.remove_broken`); where they do not fit, it is refactorised at ``positions``.

    Returns ``(RelaxResult, factor)``: the factor in use at the end, for the next relaxation.

    Examples:
        Two relaxations in one jitted computation, the second starting from the first's factor:
        the ring stretched by 10 % and then by 20 %, each from a displaced start.

        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.energy import bond_strains
        >>> from dnet_jax.loading import strained_box
        >>> ring = toy.ring()       # a ring of 3 along y, one weak
        >>> kick = ring.positions + np.array([[0.0, 0.01], [0.0, 0.0], [0.0, 0.0]])

        >>> @jax.jit
        ... def two_steps(s):
        ...     first, pc = relax_warm(ring, strained_box(ring.box, 0.1), s, None)
        ...     second, _ = relax_warm(ring, strained_box(ring.box, 0.2), first.positions, pc)
        ...     return first.converged, second.converged, second.positions
        >>> ok1, ok2, s = two_steps(kick)
        >>> bool(ok1), bool(ok2)
        (True, True)
        >>> np.asarray(bond_strains(ring, s, strained_box(ring.box, 0.2))).round(9).tolist()
        [0.2, 0.2, 0.2]
    """
    return engine.relax_warm(net, box, positions, factor, settings)


relax_jit = jax.jit(relax)
