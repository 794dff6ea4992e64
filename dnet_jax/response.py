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
(or a CHOLMOD factor, ``CGSettings.preconditioner``).
Zero modes (global translations, rattlers, floppy dangling parts) are harmless: the right-hand
side has no component along them at a force-balanced state, CG stays in the range of ``H``, and
isolated nodes get a zero preconditioner block. No FIRE is involved: this is exact to the CG
tolerance.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .energy import bond_vectors, spring_constants, strained_box, stress_yy, total_energy
from .network import MATRIX, SACRIFICIAL, Network


class CGSettings(eqx.Module):
    """Conjugate-gradient stopping rule (``|r| <= rtol |b|`` or ``max_iter`` iterations) and
    preconditioner.

    ``preconditioner``: ``"jacobi"`` (default: the 2x2 diagonal blocks of the Hessian, runs on
    every device) or ``"cholmod"`` (a sparse Cholesky factor of the Hessian's tensile part,
    exact at a stress-free state: CG then converges in a few iterations; CPU, float64;
    :func:`preconditioner`, measured in ``docs/results.md``).

    Examples:
        >>> CGSettings().rtol, CGSettings(preconditioner="cholmod").preconditioner
        (1e-10, 'cholmod')
    """

    rtol: float = eqx.field(static=True, default=1e-10)
    max_iter: int = eqx.field(static=True, default=20_000)
    preconditioner: str = eqx.field(static=True, default="jacobi")

    def __check_init__(self):
        if not (0 < self.rtol < 1):
            raise ValueError(f"rtol must lie in (0, 1), got {self.rtol}")
        if not (isinstance(self.max_iter, int) and self.max_iter >= 1):
            raise ValueError(f"max_iter must be an integer >= 1, got {self.max_iter}")
        if self.preconditioner not in PRECONDITIONERS:
            raise ValueError(f"preconditioner must be one of {list(PRECONDITIONERS)}, "
                             f"got {self.preconditioner!r}")


PRECONDITIONERS = ("jacobi", "cholmod")


class LinearSolve(eqx.Module):
    """Result of a CG solve ``H x = b``: solution, iterations, relative residual, converged.

    Examples:
        >>> import jax.numpy as jnp
        >>> b = jnp.ones((2, 2))
        >>> r = cg_solve(lambda v: 2.0 * v, b, lambda r: r)     # H = 2 I
        >>> type(r).__name__, r.x.tolist(), bool(r.converged)
        ('LinearSolve', [[0.5, 0.5], [0.5, 0.5]], True)
    """

    x: Float[Array, "n 2"]
    iterations: Int[Array, ""]
    residual: Float[Array, ""]
    converged: Bool[Array, ""]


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


def _positions(net: Network, s_star, eps0, u, d):
    # jax-md convention (see energy.real_forces): a tangent of the fractional positions is a
    # real displacement, so ``s_star + u`` has the right derivatives at u = 0, the only point
    # where this map is differentiated.
    return s_star + u, strained_box(net.box, eps0 + d)


def _energy_of(net: Network, s_star, eps0):
    def f(u, d):
        s, box = _positions(net, s_star, eps0, u, d)
        return total_energy(net, s, box)

    return f


def hvp_fn(net: Network, positions, box):
    """``v -> H v``: the real-space Hessian of the energy at fractional ``positions`` in ``box``.

    ``v`` has shape ``(n, 2)`` and is a real displacement (jax-md's transform convention).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> hv = hvp_fn(net, net.positions, net.box)
        >>> (np.asarray(hv(np.array([[0.0, 1.0], [0.0, 0.0]]))) + 0.0).round(6).tolist()
        [[0.0, 1.666667], [0.0, -1.666667]]
    """
    grad_s = jax.grad(lambda x: total_energy(net, x, box))
    return lambda v: jax.jvp(grad_s, (positions,), (v,))[1]


def block_jacobi(net: Network, positions, box) -> Float[Array, "n 2 2"]:
    """Inverse 2x2 diagonal blocks of the Hessian (pseudo-inverse where a block is singular).

    Each active bond adds ``k e e^T + max(T, 0) / l (I - e e^T)`` to both end nodes.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> (np.asarray(block_jacobi(net, net.positions, net.box)) + 0.0).round(6).tolist()
        [[[0.0, 0.0], [0.0, 0.6]], [[0.0, 0.0], [0.0, 0.6]]]
    """
    d = bond_vectors(net, positions, box)
    l = jnp.linalg.norm(d, axis=-1)
    e = d / jnp.where(l > 0, l, 1.0)[:, None]
    k = spring_constants(net)
    t = jnp.maximum(k * (l - net.l0), 0.0) / jnp.where(l > 0, l, 1.0)
    ee = e[:, :, None] * e[:, None, :]
    kb = k[:, None, None] * ee + t[:, None, None] * (jnp.eye(2) - ee)
    n = positions.shape[0]
    blocks = (jax.ops.segment_sum(kb, net.bonds[:, 0], n)
              + jax.ops.segment_sum(kb, net.bonds[:, 1], n))
    tr = jnp.trace(blocks, axis1=1, axis2=2)
    det = jnp.linalg.det(blocks)
    regular = det > 1e-8 * tr**2
    adj = jnp.stack([jnp.stack([blocks[:, 1, 1], -blocks[:, 0, 1]], -1),
                     jnp.stack([-blocks[:, 1, 0], blocks[:, 0, 0]], -1)], -2)
    inv = adj / jnp.where(regular, det, 1.0)[:, None, None]
    # Singular block (one bond, or collinear bonds): invert along its one stiff direction.
    pinv = blocks / jnp.where(tr > 0, tr**2, 1.0)[:, None, None]
    return jnp.where(regular[:, None, None], inv, jnp.where((tr > 0)[:, None, None], pinv, 0.0))


def preconditioner(net: Network, positions, box, settings: CGSettings = CGSettings()):
    """The CG preconditioner ``r -> z`` (arrays ``(n, 2)``) that ``settings`` asks for, made
    at ``positions`` in ``box`` (it only speeds CG up, so it carries no derivative).

    ``"jacobi"``: :func:`block_jacobi`. ``"cholmod"``: one CHOLMOD factorisation of the
    Hessian's tensile part (compressed bonds' negative geometric term dropped: positive
    semidefinite at every state) plus ``1e-8`` times its mean diagonal (`factor.factorise`);
    each application is one pair of triangular solves. At a stress-free state (the design
    study, the propagator's ``eps0 -> 0`` limit) that is the Hessian itself, so CG converges
    in one to three iterations; at a loaded state it is close to it. A batch of right-hand
    sides (``jax.vmap`` over ``r``) shares the one factor.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> apply = preconditioner(net, net.positions, net.box)     # block Jacobi
        >>> (np.asarray(apply(np.array([[1.0, 1.0], [0.0, 1.0]]))) + 0.0).round(6).tolist()
        [[0.0, 0.6], [0.0, 0.6]]
    """
    net, positions, box = jax.lax.stop_gradient((net, positions, box))
    if settings.preconditioner == "jacobi":
        blocks = block_jacobi(net, positions, box)
        return lambda r: jnp.einsum("nij,nj->ni", blocks, r)
    from . import factor

    pc = factor.build(net, positions, box)
    return lambda r: factor.apply(pc, r)


def _pcg(hvp, b, precond, settings: CGSettings):
    """The plain preconditioned CG iteration; returns ``(x, iterations, relative residual)``."""
    dot = lambda a, c: jnp.vdot(a, c)
    b_norm = jnp.sqrt(dot(b, b))
    target = settings.rtol * b_norm

    x0 = jnp.zeros_like(b)
    r0 = b
    z0 = precond(r0)
    init = (x0, r0, z0, z0, dot(r0, z0), jnp.zeros((), jnp.int32))

    def cond(c):
        _, r, _, _, _, k = c
        return (jnp.sqrt(dot(r, r)) > target) & (k < settings.max_iter)

    def body(c):
        x, r, z, p, rz, k = c
        hp = hvp(p)
        php = dot(p, hp)
        alpha = rz / jnp.where(php != 0, php, 1.0)
        x = x + alpha * p
        r = r - alpha * hp
        z = precond(r)
        rz_new = dot(r, z)
        p = z + (rz_new / jnp.where(rz != 0, rz, 1.0)) * p
        return x, r, z, p, rz_new, k + 1

    x, r, _, _, _, k = jax.lax.while_loop(cond, body, init)
    res = jnp.sqrt(dot(r, r)) / jnp.where(b_norm > 0, b_norm, 1.0)
    return x, k, res


def cg_solve(hvp, b, precond, settings: CGSettings = CGSettings()) -> LinearSolve:
    """Preconditioned conjugate gradients for ``H x = b`` with ``H`` symmetric PSD.

    Differentiable: the solve is a ``jax.lax.custom_linear_solve`` (symmetric), so ``x`` has
    exact forward- and reverse-mode derivatives with respect to ``b`` and to everything the
    Hessian-vector product ``hvp`` closes over (bond stiffnesses, positions, box), by the
    implicit function theorem: the backward pass is one more CG solve with the same ``H``,
    never an unrolled loop. ``iterations``, ``residual`` and ``converged`` describe the
    forward solve.

    Args:
        hvp: ``v -> H v`` on arrays shaped like ``b``.
        b: right-hand side, shape ``(n, 2)``.
        precond: ``r -> z`` (:func:`preconditioner`; it only speeds CG up, so it carries no
            derivative).

    Examples:
        >>> import jax.numpy as jnp
        >>> H = jnp.diag(jnp.array([1.0, 2.0, 4.0, 8.0]))
        >>> hvp = lambda v: (H @ v.reshape(-1)).reshape(2, 2)
        >>> r = cg_solve(hvp, jnp.ones((2, 2)), lambda r: r, CGSettings(rtol=1e-12))
        >>> r.x.reshape(-1).round(12).tolist(), int(r.iterations) <= 4
        ([1.0, 0.5, 0.25, 0.125], True)
    """

    def solve(matvec, rhs):
        x, k, res = _pcg(matvec, rhs, precond, settings)
        return x, (k, res)

    x, (k, res) = jax.lax.custom_linear_solve(hvp, b, solve, symmetric=True, has_aux=True)
    return LinearSolve(x=x, iterations=k, residual=res, converged=res <= settings.rtol)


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
        >>> from dnet_jax.energy import bond_strains, strained_box
        >>> ring = toy.ring()       # a ring of 3 along y, one weak
        >>> box = strained_box(ring.box, 0.1)
        >>> near = ring.positions + np.array([[0.0, 1e-4], [0.0, 0.0], [0.0, 0.0]])

        >>> refine = jax.jit(newton_refine, static_argnums=(3,))
        >>> s, rms = refine(ring, near, box, 3)         # three Newton steps
        >>> float(rms) < 1e-12, np.asarray(bond_strains(ring, s, box)).round(12).tolist()
        (True, [0.1, 0.1, 0.1])
    """
    from .energy import real_forces
    from .relax import force_norms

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

        >>> from dnet_jax.energy import real_forces, strained_box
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
    from .energy import real_forces
    from .relax import FireSettings, force_norms, relax_jit

    rms0 = float(force_norms(net, real_forces(net, net.positions, net.box))[0])
    if rms0 <= force_tol:
        return net, {"initial_rms_force": rms0, "pre_relaxed": False}
    res = relax_jit(net, net.box, None, FireSettings(force_tol=EQUILIBRATE_FIRE_TOL,
                                                     max_steps=EQUILIBRATE_FIRE_STEPS))
    s, rms = newton_polish(net, res.positions, net.box)
    net = eqx.tree_at(lambda n: n.positions, net, jnp.mod(s, 1.0))
    return net, {"initial_rms_force": rms0, "pre_relaxed": True, "fire_steps": int(res.steps),
                 "rms_force": float(rms), "pre_relax_converged": bool(float(rms) <= force_tol)}


def affine_force(net: Network, positions=None, eps0=0.0) -> Float[Array, "n 2"]:
    """The node forces per unit strain that an affine strain step puts on a relaxed state
    (``-d/deps grad_u E``), shape ``(n, 2)``: the right-hand side of the strain response.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> (np.asarray(affine_force(net)) + 0.0).round(6).tolist()  # k l0 on each end, inwards
        [[0.0, 1.0], [0.0, -1.0]]
    """
    s_star = net.positions if positions is None else positions
    f = _energy_of(net, s_star, eps0)
    zero_u = jnp.zeros_like(s_star)
    grad_u = jax.grad(f, argnums=0)
    b = -jax.jvp(lambda d: grad_u(zero_u, d), (jnp.zeros(()),), (jnp.ones(()),))[1]
    return jnp.where(net.node_valid[:, None], b, 0.0)


def strain_response(net: Network, positions=None, eps0=0.0,
                    settings: CGSettings = CGSettings()) -> LinearSolve:
    """Non-affine displacement per unit strain ``du/deps``, shape ``(n, 2)`` (real units).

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
    b = affine_force(net, s_star, eps0)
    box = strained_box(net.box, eps0)
    return cg_solve(hvp_fn(net, s_star, box), b, preconditioner(net, s_star, box, settings),
                    settings)


def moduli(net: Network, positions=None, eps0=0.0, settings: CGSettings = CGSettings()) -> Moduli:
    """``dSigma_yy/deps`` of the total stress and of its sacrificial and matrix parts.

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
    sol = strain_response(net, s_star, eps0, settings)

    def sigma(t):
        s, box = _positions(net, s_star, eps0, t * sol.x, t)
        return stress_yy(net, s, box)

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

