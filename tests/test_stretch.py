"""The quasistatic stretch protocol: analytic chains and a small double network."""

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


def test_bisection_isolates_a_single_break_to_root_tol():
    """Two bonds with thresholds 1e-6 apart cross within one step: the step is bisected until
    exactly one is over threshold, at a strain within root_tol of the weaker threshold."""
    lam = (0.1, 0.1, 0.055, 0.1, 0.055001, 0.1)
    net = chain(lam=lam)
    state, events = stretch(net, PROTO)
    broke = [e for e in events if bool(e.broke)]
    assert len(broke) == 1
    ev = broke[0]
    assert 0.055 < float(ev.eps) <= 0.055 + 2 * PROTO.root_tol
    assert 0 < float(ev.bracket) <= PROTO.root_tol
    assert int(ev.relaxations) > 10  # bisection trials
    assert not bool(state.network.intact[2]) and bool(state.network.intact[4])


def test_double_network_events_are_consistent(double_net):
    proto = StretchProtocol(d_eps=5e-3, force_tol=1e-7, max_strain=0.6)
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


def test_failure_analysis_of_the_chain():
    from dnet_jax import analysis
    net = chain(lam=(0.1, 0.1, 0.055, 0.1, 0.1, 0.1))
    state, events = stretch(net, PROTO)
    out = analysis.failure(events, (6, 0))
    # elastic slope of the chain: Sigma_yy = eps (1 + eps) / 6, so G -> 1/6 (+ O(eps))
    assert abs(out["G"] - 1 / 6 * 1.01) < 1e-3
    assert abs(out["eps_star"] - 0.05) < 1e-12  # last equilibrium before the break
    np.testing.assert_allclose(out["sigma_star"], 6 * 0.05 * 1.05 / 36, rtol=1e-9)
    assert out["eps_drop10"] == pytest.approx(0.06)
    assert out["first_break_strain"] == pytest.approx(0.06)
    assert out["f"] == 0.0 and out["broken_at_end"] == [1, 0]
    assert out["cascade_sizes"] == [1]
    np.testing.assert_allclose(out["cascade_stress_drops"], [6 * 0.06 * 1.06 / 36], rtol=1e-6)


def test_vmapped_batch_equals_separate_runs(double_net):
    """Three matrix stiffnesses stretched as one vmapped batch: each member follows its own
    events, and the histories equal three separate runs."""
    import jax

    from dnet_jax.network import MATRIX
    from dnet_jax.scenes import stretch_batch
    proto = StretchProtocol(d_eps=1e-2, force_tol=1e-8, max_strain=0.55)
    mu_m = jnp.array([0.05, 0.2, 1.0])
    make = lambda m: double_net.with_params(mu=jnp.where(double_net.kind == MATRIX, m,
                                                         double_net.mu))
    batch = jax.vmap(make)(mu_m)
    _, histories = stretch_batch(batch, proto)
    n_breaks = []
    for i, m in enumerate(mu_m):
        _, single = stretch(make(m), proto)
        assert len(single) == len(histories[i])
        for a, b in zip(single, histories[i]):
            assert float(a.eps) == pytest.approx(float(b.eps), abs=1e-12)
            assert np.asarray(a.n_broken).tolist() == np.asarray(b.n_broken).tolist()
            np.testing.assert_allclose(b.stress, a.stress, rtol=1e-7, atol=1e-12)
        n_breaks.append(sum(int(np.sum(e.n_broken)) for e in single))
    assert sum(n_breaks) > 0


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
    assert StretchProtocol(cascade="all").cascade == "all"
