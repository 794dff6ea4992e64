"""FIRE relaxation: convergence reporting, float32, vmap, no recompilation on a new mask."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import energy
from dnet_jax.minimise import fire as relax
from dnet_jax.network import stack

SETTINGS = relax.FireSettings(force_tol=1e-8, max_steps=50_000)


@pytest.fixture(scope="module")
def relax_fn():
    return jax.jit(lambda net, box, s: relax.relax(net, box, s, SETTINGS))


def test_relax_converges_and_reports(double_net, relax_fn):
    box = energy.strained_box(double_net.box, 1e-2)
    r = relax_fn(double_net, box, double_net.positions)
    assert bool(r.converged) and int(r.steps) > 0
    f = energy.real_forces(double_net, r.positions, box)
    rms = float(jnp.sqrt(jnp.mean(jnp.sum(f**2, -1))))
    assert rms < SETTINGS.force_tol
    # autodiff's and the analytic forces agree to round-off of the bond tensions (~0.1 here,
    # cancelling to ~1e-8 per node): 1e-15 absolute
    np.testing.assert_allclose(rms, r.rms_force, rtol=0, atol=1e-15)
    np.testing.assert_allclose(r.energy, energy.total_energy(double_net, r.positions, box))
    # relaxation lowers the energy below the affine state
    assert float(r.energy) < float(energy.total_energy(double_net, double_net.positions, box))


def test_unreachable_tolerance_is_reported_not_hidden(double_net):
    net32 = double_net.astype(jnp.float32)
    box = energy.strained_box(net32.box, jnp.float32(1e-2))
    st = relax.FireSettings(force_tol=1e-12, max_steps=3000)
    r = jax.jit(lambda n, b: relax.relax(n, b, settings=st))(net32, box)
    assert r.positions.dtype == jnp.float32
    assert not bool(r.converged)
    assert int(r.steps) == 3000
    assert float(r.rms_force) >= 1e-12


def test_float32_stress_close_to_float64(double_net, relax_fn):
    box = energy.strained_box(double_net.box, 1e-2)
    r64 = relax_fn(double_net, box, double_net.positions)
    net32 = double_net.astype(jnp.float32)
    st = relax.FireSettings(force_tol=1e-5, max_steps=50_000)
    box32 = box.astype(jnp.float32)
    r32 = jax.jit(lambda n, b: relax.relax(n, b, settings=st))(net32, box32)
    assert bool(r32.converged)
    s64 = energy.stress_yy(double_net, r64.positions, box)
    s32 = energy.stress_yy(net32, r32.positions, box32)
    # force residual 1e-5 against stress ~1e-2: expect agreement to ~1e-3 relative
    np.testing.assert_allclose(np.asarray(s32, np.float64), s64, rtol=5e-3)


def test_new_mask_does_not_recompile(double_net, relax_fn):
    box = energy.strained_box(double_net.box, 1e-2)
    relax_fn(double_net, box, double_net.positions)
    n0 = relax_fn._cache_size()
    broken = double_net.with_intact(double_net.intact.at[:5].set(False))
    r = relax_fn(broken, box, double_net.positions)
    assert relax_fn._cache_size() == n0
    assert bool(r.converged)


def test_vmap_over_parameters_matches_loop(double_net):
    box = energy.strained_box(double_net.box, 1e-2)
    mu_m = jnp.array([0.05, 0.2, 1.0])
    kind = double_net.kind

    def run(m):
        net = double_net.with_params(mu=jnp.where(kind == 1, m, double_net.mu))
        r = relax.relax(net, box, settings=SETTINGS)
        return r.positions, r.steps, energy.stress_yy(net, r.positions, box)

    batched = jax.jit(jax.vmap(run))(mu_m)
    single = jax.jit(run)
    for i, m in enumerate(mu_m):
        p, steps, sig = single(m)
        assert int(steps) == int(batched[1][i])
        np.testing.assert_allclose(batched[2][i], sig, rtol=1e-12, atol=1e-15)


def test_vmap_over_padded_networks_matches_loop(double_net, sacrificial_net):
    nets = [double_net, sacrificial_net]
    st = stack(nets)
    eps = 1e-2

    def run(net):
        box = energy.strained_box(net.box, eps)
        r = relax.relax(net, box, settings=SETTINGS)
        return r.converged, energy.stress_yy(net, r.positions, box)

    conv, sig = jax.jit(jax.vmap(run))(st)
    assert bool(jnp.all(conv))
    for i, net in enumerate(nets):
        _, s = jax.jit(run)(net)
        np.testing.assert_allclose(sig[i], s, rtol=1e-6, atol=1e-12)


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="force_tol"):
        relax.FireSettings(force_tol=-1.0)
    with pytest.raises(ValueError, match="max_steps"):
        relax.FireSettings(max_steps=0)


def test_stiff_matrix_at_large_strain_needs_the_stable_time_step(double_net):
    """mu_m = 1 at eps = 1: the default dt_max = 0.4 is past the Verlet limit of the stiffest
    modes, and FIRE oscillates (about 2e4 steps here); the stability mass caps the step and
    it converges in a few hundred. Default networks (mu_m = 0.2) keep mass 1."""
    from dnet_jax.response import implicit

    stiff = implicit.with_stiffness(double_net, mu_m=1.0)
    box = energy.strained_box(stiff.box, 1.0)
    fast = relax.relax_jit(stiff, box, None, relax.FireSettings(force_tol=1e-8, max_steps=5000))
    slow = relax.relax_jit(stiff, box, None, relax.FireSettings(force_tol=1e-8, max_steps=5000,
                                                                stable_dt=False))
    assert bool(fast.converged) and int(fast.steps) < 1000
    assert not bool(slow.converged)
    assert float(relax.stability_mass(stiff, stiff.positions, box, 0.4)) > 1.5
    for eps in (0.0, 2.0):
        m = relax.stability_mass(double_net, double_net.positions,
                                 energy.strained_box(double_net.box, eps), 0.4)
        assert float(m) == 1.0
