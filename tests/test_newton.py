"""The sparse tangent stiffness and the Newton minimiser.

Tolerances: the tangent is assembled from the same bond vectors as the energy, so it equals
``jax.hessian`` to round-off (1e-12 relative to the largest entry). Newton and FIRE are each
converged to an rms force of 1e-10 or below; the difference of two such equilibria of the same
basin is of order force / smallest stiffness, observed 1e-9 in positions, hence the 1e-7 bound
on bond strains.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import breaking, energy
from dnet_jax.minimise import newton
from dnet_jax.minimise import fire as relax
from dnet_jax.linalg import tangent
from dnet_jax.network import make_network

TIGHT_FIRE = relax.FireSettings(force_tol=1e-10, max_steps=1_000_000)
newton_jit = jax.jit(newton.relax, static_argnums=3)
fire_jit = jax.jit(relax.relax, static_argnums=3)


@pytest.fixture(scope="module")
def loaded(double_net):
    """The small double network relaxed at eps = 0.3 and kicked off equilibrium, so that some
    bonds are compressed (negative geometric stiffness)."""
    box = energy.strained_box(double_net.box, 0.3)
    r = fire_jit(double_net, box, None, TIGHT_FIRE)
    kick = jax.random.normal(jax.random.PRNGKey(0), r.positions.shape)
    # 2e-3 makes the exact tangent indefinite; 5e-4 stays in the basin of the equilibrium
    # (from 2e-3 Newton and FIRE's damped dynamics reach two different minima, both valid)
    return box, r.positions, r.positions + 2e-3 * kick, r.positions + 5e-4 * kick


def test_tangent_equals_hessian(double_net, loaded):
    box, relaxed, _, _ = loaded
    # kicked by 4e-3: some bonds compressed enough that the exact tangent is indefinite
    # (lowest eigenvalue -0.087 here; the 2e-3 kick's realisation is not, in the stored
    # network's Morton numbering)
    s = relaxed + 4e-3 * jax.random.normal(jax.random.PRNGKey(0), relaxed.shape)
    net = double_net.with_intact(double_net.intact.at[:5].set(False))  # broken bonds too
    n2 = 2 * net.n_nodes
    h = jax.hessian(lambda x: energy.total_energy(net, x, box))(s).reshape(n2, n2)
    rows, cols = tangent.coo_pattern(net)
    k = tangent.dense(rows, cols, tangent.tangent_values(net, s, box), n2)
    assert float(jnp.max(jnp.abs(k - h))) < 1e-12 * float(jnp.max(jnp.abs(h)))
    # the Hessian-vector product of the package (jax-md transform convention) agrees too
    v = jax.random.normal(jax.random.PRNGKey(1), s.shape)
    hv = jax.jvp(jax.grad(lambda x: energy.total_energy(net, x, box)), (s,), (v,))[1]
    np.testing.assert_allclose(k @ v.reshape(-1), hv.reshape(-1), atol=1e-12)
    # the tensile part is positive semidefinite while the exact tangent here is not
    kp = tangent.dense(rows, cols, tangent.tangent_values(net, s, box, psd=True), n2)
    assert float(jnp.linalg.eigvalsh(kp)[0]) > -1e-12
    assert float(jnp.linalg.eigvalsh(k)[0]) < -1e-6
    # the pattern does not depend on the mask: a broken bond only zeroes its values
    r2, c2 = tangent.coo_pattern(double_net)
    assert bool(jnp.all(r2 == rows)) and bool(jnp.all(c2 == cols))


warm_jit = jax.jit(newton.relax_warm, static_argnums=4)


@pytest.mark.parametrize("exact", [pytest.param(True, marks=pytest.mark.slow),
                                   pytest.param(False, marks=pytest.mark.slow)])
def test_newton_matches_fire(double_net, loaded, exact):
    """From a strain step off an equilibrium (with the exact or the tensile factor of that
    equilibrium) and from a random kick (factorising the tensile part at the start)."""
    box, s_eq, _, s_kicked = loaded
    box1 = energy.strained_box(double_net.box, 0.301)
    settings = newton.NewtonSettings(force_tol=1e-10, compression=1.0 if exact else 0.0)
    factor = jax.jit(settings.prepare)(double_net, s_eq, box)
    for start, b in ((s_eq, box1), (s_kicked, box)):
        rn = warm_jit(double_net, b, start, factor if b is box1 else None, settings)[0]
        rf = fire_jit(double_net, b, start, TIGHT_FIRE)
        assert bool(rn.converged) and not bool(rn.fallback)
        assert int(rn.steps) <= 8  # a few Newton iterations on a stable state
        assert int(rn.factorizations) <= 3
        diff = energy.bond_strains(double_net, rn.positions, b) - energy.bond_strains(
            double_net, rf.positions, b)
        assert float(jnp.max(jnp.abs(jnp.where(double_net.active, diff, 0.0)))) < 1e-7
        assert abs(float(rn.energy - rf.energy)) < 1e-9 * float(rf.energy)


def test_newton_after_a_break_and_zero_modes(double_net, loaded):
    """Removing the most strained bond, and isolating a node entirely (a zero mode with no
    force on it), still converge to FIRE's equilibrium; the translation stays fixed."""
    box, s_eq, _, _ = loaded
    q = breaking.load_ratio(double_net, s_eq, box)
    i = int(jnp.argmax(q))
    node = int(double_net.bonds[0, 0])
    cut = (double_net.bonds[:, 0] == node) | (double_net.bonds[:, 1] == node)
    net = double_net.with_intact(double_net.intact.at[i].set(False) & ~cut)
    rn = newton_jit(net, box, s_eq, newton.NewtonSettings(force_tol=1e-10))
    rf = fire_jit(net, box, s_eq, TIGHT_FIRE)
    assert bool(rn.converged)
    assert abs(float(rn.energy - rf.energy)) < 1e-9 * float(rf.energy)
    # the isolated node did not move
    np.testing.assert_allclose(rn.positions[node], s_eq[node], atol=1e-9)


def snap_through():
    """Two collinear springs pinned by a stiff triangle, compressed into an unstable straight
    state: the middle node must buckle sideways. A von Mises truss in a periodic box."""
    # nodes: 0 and 2 are held in place by stiff bonds to a rigid frame (3, 4, 5); 1 sits
    # exactly between them on a line of springs compressed by 20 %.
    pos = np.array([[0.30, 0.50], [0.50, 0.50], [0.70, 0.50],
                    [0.30, 0.30], [0.50, 0.25], [0.70, 0.30]])
    box = np.eye(2) * 4.0
    bonds = np.array([[0, 1], [1, 2], [0, 3], [2, 5], [3, 4], [4, 5], [0, 4], [2, 4], [3, 5]])
    d = (pos[bonds[:, 1]] - pos[bonds[:, 0]]) @ box.T
    l = np.linalg.norm(d, axis=1)
    l0 = l.copy()
    l0[:2] = l[:2] / 0.8  # the two middle springs are 20 % compressed
    mu = np.array([1.0, 1.0] + [50.0] * 7)
    return make_network(pos, box, bonds, l0, mu, 10.0, 0, dtype=jnp.float64)


def test_fallback_on_a_snap_through():
    """Straight is a saddle (negative curvature sideways, zero force): Newton must find the
    negative curvature, step off, report it and reach the buckled minimum (as FIRE does from a
    nudged start); CHOLMOD is never asked to factorise the indefinite tangent there."""
    net = snap_through()
    s = net.positions.at[1, 1].add(1e-9)  # an infinitesimal nudge off the saddle
    box = net.box
    settings = newton.NewtonSettings(force_tol=1e-10, compression=0.0)
    rn = newton_jit(net, box, s, settings)
    rf = fire_jit(net, box, s, TIGHT_FIRE)
    assert bool(rn.converged)
    assert int(rn.indefinite) >= 1
    e_straight = float(energy.total_energy(net, s, box))
    assert float(rn.energy) < e_straight - 1e-3  # it left the saddle
    assert abs(float(rn.energy - rf.energy)) < 1e-9
    # without the fallback and with one iteration it reports non-convergence, never NaN
    short = newton.NewtonSettings(force_tol=1e-10, max_iter=1, fallback=False)
    r1 = newton_jit(net, box, s, short)
    assert not bool(r1.converged) and bool(r1.fallback) and bool(jnp.isfinite(r1.energy))
    # with the fallback, FIRE finishes it
    r2 = newton_jit(net, box, s, newton.NewtonSettings(force_tol=1e-10, max_iter=1))
    assert bool(r2.converged) and bool(r2.fallback)


def test_settings_errors():
    with pytest.raises(ValueError, match="cg_rtol"):
        newton.NewtonSettings(cg_rtol=2.0)
    with pytest.raises(ValueError, match="max_displacement"):
        newton.NewtonSettings(max_displacement=0.0)
    net = snap_through().astype(jnp.float32)
    with pytest.raises(ValueError, match="float64"):
        newton.relax(net, net.box)


def test_woodbury_columns_remove_broken_bonds_from_the_factor(double_net, loaded):
    """The factor taken before three bonds broke, corrected by their Woodbury columns, inverts
    the tangent without them (same shift) to round-off; bonds beyond the free columns are
    reported as an overflow and leave the preconditioner as it was."""
    from dnet_jax.linalg import factor

    box, s_eq, _, _ = loaded
    q = breaking.load_ratio(double_net, s_eq, box)
    cut = jnp.argsort(-q)[:3]
    broken = double_net.with_intact(double_net.intact.at[cut].set(False))

    @jax.jit
    def corrected(net, broken, r):
        pc = factor.build(net, s_eq, box, 1e-6, 1.0, rank=8)
        pc, solves, overflow = factor.remove_broken(pc, broken, box)
        small = factor.remove_broken(factor.build(net, s_eq, box, 1e-6, 1.0, rank=4),
                                     broken, box)
        return factor.apply(pc, r), pc.used, solves, overflow, small[0].used, small[2]

    n = double_net.n_nodes
    r = jax.random.normal(jax.random.PRNGKey(1), (n, 2))
    x, used, solves, overflow, used_small, overflow_small = corrected(double_net, broken, r)
    assert (int(used), int(solves), bool(overflow)) == (6, 6, False)
    assert (int(used_small), bool(overflow_small)) == (0, True)
    valid = jnp.repeat(double_net.node_valid, 2)
    scale = float(jnp.sum(jnp.where(valid, tangent.diagonal(double_net, s_eq, box, psd=True),
                                    0.0)) / jnp.sum(valid))
    k = tangent.dense(*tangent.coo_pattern(broken),
                      tangent.tangent_values(broken, s_eq, box, shift=1e-6 * scale), 2 * n)
    want = jnp.linalg.solve(k, r.reshape(-1))
    # the shifted matrix has condition number ~1e6 / shift: agreement to 1e-8 relative is
    # what a factor-plus-Woodbury solve in float64 gives there
    np.testing.assert_allclose(np.asarray(x).reshape(-1), np.asarray(want),
                               rtol=0, atol=1e-8 * float(jnp.max(jnp.abs(want))))
