"""Linear solves with the Hessian of the network energy, never formed: Hessian-vector products
(``jax.jvp`` of ``jax.grad``, real coordinates: jax-md's transform convention, in which a
tangent of the fractional positions is a real displacement) and preconditioned conjugate
gradients, with a 2x2 block-Jacobi preconditioner (the diagonal blocks of the Hessian, on every
device) or a CHOLMOD factor of the Hessian's tensile part (CPU, float64; `dnet_jax.linalg.factor`).
`dnet_jax.response` builds the moduli on these; the implicit gradients and the propagator use
them too. Zero modes (translations, rattlers, floppy parts) are harmless where the right-hand
side has no component along them: CG stays in the range of ``H``, and isolated nodes get a zero
preconditioner block.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..energy import bond_vectors, spring_constants, total_energy
from ..network import Network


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


class CGRun(eqx.Module):
    """What one run of :func:`pcg` ends with: the iterate ``x``, the last search direction
    ``direction`` (on negative curvature: the direction found, along which the energy falls
    fastest to second order), the ``iterations`` taken, whether it met ``negative`` curvature,
    whether it ``converged`` (``|r| <= rtol |b|``) and the relative ``residual`` ``|r| / |b|``.
    """

    x: Float[Array, "n 2"]
    direction: Float[Array, "n 2"]
    iterations: Int[Array, ""]
    negative: Bool[Array, ""]
    converged: Bool[Array, ""]
    residual: Float[Array, ""]


class _CGState(eqx.Module):
    """The carry of `pcg`: iterate, residual, search direction, ``r.z``, iterations, and
    whether negative curvature was met or the residual reached its target."""

    x: Array
    r: Array
    p: Array
    rz: Array
    k: Array
    negative: Array
    converged: Array


def pcg(hvp, b, precond, rtol, max_iter: int) -> CGRun:
    """Preconditioned conjugate gradients on ``H x = b``, stopping at ``|r| <= rtol |b|``,
    after ``max_iter`` iterations, or at negative curvature (``p.Hp <= 0``: an unstable state,
    or a singular ``H`` with ``b`` along a zero mode); then ``x`` is the last iterate before
    it, a descent direction of the quadratic model (or zero), and ``direction`` the one found.

    The one CG iteration of the package: `cg_solve` (the moduli, the implicit gradients) and
    the Newton relaxation (`dnet_jax.minimise.newton`) both run it. ``rtol`` may be traced.

    Examples:
        >>> import jax.numpy as jnp
        >>> H = jnp.diag(jnp.array([1.0, 2.0, 4.0, 8.0]))
        >>> hvp = lambda v: (H @ v.reshape(-1)).reshape(2, 2)
        >>> run = pcg(hvp, jnp.ones((2, 2)), lambda r: r, 1e-12, 10)
        >>> run.x.reshape(-1).round(12).tolist(), bool(run.converged), bool(run.negative)
        ([1.0, 0.5, 0.25, 0.125], True, False)
        >>> H = jnp.diag(jnp.array([1.0, 2.0, -4.0, 8.0]))        # one unstable direction
        >>> bool(pcg(hvp, jnp.ones((2, 2)), lambda r: r, 1e-12, 10).negative)
        True
    """
    dot = jnp.vdot
    b_norm = jnp.sqrt(dot(b, b))
    target = rtol * b_norm
    z0 = precond(b)
    init = _CGState(jnp.zeros_like(b), b, z0, dot(b, z0), jnp.zeros((), jnp.int32),
                    jnp.zeros((), bool), b_norm <= target)

    def cond(c):
        return ~c.negative & ~c.converged & (c.k < max_iter)

    def body(c):
        x, r, p, rz, k = c.x, c.r, c.p, c.rz, c.k
        hp = hvp(p)
        php = dot(p, hp)
        neg = php <= 0.0
        alpha = rz / jnp.where(neg, 1.0, php)
        x_new, r_new = x + alpha * p, r - alpha * hp
        z = precond(r_new)
        rz_new = dot(r_new, z)
        p_new = z + rz_new / jnp.where(rz != 0, rz, 1.0) * p
        conv = jnp.sqrt(dot(r_new, r_new)) <= target
        keep = lambda old, new: jnp.where(neg, old, new)
        return _CGState(keep(x, x_new), keep(r, r_new), keep(p, p_new), keep(rz, rz_new), k + 1,
                        neg, ~neg & conv)

    c = jax.lax.while_loop(cond, body, init)
    x, r, p, k, neg, conv = c.x, c.r, c.p, c.k, c.negative, c.converged
    res = jnp.sqrt(dot(r, r)) / jnp.where(b_norm > 0, b_norm, 1.0)
    return CGRun(x=x, direction=p, iterations=k, negative=neg, converged=conv, residual=res)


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
        run = pcg(matvec, rhs, precond, settings.rtol, settings.max_iter)
        return run.x, (run.iterations, run.residual)

    x, (k, res) = jax.lax.custom_linear_solve(hvp, b, solve, symmetric=True, has_aux=True)
    return LinearSolve(x=x, iterations=k, residual=res, converged=res <= settings.rtol)


def projector(net: Network):
    """``u -> u`` with zeros on padding nodes and no net translation (a zero mode of every
    periodic network), for arrays of shape ``(n, 2)``."""
    valid = net.node_valid[:, None]
    n_valid = jnp.maximum(jnp.sum(net.node_valid), 1)

    def project(u):
        u = jnp.where(valid, u, 0.0)
        return jnp.where(valid, u - jnp.sum(u, 0) / n_valid, 0.0)

    return project


def hessian_fn(net: Network, positions, box):
    """``v -> H v`` at ``positions``, linearised once for the repeated products of a CG."""
    return jax.linearize(jax.grad(lambda y: total_energy(net, y, box)), positions)[1]


def factor_solve(net: Network, positions, box, b, factor, rtol: float = 1e-10,
                 max_iter: int = 200):
    """``K x = b`` with the exact Hessian at ``positions`` by CG preconditioned with a sparse
    ``factor`` (`factor.Preconditioner`), at most ``max_iter`` iterations.

    ``b`` and ``x`` have shape ``(n, 2)`` (forces and real displacements); the net translation
    is projected out of both. Returns ``(x, iterations, converged)``; negative curvature
    (an unstable state, where the linear response is not defined) reports ``converged =
    False``.

    Examples:
        The linear response of the ring at rest to a unit pull on its middle bond, with the
        exact Hessian and the factor as preconditioner: that bond stretches by 2/3 (in series
        with the other two).

        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.linalg import factor as fct
        >>> ring = toy.ring()       # a ring of 3 along y, at rest, k = 1

        >>> @jax.jit
        ... def response(b):
        ...     pc = fct.build(ring, ring.positions, ring.box)
        ...     return factor_solve(ring, ring.positions, ring.box, b, pc)
        >>> x, iterations, ok = response(np.array([[0.0, 0.0], [0.0, -1.0], [0.0, 1.0]]))
        >>> round(float(x[2, 1] - x[1, 1]), 6), bool(ok)
        (0.666667, True)
    """
    from . import factor as fct

    project = projector(net)
    hvp = hessian_fn(net, positions, box)
    run = pcg(lambda v: project(hvp(v)), project(b), lambda r: project(fct.apply(factor, r)),
              rtol, max_iter)
    return run.x, run.iterations, run.converged & ~run.negative
