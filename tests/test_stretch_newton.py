"""The stretch protocol on the Newton engine, and ``locate="every"``.

Tolerances: the runs relax to an rms force of 1e-9, which moves bond strains, hence break
strains, by about 1e-8 between two minimisers; root_tol is 1e-8. Break strains of two runs
are therefore compared to 1e-6 (as the FIRE knob tests do), and a located crossing to within
``root_tol`` of its analytic value.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax.scenes import StretchProtocol, stretch
from dnet_jax.scenes.stretch import advance_host, initial_state

from test_breaking import chain
from test_newton import snap_through
from test_stretch import _check_equilibria

BASE = dict(d_eps=1e-2, force_tol=1e-9, root_method="secant", locate="every")


def breaks(events):
    return [(float(e.eps), np.asarray(e.n_broken).tolist()) for e in events if bool(e.broke)]


def _lone_break(net, proto):
    _, events = stretch(net, proto)
    (ev,) = [e for e in events if bool(e.broke)]
    return ev


CHAIN = dict(lam=(0.1, 0.1, 0.055, 0.1, 0.1, 0.1))  # one weak bond: a lone crossing at 0.055


def test_located_crossing_on_the_chain():
    """A lone crossing is located to root_tol under locate="every" (by bisection with FIRE),
    at the grid strain 0.06 under "multiple"."""
    net = chain(**CHAIN)
    proto = StretchProtocol(**{**BASE, "root_method": "bisect", "max_strain": 0.2})
    ev = _lone_break(net, proto)
    assert 0.055 < float(ev.eps) <= 0.055 + proto.stepping.root_tol
    literal = StretchProtocol(**{**BASE, "locate": "multiple", "max_strain": 0.2})
    assert abs(float(_lone_break(net, literal).eps) - 0.06) < 1e-12


def test_failure_point_at_the_located_crossing():
    """The chain's weak bond breaks at eps = 0.055, where Sigma_yy = 6 T l / A = 0.055 *
    1.055 / 6 (six bonds of tension eps and length 1 + eps in a 6 x 6 box; the cut chain then
    carries nothing). The recorded equilibria peak on the grid below it, at a strain that
    depends on d_eps; with the located crossing's state (sigma_before) the failure point is
    the analytic one at both steps, to root_tol (dSigma/deps is about 1/6)."""
    from dnet_jax.analysis.observables import failure

    net = chain(**CHAIN)
    for d_eps, grid_peak in ((1e-2, 0.05), (4e-3, 0.052)):
        proto = StretchProtocol(**{**BASE, "d_eps": d_eps, "root_method": "bisect",
                                   "max_strain": 0.2})
        out = failure(stretch(net, proto)[1], n_intact0=net)
        assert out["eps_star"] == pytest.approx(grid_peak, abs=1e-12)
        assert abs(out["eps_star_crossing"] - 0.055) <= proto.stepping.root_tol
        assert out["sigma_star_crossing"] == pytest.approx(0.055 * 1.055 / 6,
                                                           abs=proto.stepping.root_tol)
        assert out["sigma_star"] < out["sigma_star_crossing"] - 1e-4
        assert out["f_crossing"] == 0.0     # the state before the break: nothing broken yet


def test_a_bond_over_threshold_at_the_start_never_steps_the_strain_back():
    """locate="every" predicts the next crossing from each bond's distance to threshold; a
    bond already over at the start of an event (as after a cascade that did not converge)
    must not predict a crossing behind: the strain only grows (a 400-node run on the Newton
    preset once stepped from 2.014 back to 1.428)."""
    net = chain(**CHAIN)
    state = initial_state(net, 0.06)  # the uniform chain at 0.06: its weak bond is over
    proto = StretchProtocol(**{**BASE, "warm_start": "extrapolate", "max_strain": 0.1})
    _, events = stretch(net, proto, state=state)
    eps = [float(e.eps) for e in events]
    assert eps[0] > 0.06 and all(b > a for a, b in zip(eps, eps[1:]))
    assert bool(events[0].broke) and sum(int(np.sum(e.n_broken)) for e in events) == 1


@pytest.mark.slow  # compiles a Newton event for the chain (Newton's located breaks are checked
# against FIRE's on the double network in the default suite)
def test_predicted_crossing_on_the_chain():
    """Newton locates the lone crossing by the tangent's prediction, with no grid step: to
    root_tol, where bisection puts it, in at most 4 relaxations (bisection needs more)."""
    net = chain(**CHAIN)
    runs = {}
    for name, knobs in {"fire-bisect": dict(root_method="bisect"),
                        "newton": dict(minimiser="newton")}.items():
        proto = StretchProtocol(**{**BASE, **knobs, "max_strain": 0.2})
        runs[name] = ev = _lone_break(net, proto)
        assert 0.055 < float(ev.eps) <= 0.055 + proto.stepping.root_tol
    assert abs(float(runs["newton"].eps) - float(runs["fire-bisect"].eps)) < 1e-8
    assert int(runs["newton"].relaxations) <= 4 < int(runs["fire-bisect"].relaxations)


@pytest.fixture(scope="module")
def newton_events(double_net):
    proto = StretchProtocol(**BASE, minimiser="newton", max_strain=0.8)
    return _check_equilibria(double_net, proto)


def test_newton_breaks_the_same_bonds_as_fire(double_net, newton_events):
    """Same protocol settings, FIRE and Newton: the same breaks, in the same order, at the same
    strains; every Newton equilibrium satisfies the protocol's invariants (force below
    tolerance, no intact bond over threshold, a single bond over at every located crossing),
    with few factorisations per event."""
    fire = _check_equilibria(double_net, StretchProtocol(**BASE, max_strain=0.8))
    a, b = breaks(newton_events), breaks(fire)
    assert len(a) == len(b) >= 7
    for (ea, na), (eb, nb) in zip(a, b):
        assert abs(ea - eb) < 1e-6 and na == nb
    total = lambda evs, k: sum(int(getattr(e, k)) for e in evs)
    assert total(newton_events, "factorizations") <= 3 * len(newton_events)
    assert total(fire, "solves") == 0 and total(newton_events, "solves") > 0


@pytest.mark.slow  # an opt-in knob (off by default); the Woodbury update it uses is tested in
# test_newton.py
def test_carried_factor_changes_no_break_and_saves_factorisations(double_net, newton_events):
    """Events that start from the factor the last event ended with (Woodbury columns for the
    bonds broken since) find the same breaks as events that each factorise afresh, with fewer
    factorisations."""
    carried = stretch(double_net, StretchProtocol(**BASE, minimiser="newton", max_strain=0.8,
                                                  renew_cg=5))[1]
    a, b = breaks(carried), breaks(newton_events)
    assert len(a) == len(b) >= 7
    for (ea, na), (eb, nb) in zip(a, b):
        assert abs(ea - eb) < 1e-6 and na == nb
    total = lambda evs: sum(int(e.factorizations) for e in evs)
    assert total(newton_events) >= len(newton_events) > total(carried)


def test_locate_every_does_not_depend_on_d_eps(double_net, newton_events):
    """With every crossing located, two strain steps give the same break strains."""
    proto = StretchProtocol(**{**BASE, "d_eps": 4e-3}, minimiser="newton", max_strain=0.8)
    other = stretch(double_net, proto)[1]
    a, b = breaks(other), breaks(newton_events)
    assert len(a) == len(b) >= 7
    for (ea, na), (eb, nb) in zip(a, b):
        assert abs(ea - eb) < 1e-6 and na == nb


@pytest.mark.slow
def test_rejected_exact_tangent_is_recomputed_and_flagged():
    """At the straight (saddle) state of the snap-through truss the exact tangent is not
    positive definite: CHOLMOD rejects it, the event is recomputed with the tensile factor,
    reaches the buckled equilibrium and says so (psd_retry); nothing is NaN."""
    net = snap_through()
    state = initial_state(net)
    state = state.__class__(state.network, state.positions.at[1, 1].add(1e-9), state.eps,
                            state.done, state.break_ratio, state.velocity)
    proto = StretchProtocol(d_eps=1e-3, force_tol=1e-10, max_strain=0.01, minimiser="newton")
    new, ev = advance_host(state, proto)
    assert bool(ev.psd_retry) and bool(ev.converged)
    assert bool(jnp.all(jnp.isfinite(new.positions)))
    assert abs(float(new.positions[1, 1] - state.positions[1, 1])) > 1e-3  # it buckled
    with pytest.raises(Exception, match="not positive definite"):
        _raw(state, proto)


def _raw(state, proto):
    """The jitted event without the host safeguard raises CHOLMOD's error."""
    import jax

    from dnet_jax.scenes.stretch import advance_jit
    return jax.block_until_ready(advance_jit(state, proto))


def test_newton_settings_errors(double_net):
    with pytest.raises(ValueError, match="minimiser"):
        StretchProtocol(minimiser="lbfgs")
    with pytest.raises(ValueError, match="locate"):
        StretchProtocol(locate="some")
    with pytest.raises(ValueError, match="float64"):
        stretch(double_net.astype(jnp.float32),
                StretchProtocol(minimiser="newton", force_tol=1e-5, root_tol=1e-5))


@pytest.mark.slow  # an opt-in hybrid; compiles its own Newton event
def test_fire_cascades_change_no_break(double_net, newton_events):
    """Newton steps and locates, FIRE relaxes the cascades (``cascade_minimiser="fire"``):
    the same breaks as the Newton engine alone, and the cascades' relaxations have no sparse
    work (the solves left are the steps' and the crossings')."""
    hybrid = stretch(double_net, StretchProtocol(**BASE, minimiser="newton", max_strain=0.8,
                                                 cascade_minimiser="fire"))[1]
    a, b = breaks(hybrid), breaks(newton_events)
    assert len(a) == len(b) >= 7
    for (ea, na), (eb, nb) in zip(a, b):
        assert abs(ea - eb) < 1e-6 and na == nb
    solves = lambda evs: sum(int(e.solves) for e in evs if bool(e.broke))
    assert solves(hybrid) < solves(newton_events)
