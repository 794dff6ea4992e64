"""Implicit gradients against central finite differences (float64).

Each forward value is a relaxed state polished to round-off force (~1e-15) or a CG solve to
1e-10, so a central difference with relative step 1e-5 has truncation error ~1e-10 and
round-off ~1e-11 relative: the issue's 1e-5 bound is met with a wide margin where the
gradient is right, and a missing implicit term (e.g. the non-affine relaxation) is an O(1)
error.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import energy, response
from dnet_jax.response import implicit
from dnet_jax.minimise import fire as relax
from dnet_jax.design import surrogate
from dnet_jax.network import MATRIX, SACRIFICIAL
from dnet_jax.response.propagator import PropagatorSettings, propagator

RTOL = 1e-5


def central_difference(f, x, direction, h):
    return (f(x + h * direction) - f(x - h * direction)) / (2 * h)


@pytest.fixture(scope="module")
def damaged(double_net):
    """The small double network with 10 % of its sacrificial bonds broken (a fixed mask)."""
    rng = np.random.default_rng(3)
    sac = np.flatnonzero(np.asarray(double_net.kind) == SACRIFICIAL)
    cut = rng.choice(sac, size=len(sac) // 10, replace=False)
    intact = np.asarray(double_net.intact).copy()
    intact[cut] = False
    return double_net.with_intact(intact)


@pytest.mark.slow
def test_relaxed_stress_gradient(damaged):
    """d Sigma_yy / d(mu_m, mu_s, eps) at eps = 0.3 with a fixed, partly broken mask."""
    eps0 = 0.3
    start = relax.relax_jit(damaged, energy.strained_box(damaged.box, eps0), None,
                            relax.FireSettings(force_tol=1e-8, max_steps=10**6)).positions

    def sigma(theta):
        net = implicit.with_stiffness(damaged, mu_m=theta[0], mu_s=theta[1])
        s, rms = implicit.relaxed_stress(net, theta[2], start)
        return s[0], rms

    f = jax.jit(sigma)
    theta = jnp.array([0.2, 1.0, eps0])
    value, rms = f(theta)
    assert float(rms) < 1e-12
    grad = jax.jit(jax.grad(lambda t: sigma(t)[0]))(theta)
    for i in range(3):
        fd = central_difference(lambda t: f(t)[0], theta, jnp.eye(3)[i], 1e-5 * theta[i])
        np.testing.assert_allclose(grad[i], fd, rtol=RTOL)
    # the strain derivative is the linear-response modulus at the pre-strained state
    s_star = implicit.equilibrium(damaged, energy.strained_box(damaged.box, eps0), start)[0]
    g = response.moduli(damaged, s_star, eps0)
    np.testing.assert_allclose(grad[2], g.G, rtol=1e-8)


@pytest.mark.slow
def test_forward_mode_agrees(damaged):
    """custom_root gives the same tangent by jvp as by reverse mode."""
    start = relax.relax_jit(damaged, energy.strained_box(damaged.box, 0.1), None,
                            relax.FireSettings(force_tol=1e-8, max_steps=10**6)).positions

    def sigma(mu_m):
        return implicit.relaxed_stress(implicit.with_stiffness(damaged, mu_m=mu_m), 0.1,
                                       start)[0][0]

    _, tangent = jax.jvp(sigma, (0.2,), (1.0,))
    np.testing.assert_allclose(tangent, jax.grad(sigma)(0.2), rtol=1e-8)


@pytest.mark.slow
def test_modulus_gradient(double_net):
    """d G_D / d mu_m and along a random per-bond stiffness field (linear response: CG with a
    custom_linear_solve, no FIRE)."""
    rng = np.random.default_rng(0)
    direction = jnp.asarray(rng.normal(size=double_net.n_bonds))

    def g_d(mu_m, t=0.0):
        net = implicit.with_stiffness(double_net, mu_m=mu_m, field=jnp.exp(t * direction))
        return response.moduli(net).G

    f = jax.jit(g_d)
    grad_mu = jax.grad(g_d)(0.2)
    np.testing.assert_allclose(grad_mu, central_difference(f, 0.2, 1.0, 1e-6), rtol=RTOL)
    grad_t = jax.grad(g_d, argnums=1)(0.2, 0.0)
    fd_t = central_difference(lambda t: f(0.2, t), 0.0, 1.0, 1e-5)
    np.testing.assert_allclose(grad_t, fd_t, rtol=RTOL)
    assert float(grad_mu) > 0  # a stiffer matrix stiffens the double network


@pytest.fixture(scope="module")
def neighbour_setup(double_net):
    return surrogate.neighbour_setup(double_net, PropagatorSettings(n_origins=20, half_width=1))


def test_amplitude_is_the_propagator_at_pm1(double_net, neighbour_setup):
    """The surrogate is exactly the propagator profile's mean at x = +-1 (CG vs sparse LU)."""
    r = propagator(double_net, PropagatorSettings(n_origins=20, half_width=1))
    np.testing.assert_array_equal(r["origins"], neighbour_setup.origins)
    a, ok = surrogate.neighbour_amplitude(double_net, neighbour_setup)
    assert bool(ok)
    p = r["dsigma_sb_profile"]
    np.testing.assert_allclose(a, 0.5 * (p[0] + p[2]), rtol=1e-7)


def test_amplitude_gradient(double_net, neighbour_setup):
    def amp(mu_m):
        net = implicit.with_stiffness(double_net, mu_m=mu_m)
        return surrogate.neighbour_amplitude(net, neighbour_setup)[0]

    f = jax.jit(amp)
    grad = jax.grad(amp)(0.2)
    np.testing.assert_allclose(grad, central_difference(f, 0.2, 1.0, 2e-6), rtol=RTOL)
    assert float(grad) < 0  # a stiffer matrix absorbs more: less stress to the neighbours


def test_matrix_free_limit(double_net, neighbour_setup):
    """With the matrix switched off the double network's propagator is the single sacrificial
    network's, so a tiny mu_m must give nearly the same amplitude (and stay finite)."""
    a_small = surrogate.neighbour_amplitude(implicit.with_stiffness(double_net, mu_m=1e-8),
                                            neighbour_setup)[0]
    alone = double_net.with_intact(double_net.intact & (double_net.kind != MATRIX))
    a_alone = surrogate.neighbour_amplitude(alone, neighbour_setup)[0]
    assert np.isfinite(float(a_small))
    np.testing.assert_allclose(a_small, a_alone, rtol=1e-3)


def test_cholmod_preconditioner_gives_the_same_values_and_gradients(double_net, neighbour_setup):
    """A CHOLMOD factor of the Hessian instead of block Jacobi: the same G_D and its gradient,
    the same amplitude (both solve to rtol 1e-10, so they agree to about that), in far fewer
    CG iterations (at the stress-free state the factor is the Hessian plus a 1e-8 shift)."""
    cg_j = response.CGSettings(rtol=1e-10)
    cg_c = response.CGSettings(rtol=1e-10, preconditioner="cholmod")

    def g_d(mu_m, cg):
        return response.moduli(implicit.with_stiffness(double_net, mu_m=mu_m), settings=cg).G

    (v_j, g_j), (v_c, g_c) = (jax.jit(jax.value_and_grad(lambda m: g_d(m, cg)))(0.2)
                              for cg in (cg_j, cg_c))
    np.testing.assert_allclose(v_c, v_j, rtol=1e-9)
    np.testing.assert_allclose(g_c, g_j, rtol=1e-8)
    a_j, a_c = (surrogate.neighbour_amplitude(double_net, neighbour_setup, cg)[0]
                for cg in (cg_j, cg_c))
    np.testing.assert_allclose(a_c, a_j, rtol=1e-8)
    it = {cg.preconditioner: int(response.strain_response(double_net, settings=cg).iterations)
          for cg in (cg_j, cg_c)}
    assert it["cholmod"] <= 3 < it["jacobi"], it
    with pytest.raises(ValueError, match="preconditioner"):
        response.CGSettings(preconditioner="ilu")


@pytest.mark.slow
def test_amplitude_gradient_with_cholmod(double_net, neighbour_setup):
    """The surrogate's gradient with the CHOLMOD preconditioner (the design study's default)
    against central differences."""
    cg = response.CGSettings(rtol=1e-10, preconditioner="cholmod")

    def amp(mu_m):
        net = implicit.with_stiffness(double_net, mu_m=mu_m)
        return surrogate.neighbour_amplitude(net, neighbour_setup, cg)[0]

    grad = jax.grad(amp)(0.2)
    np.testing.assert_allclose(grad, central_difference(jax.jit(amp), 0.2, 1.0, 2e-6),
                               rtol=RTOL)
