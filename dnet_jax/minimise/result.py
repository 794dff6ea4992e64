"""What every minimiser shares: the result of a relaxation (`RelaxResult`, with ``converged``,
the residual and the step count: nothing fails silently), the rms and largest node force over
valid nodes (`force_norms`), the minimiser interface (`Minimiser`), and the check that keeps a
minimiser's settings saveable in the flat protocol form (`only_flat`)."""

from __future__ import annotations

import dataclasses
from typing import Protocol

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..network import Network


class NotFlatError(ValueError):
    """A minimiser's settings that the flat protocol form, which files save, cannot hold."""


def only_flat(settings, fields) -> None:
    """Raise if a minimiser's ``settings`` has a field outside ``fields`` away from its
    default: the flat protocol form, which files save, could not hold it."""
    default = type(settings)()
    off = [f.name for f in dataclasses.fields(settings)
           if f.name not in fields and getattr(settings, f.name) != getattr(default, f.name)]
    if off:
        raise NotFlatError(f"{type(settings).__name__} settings {off} have no field in the flat "
                         f"protocol form, which files save; keep them at their defaults")


class Minimiser(Protocol):
    """The minimiser interface: what the cascades, the event kernel and the protocol ask of a
    minimiser (`FireSettings`, `NewtonSettings`).

    * relaxing: ``relax(net, box, positions)``, ``prepare(net, positions, box) -> warm``,
      ``relax_warm(net, box, positions, warm) -> (RelaxResult, warm)``;
    * an event's start and host-side care: ``event_start(net, positions, box, affine_force,
      velocity, warm) -> (warm, ds/deps, solves, factorisations)``, ``no_warm(net,
      positions)``, ``run_event(event, n_nodes, warm)``;
    * saving: ``name``, ``flat() -> dict``, ``from_flat(flat)`` (a class method);
    * what it can do: ``exact_tangent`` (its event start solves for ``ds/deps``),
      ``holds_factors`` (warm starts live to the end of a jitted call), ``carries_warm`` (an
      event may start from the last one's), ``needs_float64``, ``batchable`` (runs under vmap),
      and ``fire`` (the FIRE settings of FIRE relaxations beside its own).

    Examples:
        >>> from dnet_jax.minimise import FireSettings, NewtonSettings
        >>> members = ("relax", "prepare", "relax_warm", "event_start", "no_warm", "run_event",
        ...            "flat", "from_flat", "exact_tangent", "holds_factors", "carries_warm",
        ...            "needs_float64", "batchable", "fire", "name")
        >>> all(hasattr(m, k) for m in (FireSettings(), NewtonSettings()) for k in members)
        True
    """

    force_tol: float
    name: str
    exact_tangent: bool
    holds_factors: bool
    carries_warm: bool
    needs_float64: bool
    batchable: bool

    def relax(self, net: Network, box, positions=None) -> "RelaxResult": ...

    def prepare(self, net: Network, positions, box): ...

    def relax_warm(self, net: Network, box, positions, warm): ...

    def event_start(self, net: Network, positions, box, affine_force, velocity, warm): ...

    def no_warm(self, net: Network, positions): ...

    def run_event(self, event, n_nodes: int, warm=None): ...

    def flat(self) -> dict: ...


class RelaxResult(eqx.Module):
    """Outcome of a relaxation, whichever minimiser ran it (FIRE or Newton).

    Attributes:
        positions: relaxed fractional positions, shape ``(n, 2)``.
        energy: spring energy at ``positions``.
        rms_force: rms real-space node force over valid nodes.
        max_force: largest node force magnitude.
        steps: iterations taken: FIRE steps, or Newton iterations plus the FIRE steps of a
            fallback.
        converged: ``rms_force < force_tol``.
        solves: sparse triangular solves (factor applications; 0 for FIRE).
        factorizations: sparse Cholesky factorisations (0 for FIRE).
        fallback: Newton gave up (step limit or no descent) and FIRE finished the relaxation.
        indefinite: Newton iterations whose tangent showed negative curvature (an unstable
            state, a saddle or a snap-through on the way).

    Examples:
        >>> import numpy as np
        >>> r = relax_result(np.zeros((2, 2)), 0.0, 1e-12, 2e-12, steps=3, converged=True)
        >>> bool(r.converged), int(r.steps), int(r.solves), bool(r.fallback)   # FIRE: no solves
        (True, 3, 0, False)
    """

    positions: Float[Array, "n 2"]
    energy: Float[Array, ""]
    rms_force: Float[Array, ""]
    max_force: Float[Array, ""]
    steps: Int[Array, ""]
    converged: Bool[Array, ""]
    solves: Int[Array, ""]
    factorizations: Int[Array, ""]
    fallback: Bool[Array, ""]
    indefinite: Int[Array, ""]


def relax_result(positions, energy, rms_force, max_force, steps, converged, solves=0,
                 factorizations=0, fallback=False, indefinite=0) -> RelaxResult:
    """A `RelaxResult` with the solver counters as int32/bool arrays (zero for FIRE).

    Examples:
        >>> r = relax_result(None, 1.5, 0.0, 0.0, steps=7, converged=False)
        >>> r.steps.dtype.name, bool(r.converged), float(r.energy)
        ('int32', False, 1.5)
    """
    i32 = lambda x: jnp.asarray(x, jnp.int32)
    return RelaxResult(positions=positions, energy=energy, rms_force=rms_force,
                       max_force=max_force, steps=i32(steps), converged=jnp.asarray(converged),
                       solves=i32(solves), factorizations=i32(factorizations),
                       fallback=jnp.asarray(fallback), indefinite=i32(indefinite))


def unrelaxed(positions) -> "RelaxResult":
    """A loop carry's stand-in for a relaxation before the first one (never returned as a
    result: ``converged`` is False).

    Examples:
        >>> import jax.numpy as jnp
        >>> r = unrelaxed(jnp.zeros((3, 2)))
        >>> r.positions.shape, bool(r.converged), int(r.steps)
        ((3, 2), False, 0)
    """
    zero = jnp.zeros((), positions.dtype)
    return relax_result(positions, zero, zero, zero, 0, False)


def force_norms(net: Network, forces) -> tuple[Array, Array]:
    """``(rms, max)`` of the node force magnitudes over valid nodes.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> rms, biggest = force_norms(net, np.array([[0.0, 0.1], [0.0, -0.1]]))
        >>> round(float(rms), 12), round(float(biggest), 12)
        (0.1, 0.1)
    """
    f2 = jnp.where(net.node_valid, jnp.sum(forces**2, axis=-1), 0.0)
    n = jnp.maximum(jnp.sum(net.node_valid), 1)
    return jnp.sqrt(jnp.sum(f2) / n), jnp.sqrt(jnp.max(f2))
