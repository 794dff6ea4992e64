"""Linear response of a relaxed network: Hessian-vector products, CG solves and moduli.

Near a mechanical equilibrium ``s*`` at strain ``eps0``, write node positions as the affinely
strained reference plus a real non-affine displacement ``u`` (shape ``(n, 2)``):

    r = box(eps0 + d) @ s* + u,      f(u, d) = E(r(u, d)).

(Derivatives in ``u`` are taken through jax-md's ``space.transform`` convention, in which a
tangent of the fractional positions is a real displacement; see ``energy.real_forces``.)

The relaxed response to a strain increment ``d`` solves the force balance to first order,

    H du/d(d) = -d/d(d) grad_u f,     H = grad_u grad_u f    (Hessian, real coordinates),

and the modulus is the total derivative ``G = dSigma_yy/deps = d_eps Sigma + grad_u Sigma . du``
(affine term plus non-affine relaxation). ``H`` is never formed: a conjugate-gradient solve uses
Hessian-vector products (``jax.jvp`` of ``jax.grad``) with a 2x2 block-Jacobi preconditioner
(or a CHOLMOD factor, ``CGSettings.preconditioner``): `dnet_jax.linalg.cg`, re-exported here.
Zero modes (global translations, rattlers, floppy dangling parts) are harmless: the right-hand
side has no component along them at a force-balanced state, CG stays in the range of ``H``, and
isolated nodes get a zero preconditioner block. No FIRE is involved: this is exact to the CG
tolerance.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..linalg.cg import (PRECONDITIONERS, CGSettings, LinearSolve, block_jacobi,  # noqa: F401
                 cg_solve, hvp_fn, preconditioner)
from ..energy import stress, total_energy
from ..loading import UNIAXIAL, Loading
from ..network import MATRIX, SACRIFICIAL, Network


class Moduli(eqx.Module):
    """Linear-response slopes ``dSigma_yy/deps`` (stress units) of one network state.

    Attributes:
        G: slope of the total stress.
        G_sacrificial, G_matrix: slopes of the sacrificial and matrix parts of that stress
            (they add up to ``G``); in a double network these are the paper's ``G_S``, ``G_M``.
        solve: the CG solve behind them.

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(Moduli)]
        ['G', 'G_sacrificial', 'G_matrix', 'solve']
    """

    G: Float[Array, ""]
    G_sacrificial: Float[Array, ""]
    G_matrix: Float[Array, ""]
    solve: LinearSolve


def _positions(net: Network, s_star, eps0, u, d, loading: Loading = UNIAXIAL):
    # jax-md convention (see energy.real_forces): a tangent of the fractional positions is a
    # real displacement, so ``s_star + u`` has the right derivatives at u = 0, the only point
    # where this map is differentiated.
    return s_star + u, loading.box(net.box, eps0 + d)


def _energy_of(net: Network, s_star, eps0, loading: Loading = UNIAXIAL):
    def f(u, d):
        s, box = _positions(net, s_star, eps0, u, d, loading)
        return total_energy(net, s, box)

    return f


def newton_refine(net: Network, positions, box, steps: int = 3,
                  settings: CGSettings = CGSettings(rtol=1e-6)):
    """Refine a near-equilibrium by ``steps`` Newton steps ``H du = F`` (one CG each).

    FIRE's rms-force stop leaves a residual force; linear response and implicit gradients
    assume exact force balance. Starting from a FIRE state, a few Newton steps bring the rms
    force down to round-off, so moduli of loaded or pre-stressed networks are exact to the CG
    tolerance. Each step is an inexact Newton step (CG to ``settings.rtol``): the force falls
    by about that factor per step. The force's round-off component along the global
    translation is projected out first; at a force of 1e-10 it would otherwise sit above a
    relative CG tolerance and CG would chase a zero mode. A step is kept only if it lowers the
    rms force (at round-off level the right-hand side is noise along the zero modes).

    Jit-compatible (``steps`` and ``settings`` static). Returns ``(positions, rms_force)``.

    Examples:
        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.energy import bond_strains
        >>> from dnet_jax.loading import strained_box
        >>> ring = toy.ring()       # a ring of 3 along y, one weak
        >>> box = strained_box(ring.box, 0.1)
        >>> near = ring.positions + np.array([[0.0, 1e-4], [0.0, 0.0], [0.0, 0.0]])

        >>> refine = jax.jit(newton_refine, static_argnums=(3,))
        >>> s, rms = refine(ring, near, box, 3)         # three Newton steps
        >>> float(rms) < 1e-12, np.asarray(bond_strains(ring, s, box)).round(12).tolist()
        (True, [0.1, 0.1, 0.1])
    """
    from ..energy import real_forces
    from ..minimise.fire import force_norms

    valid = net.node_valid[:, None]

    def rms_of(x):
        return force_norms(net, real_forces(net, x, box))[0]

    def step(_, carry):
        s, rms = carry
        f = jnp.where(valid, real_forces(net, s, box), 0.0)
        f = jnp.where(valid, f - jnp.sum(f, 0) / jnp.maximum(jnp.sum(valid), 1), 0.0)
        sol = cg_solve(hvp_fn(net, s, box), f, preconditioner(net, s, box, settings), settings)
        trial = s + jnp.linalg.solve(box, sol.x.T).T
        rms_trial = rms_of(trial)
        better = rms_trial < rms
        return jnp.where(better, trial, s), jnp.where(better, rms_trial, rms)

    return jax.lax.fori_loop(0, steps, step, (positions, rms_of(positions)))


_newton_refine_jit = jax.jit(newton_refine, static_argnums=(3, 4))


def newton_polish(net: Network, positions, box, iterations: int = 5,
                  settings: CGSettings = CGSettings(rtol=1e-6)):
    """:func:`newton_refine`, jitted, with 5 steps by default (for host-side callers).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.energy import real_forces
        >>> from dnet_jax.loading import strained_box
        >>> box = strained_box(ring.box, 0.1)
        >>> near = ring.positions + np.array([[0.0, 1e-4], [0.0, 0.0], [0.0, 0.0]])   # off by 3e-4
        >>> s, rms = newton_polish(ring, near, box)        # (positions, rms force)
        >>> float(rms) < 1e-12, float(np.abs(np.asarray(real_forces(ring, s, box))).max()) < 1e-12
        (True, True)
    """
    return _newton_refine_jit(net, positions, box, iterations, settings)


#: FIRE settings of :func:`equilibrate`: tight enough that Newton polishing starts in its basin.
EQUILIBRATE_FIRE_TOL = 1e-8
EQUILIBRATE_FIRE_STEPS = 1_000_000


def equilibrate(net: Network, force_tol: float = 1e-10) -> tuple[Network, dict]:
    """``net`` brought to force balance at its own box if it is not there already (a network
    read from another code, or written at a looser tolerance): FIRE to rms force
    :data:`EQUILIBRATE_FIRE_TOL`, then :func:`newton_polish`. Linear response (moduli) is
    only meaningful at an equilibrium.

    Returns the network (positions replaced if it was relaxed) and a report:
    ``initial_rms_force``, ``pre_relaxed``, and when relaxed ``fire_steps``, ``rms_force`` and
    ``pre_relax_converged`` (whether ``rms_force <= force_tol``). Forces in units of ``mu_s``.

    Examples:
        A ring written with one node displaced is brought back to force balance, every
        bond at its rest length again (and a balanced one is returned as it is):

        >>> import equinox as eqx, numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.energy import bond_strains
        >>> ring = toy.ring()       # a ring of 3 along y, at rest
        >>> moved = eqx.tree_at(lambda n: n.positions, ring,
        ...                     ring.positions + np.array([[0.0, 0.01], [0.0, 0.0], [0.0, 0.0]]))

        >>> net, report = equilibrate(moved)
        >>> report["pre_relaxed"], report["pre_relax_converged"]
        (True, True)
        >>> float(np.abs(np.asarray(bond_strains(net, net.positions, net.box))).max()) < 1e-12
        True
        >>> equilibrate(ring)[1]["pre_relaxed"]
        False
    """
    from ..energy import real_forces
    from ..minimise.fire import FireSettings, force_norms, relax_jit

    rms0 = float(force_norms(net, real_forces(net, net.positions, net.box))[0])
    if rms0 <= force_tol:
        return net, {"initial_rms_force": rms0, "pre_relaxed": False}
    res = relax_jit(net, net.box, None, FireSettings(force_tol=EQUILIBRATE_FIRE_TOL,
                                                     max_steps=EQUILIBRATE_FIRE_STEPS))
    s, rms = newton_polish(net, res.positions, net.box)
    net = eqx.tree_at(lambda n: n.positions, net, jnp.mod(s, 1.0))
    return net, {"initial_rms_force": rms0, "pre_relaxed": True, "fire_steps": int(res.steps),
                 "rms_force": float(rms), "pre_relax_converged": bool(float(rms) <= force_tol)}


def affine_force(net: Network, positions=None, eps0=0.0, loading: Loading = UNIAXIAL
                 ) -> Float[Array, "n 2"]:
    """The node forces per unit strain that an affine strain step of ``loading`` (default the
    uniaxial stretch) puts on a relaxed state (``-d/deps grad_u E``), shape ``(n, 2)``: the
    right-hand side of the strain response.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> (np.asarray(affine_force(net)) + 0.0).round(6).tolist()  # k l0 on each end, inwards
        [[0.0, 1.0], [0.0, -1.0]]
    """
    s_star = net.positions if positions is None else positions
    f = _energy_of(net, s_star, eps0, loading)
    zero_u = jnp.zeros_like(s_star)
    grad_u = jax.grad(f, argnums=0)
    b = -jax.jvp(lambda d: grad_u(zero_u, d), (jnp.zeros(()),), (jnp.ones(()),))[1]
    return jnp.where(net.node_valid[:, None], b, 0.0)


def strain_response(net: Network, positions=None, eps0=0.0,
                    settings: CGSettings = CGSettings(), loading: Loading = UNIAXIAL
                    ) -> LinearSolve:
    """Non-affine displacement per unit strain ``du/deps`` of ``loading``, shape ``(n, 2)``
    (real units).

    ``positions`` must be a relaxed state at strain ``eps0`` (default: the network's own
    positions at zero strain, where a generated network is exactly stress-free).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> r = strain_response(ring)          # a uniform ring stretches affinely: du/deps = 0
        >>> bool(r.converged), float(np.abs(np.asarray(r.x)).max()) < 1e-15
        (True, True)
    """
    s_star = net.positions if positions is None else positions
    b = affine_force(net, s_star, eps0, loading)
    box = loading.box(net.box, eps0)
    return cg_solve(hvp_fn(net, s_star, box), b, preconditioner(net, s_star, box, settings),
                    settings)


def moduli(net: Network, positions=None, eps0=0.0, settings: CGSettings = CGSettings(),
           loading: Loading = UNIAXIAL) -> Moduli:
    """``dSigma/deps`` of the stress that ``loading`` reports (the uniaxial stretch's
    ``Sigma_yy``, the default), total and its sacrificial and matrix parts.

    Jit-compatible and vmappable. For one network alone, pass ``net.only_kind(kind)``.
    Units of ``mu_s``; the solve of the non-affine response is in ``Moduli.solve``.

    Examples:
        A ring of three springs along y, in a box of side ``L = 3``, deforms affinely:
        ``G = mu / L``.

        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> ring = make_network([[0.5, 1 / 6], [0.5, 0.5], [0.5, 5 / 6]], 3.0 * np.eye(2),
        ...                     [[0, 1], [1, 2], [2, 0]], l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> m = moduli_jit(ring)                    # moduli, compiled once
        >>> round(float(m.G), 12), float(m.G_matrix), bool(m.solve.converged)
        (0.333333333333, 0.0, True)
    """
    s_star = net.positions if positions is None else positions
    sol = strain_response(net, s_star, eps0, settings, loading)

    def sigma(t):
        s, box = _positions(net, s_star, eps0, t * sol.x, t, loading)
        st = stress(net, s, box)
        return loading.reported(jnp.stack([st["total"], st["sacrificial"], st["matrix"]]))

    g = jax.jvp(sigma, (jnp.zeros(()),), (jnp.ones(()),))[1]
    return Moduli(G=g[0], G_sacrificial=g[1], G_matrix=g[2], solve=sol)


moduli_jit = jax.jit(moduli)


def modulus_report(net: Network, settings: CGSettings = CGSettings()) -> dict:
    """All the moduli a user asks of a network at zero strain, as plain floats.

    For a double network: ``G_D`` with its shares ``G_S``, ``G_M`` (``G_D = G_S + G_M``), the
    ratios ``G_D/G_S`` and ``G_D/G_M``, and each network stretched alone
    (``G_S_alone``, ``G_M_alone``). For a single network: its ``G``. Each entry records whether
    its CG solve converged.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> report = modulus_report(ring)          # all bonds sacrificial: a single network
        >>> round(report["G"], 9), report["cg_converged"]
        (0.333333333, {'full': True})
    """
    kinds = set(int(k) for k in jnp.unique(net.kind[net.active]))
    out = {}
    m = moduli_jit(net, None, 0.0, settings)
    conv = {"full": bool(m.solve.converged)}
    iters = {"full": int(m.solve.iterations)}
    if kinds == {SACRIFICIAL, MATRIX}:
        out.update(G_D=float(m.G), G_S=float(m.G_sacrificial), G_M=float(m.G_matrix))
        out["G_D/G_S"] = out["G_D"] / out["G_S"] if out["G_S"] else float("inf")
        out["G_D/G_M"] = out["G_D"] / out["G_M"] if out["G_M"] else float("inf")
        for kind, name in ((SACRIFICIAL, "S"), (MATRIX, "M")):
            alone = moduli_jit(net.only_kind(kind), None, 0.0, settings)
            out[f"G_{name}_alone"] = float(alone.G)
            conv[name] = bool(alone.solve.converged)
            iters[name] = int(alone.solve.iterations)
    else:
        out["G"] = float(m.G)
    out["cg_converged"] = conv
    out["cg_iterations"] = iters
    return out

