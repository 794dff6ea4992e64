"""Implicit differentiation of relaxed states: gradients without unrolling FIRE.

A relaxed network sits at a root of the force balance

    F(s; theta) = dE/dr (s; theta) = 0,

where ``theta`` is every continuous parameter the energy sees: bond stiffnesses ``mu`` (per bond,
so ``mu_m``, ``mu_s`` or any spatial field), rest lengths and the box, hence the strain ``eps``.
By the implicit function theorem the relaxed positions move with ``theta`` as

    H ds*/dtheta = - dF/dtheta,       H = dF/ds   (the Hessian),

so a derivative of anything computed from the relaxed state costs one linear solve with ``H``
(a CG with Hessian-vector products), whatever FIRE did to get there. :func:`equilibrium` is
``jax.lax.custom_root`` with FIRE (plus Newton polishing to round-off,
``response.newton_refine``) as the forward solver and that CG, itself a
``custom_linear_solve``, as the tangent solver: ``jax.grad``, ``jax.jvp`` and
``jax.vmap`` all work, and the linear-response functions (``response.moduli``,
``bond_removal.removal_propagators``) are differentiable the same way.

Convention: as everywhere in this package (``energy.real_forces``), a tangent of the fractional
positions is a *real* displacement, so downstream quantities must be computed through the
package's bond vectors (``space.transform``); ``jax.grad`` of a plain function of the fractional
array ``s*`` itself would be off by the box.

Zero modes (translations, rattlers) are harmless: the right-hand sides are internal forces or
derivatives of translation-invariant bond quantities, which have no component along them.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ..energy import real_forces, stress_yy
from ..loading import UNIAXIAL
from ..network import MATRIX, SACRIFICIAL, Network
from ..minimise.fire import FireSettings, relax
from .linear import CGSettings, cg_solve, newton_refine, preconditioner


class EquilibriumSettings(eqx.Module):
    """How :func:`equilibrium` finds the root and solves its tangent systems.

    Attributes:
        fire: FIRE settings of the forward relaxation (tight: gradients are only as good as
            the force balance they start from).
        newton_steps: Newton steps after FIRE (each one CG solve), which take the force from
            ``fire.force_tol`` to round-off; a step is kept only if it lowers the rms force.
        cg: CG settings of the Newton steps and of the tangent (gradient) solves.

    Examples:
        >>> s = EquilibriumSettings()
        >>> s.fire.force_tol, s.newton_steps, s.cg.rtol
        (1e-10, 3, 1e-10)
    """

    fire: FireSettings = FireSettings(force_tol=1e-10, max_steps=1_000_000)
    newton_steps: int = eqx.field(static=True, default=3)
    cg: CGSettings = CGSettings(rtol=1e-10)

    def __check_init__(self):
        if not (isinstance(self.newton_steps, int) and self.newton_steps >= 0):
            raise ValueError(f"newton_steps must be an integer >= 0, got {self.newton_steps}")


def equilibrium(net: Network, box, positions=None,
                settings: EquilibriumSettings = EquilibriumSettings()):
    """Relaxed fractional positions ``s*`` of ``net`` in ``box``, differentiable in ``net``'s
    floating-point parameters and in ``box`` by the implicit function theorem.

    Args:
        net: the network (its intact mask is fixed: a derivative at fixed mask).
        box: the box, shape ``(2, 2)``, e.g. ``UNIAXIAL.box(net.box, eps)`` with ``eps`` traced.
        positions: start of the relaxation (default ``net.positions``); carries no derivative.
        settings: forward and tangent solver settings.

    Returns:
        ``(positions, rms_force)``: shape ``(n, 2)`` and the rms force left after polishing
        (check it: a gradient at a state that is not force-balanced is not the gradient of
        anything). Tangents of ``positions`` are real displacements (module docstring).

    Examples:
        Three springs in series around a periodic box 3 high (rest lengths 1, ``mu = k =
        (k_1, 2, 2)``), stretched by 10 %: they carry one tension ``T = 0.3 / (1 / k_1 +
        1)``, so the first stretches by ``x_1 = T / k_1 = 0.3 / (1 + k_1)``: at ``k_1 = 1``,
        ``l_1 = 1.15`` and ``dl_1/dk_1 = -0.3 / (1 + k_1)^2 = -0.075``.

        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.energy import bond_lengths
        >>> from dnet_jax.loading import strained_box
        >>> chain = toy.ring(weak=5.0).with_params(mu=np.array([1.0, 2.0, 2.0]))
        >>> box = strained_box(chain.box, 0.1)

        >>> def first_length(k1):
        ...     net = chain.with_params(mu=chain.mu.at[0].set(k1))
        ...     s, _ = equilibrium(net, box)
        ...     return bond_lengths(net, s, box)[0]
        >>> round(float(first_length(1.0)), 9), round(float(jax.grad(first_length)(1.0)), 9)
        (1.15, -0.075)
    """
    s0 = net.positions if positions is None else positions
    s0 = jax.lax.stop_gradient(s0)
    valid = net.node_valid[:, None]
    frozen_net, frozen_box = jax.lax.stop_gradient((net, box))
    precond = preconditioner(frozen_net, s0, frozen_box, settings.cg)

    def residual(s):
        return jnp.where(valid, -real_forces(net, s, box), 0.0)

    def solve(_, guess):
        r = relax(frozen_net, frozen_box, guess, settings.fire)
        s, rms = newton_refine(frozen_net, r.positions, frozen_box, settings.newton_steps,
                               settings.cg)
        return s, rms

    def tangent_solve(linear, rhs):
        return cg_solve(linear, rhs, precond, settings.cg).x

    return jax.lax.custom_root(residual, s0, solve, tangent_solve, has_aux=True)


def with_stiffness(net: Network, mu_m=None, mu_s=None, field=None) -> Network:
    """``net`` with matrix stiffness ``mu_m``, sacrificial stiffness ``mu_s`` and/or a
    per-bond multiplicative ``field`` (shape ``(b,)``, applied on top): a differentiable
    parametrisation for design studies (``mu_s = 1`` is the stress unit).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> np.asarray(with_stiffness(ring, mu_s=2.0).mu).tolist()    # every bond sacrificial
        [2.0, 2.0, 2.0]
    """
    mu = net.mu
    if mu_m is not None:
        mu = jnp.where(net.kind == MATRIX, mu_m, mu)
    if mu_s is not None:
        mu = jnp.where(net.kind == SACRIFICIAL, mu_s, mu)
    if field is not None:
        mu = mu * field
    return net.with_params(mu=mu)


def relaxed_stress(net: Network, eps, positions=None,
                   settings: EquilibriumSettings = EquilibriumSettings()):
    """``Sigma_yy`` (total, sacrificial, matrix; shape ``(3,)``) of ``net`` relaxed at strain
    ``eps`` with its current intact mask; differentiable in ``eps`` and in ``net``'s
    parameters. Returns ``(sigma, rms_force)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> import jax
        >>> sigma, rms = relaxed_stress(ring, 0.1)   # 3 T l / A = 3 (0.1)(1.1) / 9
        >>> np.asarray(sigma).round(6).tolist(), float(rms) < 1e-10
        ([0.036667, 0.036667, 0.0], True)
        >>> def sigma_of(mu):                        # the total stress at stiffness mu_s
        ...     return relaxed_stress(with_stiffness(ring, mu_s=mu), 0.1)[0][0]
        >>> round(float(jax.grad(sigma_of)(1.0)), 9)  # dSigma/dmu_s = Sigma / mu_s, implicitly
        0.036666667
    """
    box = UNIAXIAL.box(net.box, eps)
    s, rms = equilibrium(net, box, positions, settings)
    return stress_yy(net, s, box), rms
