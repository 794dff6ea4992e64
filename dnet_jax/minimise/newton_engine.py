"""The Newton relaxation loop behind `newton.relax_warm`: inexact Newton steps by CG on the exact
Hessian, preconditioned by a sparse factor, with negative-curvature steps, a trust radius, a
backtracking line search and a FIRE fallback (the module docstring of `dnet_jax.minimise.newton`
explains each). Everything here runs inside one jitted ``lax.while_loop``; the loop carries
named fields (`_Iterate`, `_Trial`), and every constant of the loop is named below with where it
comes from. ``settings`` is a `NewtonSettings` (read by attribute only).
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ..energy import total_energy
from ..linalg import factor as fct
from ..linalg.cg import hessian_fn, pcg, projector
from ..network import Network
from .fire import force_norms, relax as fire_relax, relax_result

FORCE_AIM = 0.3
"""An inexact solve aims at a residual of this fraction of ``force_tol``, so that one step can
reach the tolerance."""
RTOL_CAP = 0.1
"""The loosest relative residual of a Newton solve (beyond it the step is not Newton's)."""
ARMIJO = 1e-4
"""Sufficient decrease of the line search, the usual Armijo constant."""
ENERGY_SLACK = 1e-13
"""Relative energy change below which the line search accepts a step that lowers the rms force
instead: near an equilibrium the energy changes at its round-off (float64)."""
MIN_PUSH = 1e-4
"""Shortest push along a direction of negative curvature (length units), so a saddle is left."""
TINY = 1e-300
"""Guard of divisions by an rms force that is zero (float64 only: CHOLMOD is double precision)."""


class _Trial(eqx.Module):
    """The line search's carry: step fraction, tries so far, accepted, the trial state."""

    alpha: Array
    tries: Array
    ok: Array
    s: Array
    e: Array
    f: Array
    rms: Array


class _Iterate(eqx.Module):
    """The Newton loop's carry."""

    s: Array  # fractional positions, (n, 2)
    e: Array  # energy
    f: Array  # real forces, (n, 2)
    rms: Array  # rms force
    it: Array  # Newton iterations
    factor: Any  # the preconditioner in use (`factor.Preconditioner`)
    solves: Array  # sparse solves (CG runs)
    factorizations: Array
    indefinite: Array  # iterations that met negative curvature
    stalled: Array  # the line search found no descent
    rms_prev: Array  # rms force before the last step (Eisenstat-Walker forcing)


def relax_warm(net: Network, box, positions, factor, settings):
    """``(RelaxResult, factor)`` of a Newton relaxation from ``factor`` (None: factorise at the
    start); see `dnet_jax.minimise.newton.relax_warm`."""
    s0 = net.positions if positions is None else positions
    valid = net.node_valid[:, None]
    box_inv = jnp.linalg.inv(box)
    tol = jnp.asarray(settings.force_tol, s0.dtype)
    radius = settings.max_displacement
    project = projector(net)

    def evaluate(s):
        e, g = jax.value_and_grad(lambda x: total_energy(net, x, box))(s)
        f = jnp.where(valid, -g, 0.0)
        return e, f, force_norms(net, f)[0]

    def exact_factor_at(s):
        return fct.build(net, s, box, settings.shift, settings.compression, settings.low_rank)

    def safe_factor_at(s):
        return fct.build(net, s, box, settings.shift, 0.0, settings.low_rank)

    def line_search(s, e, f, rms, d):
        fd = jnp.vdot(f, d)
        d_max = jnp.sqrt(jnp.max(jnp.sum(d**2, axis=-1)))
        alpha0 = jnp.minimum(1.0, radius / jnp.where(d_max > 0, d_max, 1.0))
        slack = ENERGY_SLACK * (1.0 + jnp.abs(e))

        def cond(c):
            return ~c.ok & (c.tries < settings.line_search)

        def body(c):
            alpha = jnp.where(c.tries == 0, c.alpha, 0.5 * c.alpha)
            s_t = s + alpha * (d @ box_inv.T)
            e_t, f_t, rms_t = evaluate(s_t)
            ok = (e_t <= e - ARMIJO * alpha * fd) | ((e_t <= e + slack) & (rms_t < rms))
            return _Trial(alpha, c.tries + 1, ok & jnp.isfinite(e_t), s_t, e_t, f_t, rms_t)

        t = jax.lax.while_loop(cond, body, _Trial(alpha0, jnp.zeros((), jnp.int32),
                                                  jnp.zeros((), bool), s, e, f, rms))
        pick = lambda new, old: jnp.where(t.ok, new, old)
        return t.ok, pick(t.s, s), pick(t.e, e), pick(t.f, f), pick(t.rms, rms)

    def cond(c):
        return (c.rms >= tol) & (c.it < settings.max_iter) & ~c.stalled

    def body(c):
        s, f, rms, tok = c.s, c.f, c.rms, c.factor
        precond = lambda r: project(fct.apply(tok, r))
        hvp = hessian_fn(net, s, box)
        b = project(f)
        # Inexact Newton: a solve accurate enough to reach the tolerance in this step, never
        # looser than RTOL_CAP nor tighter than cg_rtol. With ``forcing`` > 0 also no tighter
        # than forcing * (rms / rms_prev)^2 (Eisenstat & Walker's choice 2): loose solves
        # while Newton converges slowly.
        need = FORCE_AIM * tol / jnp.maximum(rms, TINY)
        ew = settings.forcing * (rms / jnp.maximum(c.rms_prev, TINY)) ** 2
        rtol = jnp.clip(jnp.maximum(need, ew), settings.cg_rtol, RTOL_CAP)
        run = pcg(lambda v: project(hvp(v)), b, precond, rtol, settings.max_cg)
        x, p, k, neg, conv = run.x, run.direction, run.iterations, run.negative, run.converged
        # Negative curvature: the last CG iterate (or the preconditioned force, a descent
        # direction), plus the direction found, downhill, as long as the preconditioned force
        # step (at least MIN_PUSH, so that a saddle is left; at most the trust radius). A
        # longer push could hop into another basin than the one FIRE's damped dynamics reaches.
        g = precond(b)
        norm = lambda v: jnp.sqrt(jnp.max(jnp.sum(v**2, axis=-1)))
        reach = jnp.clip(norm(g), MIN_PUSH, radius)
        p_max = norm(p)
        p_down = jnp.where(jnp.vdot(b, p) < 0, -p, p) * reach / jnp.where(p_max > 0, p_max, 1.0)
        d = jnp.where(neg, jnp.where(k > 0, x, g) + p_down, x)
        # Not a descent direction (should not happen): the preconditioned force is one.
        d = jnp.where(jnp.vdot(b, d) > 0, d, g)
        ok, s_new, e_new, f_new, rms_new = line_search(s, c.e, f, rms, d)
        # Refactorise where the factor no longer preconditions well, with the tensile part
        # (away from an equilibrium the exact tangent may be indefinite).
        refactor = ok & ((k > settings.refactor_after) | neg | ~conv)
        if settings.refactor_exact:
            # The exact tangent, and only where CG saw no negative curvature; while the state
            # is unstable the old factor stays (a tensile factor would precondition worse).
            refactor = refactor & ~neg
            tok = jax.lax.cond(refactor, exact_factor_at, lambda _: tok, s_new)
        else:
            tok = jax.lax.cond(refactor, safe_factor_at, lambda _: tok, s_new)
        return _Iterate(s_new, e_new, f_new, rms_new, c.it + 1, tok, c.solves + k + 1,
                        c.factorizations + refactor.astype(jnp.int32),
                        c.indefinite + neg.astype(jnp.int32), ~ok, rms)

    e0, f0, rms0 = evaluate(s0)
    zero = jnp.zeros((), jnp.int32)
    if factor is None:
        need = rms0 >= tol
        tok0 = jax.lax.cond(need, safe_factor_at,
                            lambda s: fct.empty(net, s, settings.low_rank), s0)
        facts0, solves0 = need.astype(jnp.int32), zero
    else:
        tok0, solves0, overflow = fct.remove_broken(factor, net, box)
        refresh = overflow & (rms0 >= tol)
        tok0 = jax.lax.cond(refresh, safe_factor_at, lambda _: tok0, s0)
        facts0 = refresh.astype(jnp.int32)
    init = _Iterate(s0, e0, f0, rms0, zero, tok0, solves0, facts0, zero, jnp.zeros((), bool),
                    jnp.asarray(jnp.inf, rms0.dtype))
    c = jax.lax.while_loop(cond, body, init)
    s, e, rms, it = c.s, c.e, c.rms, c.it

    newton_ok = rms < tol
    f_max = force_norms(net, c.f)[1]
    if settings.fallback:
        def finish(s):
            r = fire_relax(net, box, s, settings.fire)
            return r.positions, r.energy, r.rms_force, r.max_force, r.steps

        s, e, rms, f_max, fire_steps = jax.lax.cond(
            newton_ok, lambda s: (s, e, rms, f_max, zero), finish, s)
    else:
        fire_steps = zero
    return relax_result(s, e, rms, f_max, it + fire_steps, rms < tol, c.solves,
                        c.factorizations, ~newton_ok, c.indefinite), c.factor
