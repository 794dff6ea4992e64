"""Linear-response moduli: against FIRE finite strains, analytic lattices and zero modes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import energy, response
from dnet_jax.minimise import fire as relax
from dnet_jax.network import MATRIX, SACRIFICIAL, make_network


@pytest.fixture(scope="module")
def double_moduli(double_net):
    return response.moduli_jit(double_net)


def test_modulus_matches_relaxed_finite_strain(double_net, double_moduli):
    """Central difference of FIRE-relaxed stresses at eps = +-1e-4 (force tol 1e-11).

    The O(h^2) nonlinearity and the force residual are both ~1e-7 relative, so 1e-5 is safe.
    """
    m = double_moduli
    assert bool(m.solve.converged)
    st = relax.FireSettings(force_tol=1e-11, max_steps=200_000)
    f = jax.jit(lambda n, b: relax.relax(n, b, settings=st))
    h = 1e-4
    sig = []
    for e in (h, -h):
        box = energy.strained_box(double_net.box, e)
        r = f(double_net, box)
        assert bool(r.converged)
        sig.append(energy.stress_yy(double_net, r.positions, box))
    g_fd = (sig[0] - sig[1]) / (2 * h)
    np.testing.assert_allclose([m.G, m.G_sacrificial, m.G_matrix], g_fd, rtol=1e-5)


def test_shares_add_up_and_are_below_affine(double_net, double_moduli):
    m = double_moduli
    np.testing.assert_allclose(m.G_sacrificial + m.G_matrix, m.G, rtol=1e-13)
    # non-affine relaxation can only lower the modulus below the affine one
    g_aff = jax.grad(lambda e: energy.stress_yy(
        double_net, double_net.positions, energy.strained_box(double_net.box, e))[0])(0.0)
    assert 0 < float(m.G) < float(g_aff)


def test_each_network_alone(double_net, double_moduli):
    s_alone = response.moduli_jit(double_net.only_kind(SACRIFICIAL))
    m_alone = response.moduli_jit(double_net.only_kind(MATRIX))
    assert bool(s_alone.solve.converged) and bool(m_alone.solve.converged)
    assert float(m_alone.G_sacrificial) == 0.0 and float(s_alone.G_matrix) == 0.0
    # load sharing stiffens each part: the double network is stiffer than either alone
    assert float(double_moduli.G) > float(s_alone.G) + float(m_alone.G) * 0.5


def test_lattice_modulus_is_analytic(lattice):
    """Triangular lattice (affine response by symmetry): each of the 3 bond directions adds
    mu/(a A_node) e_y^2 (e_y^2 - e_x^2), so G = sqrt(3)/2 mu/a for unit mu and a."""
    m = response.moduli_jit(lattice)
    area_per_node = np.sqrt(3) / 2
    g = 0.0
    for ex, ey in [(1.0, 0.0), (0.5, np.sqrt(3) / 2), (-0.5, np.sqrt(3) / 2)]:
        g += ey**2 * (ey**2 - ex**2) / area_per_node
    np.testing.assert_allclose(m.G, g, rtol=1e-12)


def test_rattlers_and_isolated_nodes_are_harmless(double_net, double_moduli):
    """Add an isolated node and a dangling bond: G unchanged, solve converged."""
    import numpy as onp
    n = double_net.n_nodes
    pos = onp.concatenate([onp.asarray(double_net.positions), [[0.123, 0.456], [0.5, 0.5]]])
    b0 = onp.asarray(double_net.bonds)
    # node n: isolated; node n+1: joined to node 0 by one (dangling) matrix bond at rest
    d = pos[n + 1] - pos[0]
    d -= onp.round(d)
    l_dangle = float(onp.linalg.norm(d @ onp.asarray(double_net.box).T))
    bonds = onp.concatenate([b0, [[0, n + 1]]])
    net = make_network(pos, double_net.box, bonds,
                       onp.append(onp.asarray(double_net.l0), l_dangle),
                       onp.append(onp.asarray(double_net.mu), 0.2),
                       onp.append(onp.asarray(double_net.lam), 3.0),
                       onp.append(onp.asarray(double_net.kind), MATRIX), dtype=jnp.float64)
    m = response.moduli_jit(net)
    assert bool(m.solve.converged)
    np.testing.assert_allclose(m.G, double_moduli.G, rtol=1e-8)


def test_modulus_report_keys(double_net):
    rep = response.modulus_report(double_net)
    for k in ("G_D", "G_S", "G_M", "G_D/G_S", "G_D/G_M", "G_S_alone", "G_M_alone"):
        assert np.isfinite(rep[k])
    assert all(rep["cg_converged"].values())
    np.testing.assert_allclose(rep["G_D"], rep["G_S"] + rep["G_M"], rtol=1e-12)


def test_newton_polish_reaches_round_off_and_exact_modulus(double_net, double_moduli):
    """A pre-stressed start (rest lengths 2 % off) relaxed by FIRE to 1e-6 then Newton-polished:
    the force drops to round-off and the modulus matches the one from a FIRE-1e-12 state."""
    import equinox as eqx
    net = eqx.tree_at(lambda n: n.l0, double_net, double_net.l0 * (1 + 0.02 * jnp.sin(
        jnp.arange(double_net.n_bonds))))
    loose = relax.relax_jit(net, net.box, None, relax.FireSettings(force_tol=1e-6))
    s, rms = response.newton_polish(net, loose.positions, net.box)
    assert float(rms) < 1e-13
    tight = relax.relax_jit(net, net.box, None, relax.FireSettings(force_tol=1e-12,
                                                                   max_steps=10**6))
    assert bool(tight.converged)
    m_polished = response.moduli_jit(net, s)
    m_tight = response.moduli_jit(net, tight.positions)
    np.testing.assert_allclose(m_polished.G, m_tight.G, rtol=1e-8)
    # pre-stress matters: the modulus differs from the stress-free network's
    assert abs(float(m_polished.G) / float(double_moduli.G) - 1) > 1e-4


def test_hvp_is_minus_derivative_of_real_force(double_net):
    """H v = -dF/dh along a real displacement h v (central differences, O(h^2) ~ 1e-10)."""
    box = energy.strained_box(double_net.box, 0.03)
    s = double_net.positions + 1e-3 * jax.random.normal(jax.random.PRNGKey(2),
                                                        double_net.positions.shape)
    v = jax.random.normal(jax.random.PRNGKey(3), s.shape)
    ds = jnp.linalg.solve(box, v.T).T
    h = 1e-5
    fd = -(energy.real_forces(double_net, s + h * ds, box)
           - energy.real_forces(double_net, s - h * ds, box)) / (2 * h)
    hv = response.hvp_fn(double_net, s, box)(v)
    np.testing.assert_allclose(hv, fd, atol=1e-8 * float(jnp.max(jnp.abs(fd))))


def test_moduli_vmap_over_mu_m_matches_loop(double_net):
    mu_m = jnp.array([0.05, 0.2, 1.0])

    def g(m):
        net = double_net.with_params(mu=jnp.where(double_net.kind == MATRIX, m, double_net.mu))
        mod = response.moduli(net)
        return jnp.stack([mod.G, mod.G_sacrificial, mod.G_matrix])

    batched = jax.jit(jax.vmap(g))(mu_m)
    single = jax.jit(g)
    for i, m in enumerate(mu_m):
        np.testing.assert_allclose(batched[i], single(m), rtol=1e-9)
    # more matrix stiffness: stiffer network, smaller sacrificial share (paper Fig. 4f)
    share = batched[:, 1] / batched[:, 0]
    assert bool(jnp.all(jnp.diff(batched[:, 0]) > 0)) and bool(jnp.all(jnp.diff(share) < 0))


@pytest.mark.slow
def test_subisostatic_matrix_alone_is_floppy():
    """Diluted to z_m = 3.5 < 4 (Maxwell), the matrix alone has zero modulus; in the double
    network the sacrificial part carries nearly all the stiffness (paper Fig. 2c, d)."""
    from dnet_jax import generate
    from conftest import SMALL
    net = generate.build(generate.NetworkSpec(network="double", seed=11, z_m=3.5, **SMALL))[0]
    rep = response.modulus_report(net)
    assert all(rep["cg_converged"].values())
    assert abs(rep["G_M_alone"]) < 1e-9
    assert rep["G_S"] / rep["G_D"] > 0.9
