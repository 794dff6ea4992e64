"""Breaking: thresholds, the quasistatic cascade on an analytic chain and on a double network."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import breaking, energy
from dnet_jax.minimise import fire as relax
from dnet_jax.network import make_network

SETTINGS = relax.FireSettings(force_tol=1e-9, max_steps=100_000)


def chain(n=6, lam=(0.1, 0.1, 0.05, 0.1, 0.1, 0.1)):
    """A periodic chain of n nodes along y, spacing 1, box n x n: under stretch every bond has
    strain eps exactly (an affine equilibrium), so the first to break is the one with the
    smallest threshold."""
    pos = np.stack([np.full(n, 0.5), (np.arange(n) + 0.5) / n], axis=1)
    bonds = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)
    return make_network(pos, n * np.eye(2), bonds, 1.0, 1.0, np.asarray(lam), 0,
                        dtype=jnp.float64)


@pytest.fixture(scope="module")
def cascade_fn():
    return jax.jit(lambda n, s, b: breaking.quasistatic_cascade(n, s, b, SETTINGS))


def test_thresholds_on_the_chain():
    net = chain()
    box = energy.strained_box(net.box, 0.07)
    np.testing.assert_allclose(energy.bond_strains(net, net.positions, box), 0.07, rtol=1e-12)
    assert np.asarray(breaking.over_threshold(net, net.positions, box)).tolist() == [
        False, False, True, False, False, False]
    # compression never breaks a bond
    comp = energy.strained_box(net.box, -0.2)
    assert not bool(breaking.over_threshold(net, net.positions, comp).any())
    broken = net.with_intact(net.intact.at[2].set(False))
    assert float(breaking.load_ratio(broken, net.positions, box)[2]) == -np.inf


@pytest.mark.parametrize("eps", [0.07, 0.15])
def test_chain_breaks_weakest_bond_only(cascade_fn, eps):
    """At eps = 0.15 every bond is over threshold, but breaking the most strained (relative to
    its threshold) first unloads the chain: exactly one bond breaks, the weakest."""
    net = chain()
    box = energy.strained_box(net.box, eps)
    res = cascade_fn(net, net.positions, box)
    assert bool(res.completed)
    assert np.asarray(res.network.intact).tolist() == [True, True, False, True, True, True]
    assert np.asarray(res.n_broken).tolist() == [1, 0] and int(res.rounds) == 1
    s = energy.bond_strains(res.network, res.relax.positions, box)
    assert float(jnp.max(jnp.abs(jnp.where(res.network.intact, s, 0.0)))) < 1e-8


def test_cascade_on_double_network_leaves_no_bond_over_threshold(double_net, cascade_fn):
    eps = 0.45  # past the first sacrificial breaks (lam_s = 0.5) of this small network
    box = energy.strained_box(double_net.box, eps)
    r0 = relax.relax_jit(double_net, box, None, SETTINGS)
    n_over = int(breaking.over_threshold(double_net, r0.positions, box).sum())
    assert n_over > 1
    res = cascade_fn(double_net, r0.positions, box)
    assert bool(res.completed) and bool(res.relax.converged)
    assert not bool(breaking.over_threshold(res.network, res.relax.positions, box).any())
    n_broken = int((~res.network.intact).sum())
    assert n_broken == int(res.n_broken.sum()) == int(res.rounds) >= 1
    # broken bonds stay broken, shapes unchanged, and a second call does not recompile
    assert res.network.intact.shape == double_net.intact.shape
    size = cascade_fn._cache_size()
    again = cascade_fn(res.network, res.relax.positions, box)
    assert cascade_fn._cache_size() == size
    assert int(again.rounds) == 0 and bool(jnp.all(again.network.intact == res.network.intact))


def test_coarse_rounds_break_the_same_bonds_and_end_fully_relaxed(double_net, cascade_fn):
    """Rounds relaxed to a looser tolerance first (``coarse_tol``) break the same bonds in the
    same order as full relaxations where the next bond is clear by the margin, take fewer FIRE
    steps, and the cascade still ends at the full tolerance; a margin larger than any
    overshoot makes every round relax fully (the plain cascade's steps and bonds, to
    round-off: the coarse state is the full relaxation's start)."""
    box = energy.strained_box(double_net.box, 0.55)     # a cascade of 9 rounds
    r0 = relax.relax_jit(double_net, box, None, SETTINGS)
    ref = cascade_fn(double_net, r0.positions, box)
    assert int(ref.rounds) >= 5
    run = jax.jit(lambda n, s, b, m: breaking.quasistatic_cascade(
        n, s, b, SETTINGS, coarse_tol=1e-6, coarse_margin=m))
    for margin, fewer in ((0.01, True), (0.9, False)):
        c = run(double_net, r0.positions, box, margin)
        assert bool(c.completed) and float(c.relax.rms_force) < SETTINGS.force_tol
        np.testing.assert_array_equal(c.network.intact, ref.network.intact)
        assert int(c.rounds) == int(ref.rounds)
        np.testing.assert_allclose(c.relax.positions, ref.relax.positions, rtol=0, atol=1e-6)
        # each bond broke at the ratio of the plain cascade's round (a coarse state's is off
        # by what the rest of that relaxation would move it: below the margin)
        np.testing.assert_array_equal(np.isnan(c.break_ratio), np.isnan(ref.break_ratio))
        np.testing.assert_allclose(c.break_ratio, ref.break_ratio, rtol=0, atol=margin / 10)
        if fewer:      # 1,842 against 2,660 when written
            assert int(c.fire_steps) < 0.85 * int(ref.fire_steps)
        else:   # no round is clear by 0.9: each relaxes on from its coarse state
            assert 0.8 * int(ref.fire_steps) < int(c.fire_steps) < 1.3 * int(ref.fire_steps)
    for bad, match in (({"fallback": SETTINGS, "factor_limit": 1}, "FIRE"),
                       ({"coarse_margin": -0.01}, "coarse_margin"),
                       ({"coarse_tol": 1e-10}, "force_tol")):
        with pytest.raises(ValueError, match=match):
            breaking.quasistatic_cascade(double_net, r0.positions, box, SETTINGS,
                                         **{"coarse_tol": 1e-6, **bad})


def test_all_rule_breaks_every_over_threshold_bond():
    """At eps = 0.15 every chain bond is over threshold: the all rule breaks all six at once,
    where the quasistatic rule breaks one."""
    net = chain()
    box = energy.strained_box(net.box, 0.15)
    res = jax.jit(lambda n, s, b: breaking.all_cascade(n, s, b, SETTINGS))(net, net.positions, box)
    assert bool(res.completed) and int(res.rounds) == 1
    assert np.asarray(res.n_broken).tolist() == [6, 0] and not bool(res.network.intact.any())
    np.testing.assert_allclose(res.break_ratio, 0.15 / np.array([0.1, 0.1, 0.05, 0.1, 0.1, 0.1]))


def test_all_rule_on_double_network_breaks_at_least_as_many(double_net, cascade_fn):
    box = energy.strained_box(double_net.box, 0.45)
    r0 = relax.relax_jit(double_net, box, None, SETTINGS)
    qs = cascade_fn(double_net, r0.positions, box)
    al = jax.jit(lambda n, s, b: breaking.all_cascade(n, s, b, SETTINGS))(
        double_net, r0.positions, box)
    assert bool(al.completed)
    assert not bool(breaking.over_threshold(al.network, al.relax.positions, box).any())
    assert int(al.n_broken.sum()) >= int(qs.n_broken.sum())
    assert int(al.rounds) <= int(qs.rounds)


def test_overdamped_rule_breaks_bonds_still_loaded_during_the_dynamics():
    """Chain at eps = 0.15, every bond over threshold: after the first (weakest) break the chain
    relaxes by overdamped dynamics, but the other bonds are still over threshold at the next time
    step and break too; the quasistatic rule breaks only the first."""
    net = chain()
    box = energy.strained_box(net.box, 0.15)
    res = jax.jit(lambda n, s, b: breaking.overdamped_cascade(n, s, b, SETTINGS))(
        net, net.positions, box)
    assert bool(res.completed)
    assert not bool(res.network.intact[2]) and np.isclose(float(res.break_ratio[2]), 3.0)
    assert int(res.n_broken.sum()) == 6


def test_overdamped_rule_on_double_network(double_net):
    """Full integration against the hand-off to FIRE at two rms forces: the same bonds break
    (the hand-off comes once nothing is over threshold and the remaining flow is slow), the
    end states agree to what the force tolerance resolves, and the slow tail is skipped."""
    box = energy.strained_box(double_net.box, 0.45)
    r0 = relax.relax_jit(double_net, box, None, SETTINGS)
    run = jax.jit(lambda n, s, b, h: breaking.overdamped_cascade(n, s, b, SETTINGS, handoff=h))
    res = run(double_net, r0.positions, box, 0.0)
    assert bool(res.completed) and float(res.relax.rms_force) < SETTINGS.force_tol
    assert not bool(breaking.over_threshold(res.network, res.relax.positions, box).any())
    assert int(res.n_broken.sum()) >= 1
    for h in (1e-3, 0.5):
        hand = run(double_net, r0.positions, box, h)
        assert bool(hand.completed) and float(hand.relax.rms_force) < SETTINGS.force_tol
        np.testing.assert_array_equal(hand.network.intact, res.network.intact)
        # rms force 1e-9 at both ends: energies agree far below the energy of one bond
        np.testing.assert_allclose(float(hand.relax.energy), float(res.relax.energy),
                                   rtol=1e-9)
        assert int(hand.fire_steps) < int(res.fire_steps)
    # nothing over threshold to begin with: a no-op
    again = run(res.network, res.relax.positions, box, 1e-3)
    assert int(again.n_broken.sum()) == 0 and int(again.fire_steps) == 0

def test_rkc_scheme_breaks_what_heun_breaks(double_net):
    """The overdamped rule integrated by Runge-Kutta-Chebyshev against Euler-Heun, both to the
    end (no hand-off) from the same state of the double test network at eps = 0.45: the same
    bonds break, the end states agree to what the force tolerance resolves (energies to 1e-9),
    in fewer force evaluations; and on the chain every bond breaks, as under Heun."""
    box = energy.strained_box(double_net.box, 0.45)
    r0 = relax.relax_jit(double_net, box, None, SETTINGS)
    run = jax.jit(lambda n, s, b: breaking.overdamped_cascade(n, s, b, SETTINGS, scheme="heun"))
    fast = jax.jit(lambda n, s, b: breaking.overdamped_cascade(n, s, b, SETTINGS, scheme="rkc"))
    heun, rkc = run(double_net, r0.positions, box), fast(double_net, r0.positions, box)
    assert bool(rkc.completed) and float(rkc.relax.rms_force) < SETTINGS.force_tol
    assert int(heun.n_broken.sum()) >= 1
    np.testing.assert_array_equal(rkc.network.intact, heun.network.intact)
    np.testing.assert_allclose(float(rkc.relax.energy), float(heun.relax.energy), rtol=1e-9)
    assert int(rkc.fire_steps) < int(heun.fire_steps)
    net = chain()
    res = breaking.overdamped_cascade(net, net.positions, energy.strained_box(net.box, 0.15),
                                      SETTINGS, scheme="rkc")
    assert bool(res.completed) and int(res.n_broken.sum()) == 6
    with pytest.raises(ValueError, match="scheme must be one of"):
        breaking.overdamped_cascade(net, net.positions, net.box, SETTINGS, scheme="euler")


def test_rkc_step_is_stable_past_the_explicit_limit_and_second_order():
    """``dy/dt = -A y`` with A symmetric positive definite, eigenvalues 1e-2 to 1e3 (a stiff
    flow like the network's): RKC steps of ``h = 0.05``, 25 times Heun's stability limit
    ``2 / 1e3``, with the stages `rkc_stages` picks (9), follow the exact ``expm(-A t) y0`` to
    t = 4 within 1e-4 of its size, and the error falls at least 3.5 times when ``h`` halves
    (second order: 4 in the limit; measured 5.6, the stiff modes damped faster still)."""
    from scipy.linalg import expm

    from dnet_jax.minimise.rkc import rkc_stages, rkc_step

    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(20, 20)))
    a = jnp.asarray(q @ np.diag(np.logspace(-2, 3, 20)) @ q.T)
    y0 = jnp.asarray(rng.normal(size=20))
    exact = expm(-np.asarray(a) * 4.0) @ np.asarray(y0)
    step = jax.jit(lambda y, h: rkc_step(lambda v: -a @ v, y, -a @ y, h, rkc_stages(h, 1e3)))
    errors = []
    for h in (0.05, 0.025):
        y = y0
        for _ in range(int(round(4.0 / h))):
            y = step(y, h)
        errors.append(float(np.max(np.abs(np.asarray(y) - exact))))
    assert int(rkc_stages(0.05, 1e3)) == 9
    assert errors[0] < 1e-4 * float(np.max(np.abs(exact)))
    assert errors[0] / errors[1] > 3.5


class _Overshooting(relax.FireSettings):
    """A FIRE that reports as its equilibrium the state stretched 20 % along y (converged):
    every bond then sits over threshold, so an overdamped hand-off to it must be refused."""

    def relax_warm(self, net, box, positions, warm):
        r, warm = super().relax_warm(net, box, positions, warm)
        far = r.positions.at[:, 1].multiply(1.2)
        return relax.relax_result(far, r.energy, r.rms_force, r.max_force, r.steps, True), warm


def test_refused_overdamped_handoff_integrates_on_as_without_it():
    """A hand-off whose equilibrium has a bond over threshold is refused and the dynamics goes
    on from the hand-off state: the result is the full integration's, bit for bit. The chain
    at eps = 0.07: only the weak bond is over; after it breaks the chain unloads, and once the
    force is below the hand-off every bond is below threshold, so the hand-off is tried."""
    net = chain()
    box = energy.strained_box(net.box, 0.07)
    over = _Overshooting(force_tol=SETTINGS.force_tol, max_steps=SETTINGS.max_steps)
    run = jax.jit(lambda n, s, b, h: breaking.overdamped_cascade(n, s, b, over, handoff=h))
    full, refused = run(net, net.positions, box, 0.0), run(net, net.positions, box, 1e-3)
    assert int(full.n_broken.sum()) == 1 and bool(full.completed)
    np.testing.assert_array_equal(refused.relax.positions, full.relax.positions)
    np.testing.assert_array_equal(refused.network.intact, full.network.intact)
    assert int(refused.fire_steps) > int(full.fire_steps)  # the refused relaxation's steps


def test_newton_cascade_goes_on_by_fire_past_its_factor_limit(double_net):
    """``factor_limit``: once a Newton cascade has made that many factorisations its later
    relaxations run on FIRE (each factor is held to the end of the jitted call: this bounds an
    event's memory). The cascade breaks the same bonds and ends in the same equilibrium (to the
    force tolerance: both relax to rms force 1e-9, positions agree to about 1e-8), with fewer
    factorisations and FIRE's many steps."""
    from dnet_jax.minimise.newton import NewtonSettings

    newton = NewtonSettings(force_tol=1e-9)
    box = energy.strained_box(double_net.box, 0.55)   # a cascade of 9 breaks
    r0 = relax.relax_jit(double_net, box, None, SETTINGS)
    run = jax.jit(lambda n, s, b, limit: breaking.quasistatic_cascade(
        n, s, b, newton, fallback=SETTINGS, factor_limit=limit), static_argnums=3)
    free, capped = run(double_net, r0.positions, box, 0), run(double_net, r0.positions, box, 1)
    assert int(free.rounds) >= 5 and bool(free.completed) and bool(capped.completed)
    assert bool(jnp.all(free.network.intact == capped.network.intact))
    d = np.asarray(free.relax.positions - capped.relax.positions)
    assert np.abs(d - np.round(d)).max() < 1e-6
    assert int(capped.factorizations) < int(free.factorizations)
    assert int(capped.fire_steps) > int(free.fire_steps) + 50
