"""The quasistatic stretch protocol: analytic chains and a small double network."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import breaking, energy
from dnet_jax.scenes import StretchProtocol, stretch

from test_breaking import chain

PROTO = StretchProtocol(d_eps=1e-2, force_tol=1e-9, max_strain=0.2)


def test_chain_breaks_at_its_analytic_strain():
    """Every bond of the chain has strain eps; the weakest (lam = 0.055) breaks first, at the
    first step past it (0.06), and the chain then carries no stress: the run stops there."""
    net = chain(lam=(0.1, 0.1, 0.055, 0.1, 0.1, 0.1))
    state, events = stretch(net, PROTO)
    broke = [e for e in events if bool(e.broke)]
    assert len(broke) == 1
    assert abs(float(broke[0].eps) - 0.06) < 1e-12
    assert np.asarray(broke[0].n_broken).tolist() == [1, 0]
    assert not bool(state.network.intact[2]) and int(state.network.intact.sum()) == 5
    # Sigma_yy = (1/A) sum_b T_b l_b = 6 * mu eps * (1 + eps) / 36 (area constant)
    np.testing.assert_allclose(broke[0].sigma_before[0], 6 * 0.06 * 1.06 / 36, rtol=1e-9)
    assert abs(float(broke[0].stress[0, 1, 1])) < 1e-8  # unloaded after the break
    assert events[-1] is broke[0]  # stress fell to zero after the peak: stop


def test_arithmetic_settings_do_not_recompile():
    """Protocols that differ only in d_eps, root_tol, max_strain, stop_fraction (or the
    overdamped rule's handoff, handoff_margin) are traced values and share one compiled event;
    a choice of method (static) compiles its own."""
    from dnet_jax.scenes.stretch import advance_jit, initial_state

    net = chain(lam=(0.1, 0.1, 0.055, 0.1, 0.1, 0.1))
    state = initial_state(net)
    advance_jit(state, PROTO)
    n0 = advance_jit._cache_size()
    for knobs in (dict(d_eps=7e-3), dict(root_tol=1e-9), dict(max_strain=0.07),
                  dict(stop_fraction=0.2)):
        new, event = advance_jit(state, PROTO.replace(**knobs))
        assert advance_jit._cache_size() == n0, knobs
    # the arithmetic settings are used: a step of 7e-3 ends at 7e-3
    assert abs(float(advance_jit(state, PROTO.replace(d_eps=7e-3))[1].eps) - 7e-3) < 1e-15
    advance_jit(state, PROTO.replace(root_method="secant"))
    assert advance_jit._cache_size() == n0 + 1
    # the overdamped rule's knobs are pytree leaves (traced) too, not static fields
    leaves = jax.tree_util.tree_leaves(PROTO.replace(handoff=0.125, handoff_margin=0.375,
                                                     overdamped_atol=0.0625))
    assert 0.125 in leaves and 0.375 in leaves and 0.0625 in leaves


def test_bisection_isolates_a_single_break_to_root_tol():
    """Two bonds with thresholds 1e-6 apart cross within one step: the step is bisected until
    exactly one is over threshold, at a strain within root_tol of the weaker threshold."""
    lam = (0.1, 0.1, 0.055, 0.1, 0.055001, 0.1)
    net = chain(lam=lam)
    state, events = stretch(net, PROTO)
    broke = [e for e in events if bool(e.broke)]
    assert len(broke) == 1
    ev = broke[0]
    assert 0.055 < float(ev.eps) <= 0.055 + 2 * PROTO.stepping.root_tol
    assert 0 < float(ev.bracket) <= PROTO.stepping.root_tol
    assert int(ev.relaxations) > 10  # bisection trials
    assert not bool(state.network.intact[2]) and bool(state.network.intact[4])


def test_secant_isolates_the_same_break_in_fewer_trials():
    """On the chain every bond's strain is eps, so strain / lam is linear in eps and the
    per-bond secant predicts the crossing exactly: two probes close the bracket from both
    sides (bisection needs log2(d_eps / root_tol) ~ 20)."""
    net = chain(lam=(0.1, 0.1, 0.055, 0.1, 0.055001, 0.1))
    proto = StretchProtocol(d_eps=1e-2, force_tol=1e-9, max_strain=0.2, root_method="secant")
    state, events = stretch(net, proto)
    broke = [e for e in events if bool(e.broke)]
    assert len(broke) == 1
    ev = broke[0]
    assert 0.055 < float(ev.eps) <= 0.055 + proto.stepping.root_tol
    assert 0 < float(ev.bracket) <= proto.stepping.root_tol and int(ev.n_over) == 1
    assert int(ev.relaxations) <= 1 + 3 + 1  # trial step, <= 3 probes, one cascade round
    assert not bool(state.network.intact[2]) and bool(state.network.intact[4])


@jax.jit
def _equilibrium_residuals(net, positions, eps):
    """``(any intact bond over threshold, rms force)`` at strain ``eps`` (one compiled call
    per event instead of a few dozen eager operations)."""
    from dnet_jax.minimise.fire import force_norms
    box = energy.strained_box(net.box, eps)
    over = breaking.over_threshold(net, positions, box).any()
    return over, force_norms(net, energy.real_forces(net, positions, box))[0]


def _check_equilibria(net, proto):
    """Run ``proto`` and check every recorded equilibrium: relaxed below ``force_tol``, no
    intact bond over threshold; every root finding left exactly one bond over within
    ``root_tol``. Returns the events."""
    seen = []

    def check(state, ev, wall):
        over, fnorm = _equilibrium_residuals(state.network, state.positions, state.eps)
        assert not bool(over)
        assert float(fnorm) < proto.minimiser.force_tol
        if float(ev.bracket) > 0:
            assert int(ev.n_over) == 1 and float(ev.bracket) <= proto.stepping.root_tol
        seen.append(ev)

    masks = []
    _, events = stretch(net, proto, callback=lambda st, ev, w: (check(st, ev, w),
                                                                masks.append(st.network.intact)))
    assert len(seen) == len(events) and all(bool(e.converged) for e in events)
    # broken bonds stay broken
    for a, b in zip(masks, masks[1:]):
        assert not bool(jnp.any(b & ~a))
    # stress is continuous between events: the slope of a step (to the next equilibrium, or to
    # the state just before a break) changes smoothly, bounded by twice the last plain step's
    # slope plus the initial modulus; at a break the stress can only drop from sigma_before
    eps = np.array([0.0] + [float(e.eps) for e in events])
    sig = np.array([0.0] + [float(e.stress[0, 1, 1]) for e in events])
    G0 = sig[1] / eps[1]
    last = G0
    for k, e in enumerate(events, start=1):
        before = float(e.sigma_before[0]) if bool(e.broke) else sig[k]
        step_slope = (before - sig[k - 1]) / (eps[k] - eps[k - 1])
        assert abs(step_slope) <= 2 * abs(last) + G0, (k, step_slope, last)
        if bool(e.broke):
            assert sig[k] <= before + 1e-12
        else:
            last = step_slope
    return events


@pytest.mark.parametrize("knobs, max_strain", [
    pytest.param({"root_method": "secant"}, 0.8, marks=pytest.mark.slow),
    pytest.param({"root_method": "secant", "warm_start": "extrapolate"}, 0.57,
                 marks=pytest.mark.slow),
    ({"root_method": "secant", "warm_start": "extrapolate", "max_skip": 20}, 0.57),
    ({"root_method": "secant", "warm_start": "chord", "max_skip": 20}, 0.57)])
def test_faster_knobs_keep_the_protocol_and_its_breaks(double_net, knobs, max_strain):
    """The strict protocol and the faster root finding and warm start satisfy the protocol's
    invariants at every event, and find the same breaks at the same strains (to the force
    tolerance's effect on the bond strains) in the same order, with fewer relaxations or FIRE
    steps. (The warm start is compared to eps = 0.575: near 0.582 this network has two
    local minima at the same strain, and a different start can select the other one, which
    moves the next break by 1e-3.)"""
    proto = StretchProtocol(d_eps=1e-2, force_tol=1e-9, max_strain=max_strain, **knobs)
    events = _check_equilibria(double_net, proto)
    ref = _check_equilibria(double_net, StretchProtocol(d_eps=1e-2, force_tol=1e-9,
                                                        max_strain=max_strain))
    breaks = lambda evs: [(float(e.eps), np.asarray(e.n_broken).tolist()) for e in evs
                          if bool(e.broke)]
    a, b = breaks(events), breaks(ref)
    assert len(a) == len(b) >= 7 and sum(int(e.bracket > 0) for e in events) >= 3
    for (ea, na), (eb, nb) in zip(a, b):
        assert abs(ea - eb) < 1e-6 and na == nb
    total = lambda evs, k: sum(int(getattr(e, k)) for e in evs)
    assert total(events, "relaxations") < 0.7 * total(ref, "relaxations")
    if knobs.get("warm_start") in ("extrapolate", "chord"):
        assert total(events, "fire_steps") < 0.7 * total(ref, "fire_steps")
    if knobs.get("max_skip", 1) > 1:  # jumps over the elastic stretches: fewer events
        assert len(events) < 0.5 * len(ref)
        assert total(events, "relaxations") < 0.5 * total(ref, "relaxations")


def test_the_chord_warm_start_carries_the_velocity_before_the_cascade(double_net):
    """After a break event, ``warm_start="chord"`` leaves the state the chord of the event's
    relaxed states before its cascade, ``(s(eps_hi) - s(eps_0)) / (eps_hi - eps_0)`` on the
    network as it was (recomputed here by relaxing it at the event's strain: equal to the
    relaxations' tolerance over the strain), where ``"extrapolate"`` leaves zero."""
    from dnet_jax.minimise import fire
    from dnet_jax.scenes import initial_state
    from dnet_jax.scenes.advance import advance_jit

    tol = fire.FireSettings(force_tol=1e-10, step="xla")
    out = {}
    for warm in ("extrapolate", "chord"):
        proto = StretchProtocol(d_eps=2e-2, force_tol=1e-10, root_method="secant",
                                warm_start=warm, max_strain=0.6)
        state = initial_state(double_net)
        while True:
            new, event = advance_jit(state, proto)
            if bool(event.broke):
                break
            state = new
        out[warm] = (state, new, event)
    before, after, event = out["chord"]
    assert float(jnp.abs(out["extrapolate"][1].velocity).max()) == 0.0
    e0, e1 = float(before.eps), float(event.eps)
    r = fire.relax_jit(before.network, energy.strained_box(double_net.box, e1),
                       before.positions, tol)
    chord = (r.positions - before.positions) / (e1 - e0)
    scale = float(jnp.abs(chord).max())
    assert scale > 1e-3
    np.testing.assert_allclose(after.velocity, chord, rtol=0, atol=1e-5 * scale)


def test_float32_refuses_a_root_tol_below_its_resolution(double_net):
    from dnet_jax.scenes.stretch import check_precision, preset
    with pytest.raises(ValueError, match="root_tol"):
        check_precision(StretchProtocol(), jnp.float32)
    check_precision(StretchProtocol(), jnp.float64)
    with pytest.raises(ValueError, match="root_tol"):
        stretch(double_net.astype(jnp.float32), StretchProtocol(max_strain=0.01))
    with pytest.raises(ValueError, match="preset"):
        preset("fastest")
    assert preset("strict") == StretchProtocol()
    from dnet_jax.cli import PRESET_NAMES
    from dnet_jax.scenes.stretch import PRESETS
    assert sorted(PRESET_NAMES) == sorted(PRESETS)
    assert preset("fast", d_eps=2e-3).stepping.d_eps == 2e-3


def test_double_network_events_are_consistent(double_net):
    proto = StretchProtocol(d_eps=5e-3, force_tol=1e-9, max_strain=0.6)
    state, events = stretch(double_net, proto)
    intact = np.asarray(double_net.intact).sum()
    total_broken = sum(int(np.sum(e.n_broken)) for e in events)
    assert total_broken == intact - int(state.network.intact.sum()) > 0
    prev_eps = 0.0
    for e in events:
        assert bool(e.converged)
        assert float(e.eps) > prev_eps
        prev_eps = float(e.eps)
        # parts add up; stress drops (or stays) across a cascade
        np.testing.assert_allclose(e.stress[1] + e.stress[2], e.stress[0], rtol=1e-12, atol=1e-15)
        if bool(e.broke):
            assert float(e.stress[0, 1, 1]) <= float(e.sigma_before[0]) + 1e-12
    # no intact bond over threshold in the final equilibrium
    box = energy.strained_box(double_net.box, state.eps)
    assert not bool(breaking.over_threshold(state.network, state.positions, box).any())
    # elastic branch: stress continuous and linear at small strain with slope ~ G
    first = events[0]
    assert not bool(first.broke) and float(first.stress[0, 1, 1]) > 0


def test_bad_protocol_settings():
    with pytest.raises(ValueError, match="d_eps"):
        StretchProtocol(d_eps=-1e-3)
    with pytest.raises(ValueError, match="root_tol"):
        StretchProtocol(root_tol=1.0)
    with pytest.raises(ValueError, match="force_tol"):
        StretchProtocol(force_tol=0.5)
    with pytest.raises(ValueError, match="root_method"):
        StretchProtocol(root_method="newton")
    with pytest.raises(ValueError, match="warm_start"):
        StretchProtocol(warm_start="cubic")
    with pytest.raises(ValueError, match="max_fire_steps"):
        StretchProtocol(max_fire_steps=0)


def test_failure_analysis_of_the_chain():
    from dnet_jax import analysis
    net = chain(lam=(0.1, 0.1, 0.055, 0.1, 0.1, 0.1))
    state, events = stretch(net, PROTO)
    out = analysis.failure(events, (6, 0))
    # elastic slope of the chain: Sigma_yy = eps (1 + eps) / 6, so G -> 1/6 (+ O(eps))
    assert abs(out["G"] - 1 / 6 * 1.01) < 1e-3  # one elastic point: Sigma / eps
    # with >= 3 points the fit G eps + b eps^2 is exact for this curve
    assert abs(analysis.failure(events, (6, 0), g_strain=0.05)["G"] - 1 / 6) < 1e-9
    assert abs(out["eps_star"] - 0.05) < 1e-12  # last equilibrium before the break
    np.testing.assert_allclose(out["sigma_star"], 6 * 0.05 * 1.05 / 36, rtol=1e-9)
    assert out["eps_drop10"] == pytest.approx(0.06)
    assert out["first_break_strain"] == pytest.approx(0.06)
    assert out["f"] == 0.0 and out["broken_at_end"] == [1, 0]
    assert out["cascade_sizes"] == [1]
    np.testing.assert_allclose(out["cascade_stress_drops"], [6 * 0.06 * 1.06 / 36], rtol=1e-6)


def test_initial_slope_equals_the_linear_response_modulus(double_net):
    """G from the stretch curve (fit over eps <= 0.01) against the exact linear-response
    modulus: they differ by the O(eps^2) term the quadratic fit leaves (measured 2.6e-5 of G,
    7e-5 of G_M) and the force tolerance's stress error (1.4e-7 of G between force_tol 1e-9,
    used here, and 1e-10)."""
    from dnet_jax import analysis, response
    _, events = stretch(double_net, StretchProtocol(d_eps=1e-3, force_tol=1e-9,
                                                    max_strain=0.01))
    out = analysis.failure(events, (1, 1))
    exact = response.moduli(double_net)
    assert abs(out["G"] / float(exact.G) - 1) < 1e-4
    # the sacrificial and matrix parts of the slope (Fig. 4e-f: G_S / G_D), same accuracy
    assert abs(out["G_S"] / float(exact.G_sacrificial) - 1) < 1e-4
    assert abs(out["G_M"] / float(exact.G_matrix) - 1) < 1e-4
    assert out["G_S"] + out["G_M"] == pytest.approx(out["G"], rel=1e-12)


def _batch_against_separate_runs(net, proto, mu_m, eps_abs, stress_rtol, stress_atol,
                                 compact=True):
    """Stretch ``net`` at the matrix stiffnesses ``mu_m`` as one vmapped batch and each on its
    own; assert that every member's history (break strains to ``eps_abs``, bonds broken,
    stresses) and final state equal its separate run's. Returns the batch's histories and
    the bonds broken in all."""
    import jax

    from dnet_jax.network import MATRIX
    from dnet_jax.scenes import stretch_batch
    make = lambda m: net.with_params(mu=jnp.where(net.kind == MATRIX, m, net.mu))
    states, histories = stretch_batch(jax.vmap(make)(mu_m), proto, compact=compact)
    n_breaks = 0
    for i, m in enumerate(mu_m):
        s_single, single = stretch(make(m), proto)
        assert len(single) == len(histories[i])
        for a, b in zip(single, histories[i]):
            assert float(a.eps) == pytest.approx(float(b.eps), abs=eps_abs)
            assert np.asarray(a.n_broken).tolist() == np.asarray(b.n_broken).tolist()
            np.testing.assert_allclose(b.stress, a.stress, rtol=stress_rtol, atol=stress_atol)
        final = jax.tree_util.tree_map(lambda x: x[i], states)  # the final states, in order
        np.testing.assert_array_equal(final.network.intact, s_single.network.intact)
        assert float(final.eps) == pytest.approx(float(s_single.eps), abs=eps_abs)
        n_breaks += sum(int(np.sum(e.n_broken)) for e in single)
    return histories, n_breaks


@pytest.mark.slow
def test_vmapped_batch_equals_separate_runs(double_net):
    """Three matrix stiffnesses stretched as one vmapped batch: each member follows its own
    events, and the histories equal three separate runs, with and without compaction."""
    proto = StretchProtocol(d_eps=1e-2, force_tol=1e-8, max_strain=0.55)
    mu_m = jnp.array([0.05, 0.2, 1.0])
    histories, n_breaks = _batch_against_separate_runs(double_net, proto, mu_m, 1e-12, 1e-7,
                                                       1e-12)
    uncompacted, _ = _batch_against_separate_runs(double_net, proto, mu_m, 1e-12, 1e-7, 1e-12,
                                                  compact=False)
    assert [len(h) for h in uncompacted] == [len(h) for h in histories]
    assert len({len(h) for h in histories}) > 1  # members stop at different events
    assert n_breaks > 0


@pytest.mark.slow
def test_vmapped_newton_batch_equals_separate_runs(double_net):
    """The Newton engine under `stretch_batch` (CHOLMOD calls inside a vmapped event): two
    matrix stiffnesses as one batch give the separate Newton runs' break strains and bonds
    (to 1e-10: the same solves on the same matrices, batched) and their stresses, every
    event converged."""
    proto = StretchProtocol(d_eps=1e-2, force_tol=1e-8, max_strain=0.55, minimiser="newton")
    histories, n_breaks = _batch_against_separate_runs(double_net, proto,
                                                       jnp.array([0.05, 1.0]), 1e-10, 1e-6,
                                                       1e-10)
    assert all(bool(e.converged) for h in histories for e in h)
    assert n_breaks > 0


def test_percolation(double_net):
    from dnet_jax import analysis
    from dnet_jax.network import SACRIFICIAL
    net = chain()
    assert analysis.percolates(net) and not analysis.percolates(net, axis=0)
    assert not analysis.percolates(net.with_intact(net.intact.at[2].set(False)))
    assert analysis.percolates(double_net, kind=SACRIFICIAL)
    assert analysis.percolates(double_net, axis=0)
    # cut every sacrificial bond crossing a horizontal line: no longer percolates along y
    s = np.asarray(double_net.positions)
    b = np.asarray(double_net.bonds)
    y0, y1 = s[b[:, 0], 1], s[b[:, 1], 1]
    dy = y1 - y0 - np.round(y1 - y0)
    lo = np.minimum(y0, y0 + dy)
    crosses = ((lo < 0.5) & (lo + np.abs(dy) > 0.5)) | ((lo < -0.5) & (lo + np.abs(dy) > -0.5))
    cut = double_net.with_intact(double_net.intact & ~jnp.asarray(crosses))
    assert not analysis.percolates(cut, kind=SACRIFICIAL)
    assert analysis.percolates(cut, kind=SACRIFICIAL, axis=0)


def test_unknown_cascade_rule_is_refused():
    with pytest.raises(ValueError, match="cascade"):
        StretchProtocol(cascade="avalanche")
    assert StretchProtocol(cascade="all").cascade.rule == "all"


def test_stop_rule_stops_a_stalled_run():
    """``max_unconverged`` consecutive unconverged events stop the run, before a break as
    after one; when convergence returns in between, they do not."""
    from types import SimpleNamespace

    from dnet_jax.scenes.protocol import StopRule, StretchProtocol

    def ev(eps, broke, converged, sigma=1.0):
        return SimpleNamespace(eps=eps, broke=broke, converged=converged,
                               stress=np.full((3, 2, 2), sigma), n_intact=np.array([5, 7]))

    early = StopRule(StretchProtocol(max_unconverged=3))
    assert [early.update(ev(0.1 * i, False, False)) for i in range(3)] == [False, False, True]
    assert early.reason == "stalled"  # no bond broken yet: stalled all the same
    rule = StopRule(StretchProtocol(max_unconverged=3))
    assert not rule.update(ev(0.5, False, False))
    assert not rule.update(ev(0.6, True, True))
    assert not rule.update(ev(0.7, False, False)) and not rule.update(ev(0.8, False, False))
    assert not rule.update(ev(0.9, False, True))  # converged again: the count restarts
    assert not rule.update(ev(1.0, False, False)) and not rule.update(ev(1.1, False, False))
    assert rule.reason is None and rule.update(ev(1.2, False, False))
    assert rule.reason == "stalled"
    off = StopRule(StretchProtocol(max_unconverged=0), [ev(0.6, True, True)])
    assert not any(off.update(ev(1.0 + 0.1 * i, False, False)) for i in range(5))
    with pytest.raises(ValueError, match="max_unconverged"):
        StretchProtocol(max_unconverged=-1)


def test_an_event_breaks_a_bond_when_it_says_it_broke():
    """``Event.broke`` means a bond broke. A bond over threshold in a state whose relaxation
    missed its tolerance (here a displaced node and a 5-step FIRE limit) can fall back below
    it when the cascade's first pass relaxes that state: then nothing broke, and the event
    says so (it said ``broke`` with no bond broken before)."""
    import equinox as eqx

    from dnet_jax.scenes.stretch import advance, initial_state
    from test_breaking import chain

    net = chain()  # weak bond 2 (nodes 2-3), threshold 0.05
    state = initial_state(net, 0.03)
    state = eqx.tree_at(lambda s: s.positions, state, state.positions.at[3, 1].add(0.03))
    proto = StretchProtocol(d_eps=1e-2, force_tol=1e-9, max_fire_steps=5, max_strain=0.1)
    _, ev = advance(state, proto)[:2]
    assert int(ev.n_over) == 1 and not bool(ev.converged)  # over at the unconverged probe
    assert np.sum(ev.n_broken) == 0 and not bool(ev.broke)


def test_fire_alpha_reaches_fire_and_is_saved_only_when_set(double_net):
    """``fire_alpha`` is FIRE's ``alpha_start``: the protocol hands it to FIRE, a relaxation
    with 0.2 reaches the equilibrium that 0.1 reaches in fewer steps (the damaged network at
    eps = 0.4 relaxed to rms force 1e-10: 282 against 340 steps here; positions differ by
    1.5e-9, the distance a 1e-10 force tolerance leaves, so 1e-8 is the bound), and the
    saved protocol leaves it out at its default, so earlier run files and sweep point ids
    stay valid."""
    from dnet_jax.io.hdf5 import spec_dict
    from dnet_jax.minimise.fire import relax

    assert StretchProtocol(fire_alpha=0.2).fire.alpha_start == 0.2
    assert StretchProtocol().fire.alpha_start == 0.1
    assert "fire_alpha" not in spec_dict(StretchProtocol())
    assert spec_dict(StretchProtocol(fire_alpha=0.2))["fire_alpha"] == 0.2
    with pytest.raises(ValueError, match="fire_alpha must lie in"):
        StretchProtocol(fire_alpha=1.5)
    net = double_net.with_intact(double_net.intact.at[jnp.arange(0, 300, 11)].set(False))
    box = energy.strained_box(net.box, 0.4)
    out = {}
    for alpha in (0.1, 0.2):
        proto = StretchProtocol(force_tol=1e-10, fire_alpha=alpha)
        out[alpha] = jax.jit(lambda n, b: relax(n, b, settings=proto.fire))(net, box)
        assert bool(out[alpha].converged)
    d = out[0.2].positions - out[0.1].positions
    assert float(jnp.max(jnp.abs(d - jnp.round(d)))) < 1e-8
    assert int(out[0.2].steps) < int(out[0.1].steps)


def test_overdamped_scheme_reaches_the_cascade_and_is_saved_only_when_set(monkeypatch):
    """``overdamped_scheme`` picks the overdamped rule's integrator: the event hands it to the
    cascade (recorded as the event is traced), a stretch of the toy ring under the overdamped
    rule by RKC breaks its weak bond at the grid strain where the Heun run of the docstrings
    does (0.25, the ring's strain grid of 0.05) and relaxes the open chain to zero stress, and
    the saved protocol carries the field only where the rule is overdamped and the scheme is
    not Heun (test_runfile: the default is RKC, a saved one without it ran Heun)."""
    from dnet_jax import breaking, toy
    from dnet_jax.io.hdf5 import spec_dict
    from dnet_jax.scenes import stretch

    seen = []

    def recording(*args, **kwargs):
        seen.append(kwargs.get("scheme"))
        return breaking.overdamped_cascade(*args, **kwargs)

    monkeypatch.setitem(breaking.CASCADE_RULES, "overdamped", recording)

    assert "overdamped_scheme" not in spec_dict(StretchProtocol())
    assert "overdamped_scheme" not in spec_dict(StretchProtocol(overdamped_scheme="rkc"))
    assert spec_dict(StretchProtocol(cascade="overdamped"))["overdamped_scheme"] == "rkc"
    with pytest.raises(ValueError, match="overdamped_scheme must be one of"):
        StretchProtocol(overdamped_scheme="euler")
    proto = StretchProtocol(d_eps=0.05, max_strain=0.5, cascade="overdamped",
                            overdamped_scheme="rkc")
    state, events = stretch(toy.ring(), proto)
    assert [round(float(e.eps), 6) for e in events if e.broke] == [0.25]
    assert abs(float(events[-1].stress[0, 1, 1])) < 1e-6
    assert np.asarray(state.network.intact).tolist() == [True, False, True]
    assert seen and set(seen) == {"rkc"}


def test_overdamped_atol_reaches_the_cascade_and_is_saved_only_when_set():
    """``overdamped_atol`` is the integrator's tolerance (0: the scheme's own,
    `breaking.OVERDAMPED_SCHEMES`): on the toy ring 0 takes exactly the force evaluations of
    RKC's 1e-5, a looser one fewer and a tighter one more, all breaking the same bond at the
    same strain; the saved protocol leaves it out at its default; out of range is refused,
    naming the field."""
    from dnet_jax import breaking, toy
    from dnet_jax.io.hdf5 import spec_dict
    from dnet_jax.scenes import stretch

    assert "overdamped_atol" not in spec_dict(StretchProtocol())
    assert spec_dict(StretchProtocol(overdamped_atol=1e-4))["overdamped_atol"] == 1e-4
    with pytest.raises(ValueError, match="overdamped_atol must lie in"):
        StretchProtocol(overdamped_atol=-1e-3)
    assert "cascade_coarse_tol" not in spec_dict(StretchProtocol())     # quiet at its default
    assert spec_dict(StretchProtocol(cascade_coarse_tol=1e-5))["cascade_coarse_tol"] == 1e-5
    for bad, match in (({"cascade_coarse_tol": 1e-5, "cascade": "all"}, "quasistatic"),
                       ({"cascade_coarse_tol": 1e-7}, "exceed force_tol"),
                       ({"cascade_coarse_tol": 1e-5, "minimiser": "newton"}, "FIRE"),
                       ({"cascade_coarse_margin": 0.0}, "cascade_coarse_margin")):
        with pytest.raises(ValueError, match=match):
            StretchProtocol(**bad)
    steps = {}
    for atol in (0.0, breaking.OVERDAMPED_SCHEMES["rkc"], 1e-2, 1e-7):
        proto = StretchProtocol(d_eps=0.05, max_strain=0.5, cascade="overdamped",
                                overdamped_scheme="rkc", overdamped_atol=atol)
        state, events = stretch(toy.ring(), proto)
        assert [round(float(e.eps), 6) for e in events if e.broke] == [0.25]
        assert np.asarray(state.network.intact).tolist() == [True, False, True]
        steps[atol] = sum(int(e.fire_steps) for e in events if e.broke)
    assert steps[0.0] == steps[1e-5]
    assert steps[1e-2] < steps[1e-5] < steps[1e-7]
