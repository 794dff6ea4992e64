"""Linear response to removing a bond, and the stress propagator scene."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import energy
from dnet_jax.response import bond_removal
from dnet_jax.minimise import fire as relax
from dnet_jax.response.propagator import (PropagatorSettings, origin_candidates, prestrained_state,
                                 propagator)


@pytest.fixture(scope="module")
def prestrained(double_net):
    s, box = prestrained_state(double_net, 1e-3)
    return s, box


def test_removal_response_balances_forces_and_matches_fire(double_net, prestrained):
    """After removing a tensed sacrificial bond: H' du = F' to the CG tolerance, so the
    linearised force vanishes; the changes of tension and Kirkwood term agree with a FIRE
    relaxation of the network without the bond to O(eps0) relative (the response is linear in
    the removed tension, which is O(eps0); tolerance 3 eps0)."""
    net = double_net
    s, box = prestrained
    cand = origin_candidates(net, s, box)
    b0 = int(cand[0])
    lin = jax.jit(bond_removal.removal_response)(net, s, box, b0)
    assert bool(lin.solve.converged) and float(lin.tension0) > 0
    removed = net.with_intact(net.intact.at[b0].set(False))
    # linearised force balance: F'(s + t du) = O(t^2)
    f = lambda t: energy.real_forces(removed, s + t * lin.du, box)
    df = jax.jvp(f, (0.0,), (1.0,))[1]
    valid = removed.node_valid[:, None]
    f0 = jnp.where(valid, f(0.0), 0.0)
    assert float(jnp.max(jnp.abs(jnp.where(valid, f0 + df, 0.0)))) < 1e-8 * float(
        jnp.max(jnp.abs(f0)))
    r = relax.relax_jit(removed, box, s, relax.FireSettings(force_tol=1e-13, max_steps=10**6))
    assert bool(r.converged)
    dt = energy.bond_tensions(removed, r.positions, box) - energy.bond_tensions(net, s, box)
    dc = (energy.bond_stress_contributions(removed, r.positions, box)[:, 1, 1]
          - energy.bond_stress_contributions(net, s, box)[:, 1, 1])
    others = np.ones(net.n_bonds, bool)
    others[b0] = False
    scale_t = float(jnp.max(jnp.abs(dt[others])))
    assert float(jnp.max(jnp.abs((dt - lin.d_tension)[others]))) < 3e-3 * scale_t
    scale_c = float(jnp.max(jnp.abs(dc[others])))
    assert float(jnp.max(jnp.abs((dc - lin.d_sigma_yy)[others]))) < 3e-3 * scale_c
    # the removed bond loses all its tension
    assert float(lin.d_tension[b0]) == pytest.approx(-float(lin.tension0))


def test_origins_are_tensed_y_aligned_sacrificial_bonds(double_net, prestrained):
    s, box = prestrained
    cand = origin_candidates(double_net, s, box, max_angle=20.0)
    d = np.asarray(energy.bond_vectors(double_net, s, box))[cand]
    assert cand.size > 5
    assert np.all(np.abs(d[:, 1]) / np.linalg.norm(d, axis=1) >= np.cos(np.deg2rad(20)) - 1e-12)
    assert np.all(np.asarray(double_net.kind)[cand] == 0)
    assert np.all(np.asarray(energy.bond_tensions(double_net, s, box))[cand] > 0)


def test_propagator_linear_equals_nonlinear_at_small_prestrain(double_net):
    """The scene's maps from linear response and from deleting the bonds and relaxing with
    FIRE agree at eps0 = 1e-3 (to O(eps0) of the map's scale), and the nearest sacrificial
    neighbours along y are loaded (positive) by the removal."""
    warnings.simplefilter("ignore", RuntimeWarning)  # empty squares average to NaN
    kw = dict(n_origins=6, eps0=1e-3, half_width=3)
    lin = propagator(double_net, PropagatorSettings(**kw))
    non = propagator(double_net, PropagatorSettings(nonlinear=True, **kw))
    assert lin["converged"] and non["converged"] and lin["n_origins"] == 6
    np.testing.assert_array_equal(lin["origins"], non["origins"])
    for name in ("dsigma_sb", "dsigma_yy"):
        a, b = lin[name], non[name]
        ok = ~np.isnan(a)
        np.testing.assert_array_equal(ok, ~np.isnan(b))
        assert np.max(np.abs(a[ok] - b[ok])) < 3e-3 * np.max(np.abs(a[ok]))
    assert lin["x"].tolist() == [-3, -2, -1, 0, 1, 2, 3]
    np.testing.assert_array_equal(lin["dsigma_sb_profile"], lin["dsigma_sb"][3])
    with pytest.raises(ValueError, match="eps0"):
        PropagatorSettings(eps0=0.5)


def test_direct_and_cg_propagators_agree(double_net):
    """The Sherman-Morrison propagators per unit origin tension from the sparse LU and from the
    vmapped CG agree to the CG tolerance, and the scene gives the same maps with either."""
    warnings.simplefilter("ignore", RuntimeWarning)
    from dnet_jax.response.propagator import linear_prestrain
    s, box = linear_prestrain(double_net, 1e-3)
    origins = origin_candidates(double_net, s, box)[:4]
    direct = bond_removal.removal_propagators_direct(double_net, origins)
    cg, sol = jax.jit(bond_removal.removal_propagators)(double_net, jnp.asarray(origins))
    assert bool(jnp.all(sol.converged))
    np.testing.assert_allclose(np.asarray(cg), direct, atol=1e-7 * np.abs(direct).max())
    kw = dict(n_origins=4, half_width=2)
    a = propagator(double_net, PropagatorSettings(solver="direct", **kw))
    b = propagator(double_net, PropagatorSettings(solver="cg", **kw))
    np.testing.assert_allclose(a["dsigma_sb"], b["dsigma_sb"], atol=1e-7, equal_nan=True)
    with pytest.raises(ValueError, match="solver"):
        PropagatorSettings(solver="lu")


def test_propagator_plots(double_net):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnet_jax import plot
    warnings.simplefilter("ignore", RuntimeWarning)
    r = propagator(double_net, PropagatorSettings(n_origins=4, half_width=2))
    ax = plot.propagator_map(r["x"], r["dsigma_sb"])
    assert ax.images and ax.images[0].get_array().shape == (5, 5)
    ax = plot.propagator_profile(r["x"], r["dsigma_sb_profile"], r["dsigma_sb_profile_sem"],
                                 label="M = 3")
    assert len(ax.lines) >= 1
    plt.close("all")


def test_decay_exponent_recovers_a_power_law():
    """An exact |x|^-2 profile (with a sign flip beyond |x| = 5 that the fit must skip) gives
    p = 2; the folded profile averages +x and -x."""
    from dnet_jax import analysis
    from dnet_jax.response import propagator

    x = np.arange(-6, 7, dtype=float)
    v = np.where(x == 0, 1.0, 0.3 * np.abs(np.where(x == 0, 1, x)) ** -2.0)
    v[np.abs(x) == 6] = -0.01
    fit = analysis.decay_exponent(x, v, np.full_like(v, 1e-4))
    assert fit["x"] == [1.0, 2.0, 3.0, 4.0, 5.0]
    np.testing.assert_allclose([fit["p"], fit["a"]], [2.0, 0.3], rtol=1e-10)
    r, folded, _ = propagator.folded_profile(x, v + 0.01 * x)  # odd part cancels
    np.testing.assert_allclose(folded[:5], 0.3 * r[:5] ** -2.0, rtol=1e-12)


def test_paired_origins(double_net):
    """Reusing origins across mu_m: the same bonds, and a stiffer matrix takes more load."""
    from dnet_jax.response import implicit

    st = PropagatorSettings(n_origins=15, half_width=2)
    base = propagator(double_net, st)
    stiff = propagator(implicit.with_stiffness(double_net, mu_m=1.0), st, origins=base["origins"])
    np.testing.assert_array_equal(base["origins"], stiff["origins"])
    assert stiff["dsigma_sb_profile"][1] < base["dsigma_sb_profile"][1]
    assert stiff["dsigma_sb_profile"][3] < base["dsigma_sb_profile"][3]


def test_decay_and_ratio_plots():
    import matplotlib

    matplotlib.use("Agg")
    from dnet_jax import plot

    x = np.arange(-3, 4, dtype=float)
    ax = plot.propagator_decay(x, 0.2 / np.maximum(np.abs(x), 1) ** 2, np.full(7, 1e-3),
                               label="test")
    assert ax.get_xscale() == "log" and len(ax.lines) >= 1
    ax = plot.modulus_ratio([2, 3, 4], [0.8, 0.7, 0.6], [0.01, 0.01, 0.01])
    assert ax.get_ylabel() == "$G_S / G_D$"


def test_vanishing_matrix_gives_back_the_single_network(double_net, sacrificial_net):
    """The paper: "the propagator of a single sacrificial network is recovered for M = 0 or
    mu_m = 0". The stored double network's sacrificial bonds are the single sacrificial network
    of its seed, bond for bond, so the same origins can be removed in both: as mu_m -> 0 the
    double network's map and modulus go to the single network's, linearly in mu_m (the
    matrix's share of the response is O(mu_m)). Measured from mu_m = 1e-2 to 1e-6: 1.5 mu_m in
    the map (largest entry 0.36) and 4 mu_m relative in G; the bounds are twice and 8 times
    those."""
    from dnet_jax import response
    from dnet_jax.response.implicit import with_stiffness

    settings = PropagatorSettings(n_origins=20, half_width=3)
    single = propagator(sacrificial_net, settings)
    g_single = float(response.moduli_jit(sacrificial_net).G)
    gaps = []
    for mu_m in (1e-3, 1e-4):
        soft = with_stiffness(double_net, mu_m=mu_m)
        r = propagator(soft, settings, origins=single["origins"])
        gaps.append(float(np.max(np.abs(r["dsigma_sb"] - single["dsigma_sb"]))))
        g = float(response.moduli_jit(soft).G)
        assert abs(g - g_single) < 30 * mu_m * g_single, (mu_m, g, g_single)
        assert gaps[-1] < 3 * mu_m, (mu_m, gaps)
    assert 8 < gaps[0] / gaps[1] < 12        # linear in mu_m
