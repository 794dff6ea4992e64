"""The design study's building blocks: features, the parametrisation and the optimiser."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import design
from dnet_jax.design import surrogate
from dnet_jax.network import MATRIX, SACRIFICIAL
from dnet_jax.response.propagator import PropagatorSettings


@pytest.fixture(scope="module")
def setup(double_net):
    return surrogate.neighbour_setup(double_net, PropagatorSettings(n_origins=20, half_width=1))


def test_features_and_uniform_design(double_net):
    phi = np.asarray(design.matrix_features(double_net))
    kind = np.asarray(double_net.kind)
    assert phi.shape == (double_net.n_bonds, 2)
    assert np.all(phi[kind == SACRIFICIAL] == 0)
    m = kind == MATRIX
    assert set(np.unique(phi[m, 0])) <= {0.0, 1.0} and 0 < phi[m, 0].mean() < 1
    np.testing.assert_allclose(phi[m, 1].mean(), 0.0, atol=1e-12)
    assert np.all(phi[m, 1] > -1)
    # the uniform design at the generated mu_m is the generated network
    same = design.Design.uniform(0.2).apply(double_net)
    np.testing.assert_allclose(same.mu, double_net.mu, rtol=1e-14)
    w = design.Design(jnp.log(0.2), jnp.array([0.5, 0.0])).apply(double_net)
    ratio = np.asarray(w.mu / double_net.mu)
    np.testing.assert_allclose(ratio[m & (phi[:, 0] == 1)], np.exp(0.5), rtol=1e-14)
    np.testing.assert_allclose(ratio[~m | (phi[:, 0] == 0)], 1.0, rtol=1e-14)


@pytest.mark.slow
def test_uniform_optimum_is_the_inverse_of_the_front(double_net, setup):
    """With only mu_m free the front is one curve, so the constrained optimum is the mu_m at
    which A equals the bound; Adam must find it (to 3 %) from mu_m = 0.2. (A stiff penalty:
    the default one balances the gain against the bound a few per cent off it.)"""
    target = design.Design.uniform(0.3)
    bound = float(design.objectives(target.apply(double_net), setup).amplitude)
    d, ob, hist = design.optimise(double_net, setup, bound,
                                  settings=design.DesignSettings(steps=60, field=False,
                                                                 penalty=500.0))
    assert bool(ob.converged)
    np.testing.assert_allclose(float(jnp.exp(d.log_mu_m)), 0.3, rtol=0.03)
    np.testing.assert_allclose(float(ob.amplitude), bound, rtol=0.03)
    assert np.all(np.asarray(d.weights) == 0)
    with pytest.raises(ValueError, match="amplitude_max"):
        design.optimise(double_net, setup, -1.0)


@pytest.mark.slow  # the implicit gradients it composes are checked in test_implicit.py
def test_objective_gradients(double_net, setup):
    """The stiffness gain G_D/G_M_alone and the share G_S/G_D against central differences in
    the level and in a feature weight; both fall as the matrix stiffens."""
    def objs(log_mu, w):
        ob = design.objectives(design.Design(log_mu, jnp.array([w, 0.0])).apply(double_net),
                               setup)
        return jnp.stack([ob.gain, ob.share])

    jac = jax.jit(jax.jacrev(objs, argnums=(0, 1)))(jnp.log(0.2), 0.0)
    f = jax.jit(objs)
    h = 1e-5
    fd_level = (f(jnp.log(0.2) + h, 0.0) - f(jnp.log(0.2) - h, 0.0)) / (2 * h)
    fd_w = (f(jnp.log(0.2), h) - f(jnp.log(0.2), -h)) / (2 * h)
    np.testing.assert_allclose(jac[0], fd_level, rtol=1e-5)
    np.testing.assert_allclose(jac[1], fd_w, rtol=1e-5)
    assert np.all(np.asarray(jac[0]) < 0)
    ob = design.objectives(double_net, setup)
    np.testing.assert_allclose(ob.gain, ob.G_D / ob.G_M_alone, rtol=1e-14)
    assert 1.0 < float(ob.gain) < 10.0
