"""Damage analysis (`dnet_jax.analysis.damage`): the periodic extent of a cascade, the single
sacrificial network losing its load-bearing path exactly when it fails, cracks and their null
model. (The load-bearing test itself: `tests/test_rigidity.py`.)"""

import numpy as np
import pytest

from dnet_jax.analysis import damage
from dnet_jax.analysis.observables import failure
from dnet_jax.network import SACRIFICIAL, make_network
from dnet_jax.analysis.rigidity import load_bearing


def test_cascade_extent_takes_the_minimum_image():
    """Two broken bonds with midpoints at x = 0.05 and 0.95 of a 10-wide box are 1 apart
    across the boundary, not 9: radius of gyration 0.5."""
    box = 10.0 * np.eye(2)
    points = np.array([[0.5, 5.0], [9.5, 5.0]])
    assert damage._extent(points, box) == pytest.approx(0.5, abs=1e-12)
    assert damage._extent(points[:1], box) == 0.0


@pytest.mark.slow
def test_single_sacrificial_network_loses_its_path_when_it_fails(sacrificial_net):
    """Stretched to failure (fast preset), the single sacrificial network stops bearing load
    at its crack: the event where it loses rigidity is past the peak and no later than the
    stress falls below 10 % of it, and no rigid path is left at the end."""
    from dnet_jax.records.run import Recorder
    from dnet_jax.scenes import preset, stretch

    protocol = preset("fast", max_strain=1.5)
    recorder = Recorder(sacrificial_net, protocol)
    stretch(sacrificial_net, protocol, callback=recorder)
    run = recorder.run()
    out = failure(run)
    lost = damage.rigidity_lost(run)
    assert lost["G0"] > 0 and lost["event"] is not None
    assert out["eps_star"] < lost["eps"] <= out["eps_drop10"]
    end = np.asarray(run.snapshots["end"]["intact"], bool)
    assert load_bearing(run.network, end, SACRIFICIAL) == 0.0
    row = damage.damage_summary(run)
    assert row["rigid_peak"] is True and row["max_cascade"] >= 1
    assert 0 < row["largest_rigid_peak"] <= 1
    # past the dense QR's node limit only the rigid-cluster column is left out (NaN)
    capped = damage.damage_summary(run, max_rigid_nodes=10)
    assert np.isnan(capped["largest_rigid_peak"])
    assert {k: v for k, v in capped.items() if k != "largest_rigid_peak"} == \
        {k: v for k, v in row.items() if k != "largest_rigid_peak"}


def test_fit_line_weights_and_widens():
    """A weighted line through three points with error bars: exact data give chi2 = 0 and
    the weighted errors; scatter beyond the bars widens them by sqrt(chi2/dof)."""
    from dnet_jax.analysis.observables import fit_line

    x = np.array([1 / 32, 1 / 48, 1 / 64])
    exact = fit_line(x, 1.0 + 2.0 * x, sem=np.full(3, 0.01))
    assert exact["chi2_dof"] == pytest.approx(0.0, abs=1e-18)
    noisy = fit_line(x, 1.0 + 2.0 * x + np.array([0.05, -0.1, 0.05]), sem=np.full(3, 0.01))
    assert noisy["chi2_dof"] > 1
    assert noisy["a_err"] == pytest.approx(exact["a_err"] * np.sqrt(noisy["chi2_dof"]))


def test_microcracks_needs_the_snapshot():
    net = make_network([[0.5, 0.25], [0.5, 0.75]], 2.0 * np.eye(2), [[0, 1]], 1.0, 1.0, 0.5, 0)

    class Run:
        network = net
        snapshots = {}

    with pytest.raises(ValueError, match="no snapshot 'peak'"):
        damage.microcracks(Run())


def test_random_cracks_partition_the_broken_bonds(double_net):
    """The null model's cracks hold exactly the bonds broken (sizes sum to n), one seed gives
    one answer, and breaking every sacrificial bond leaves the sacrificial network's connected
    components (one here); an impossible count names the parameter."""
    n_s = int(np.sum(np.asarray(double_net.kind) == SACRIFICIAL))
    for n in (0, 1, 17, n_s // 2, n_s):
        sizes = damage.random_cracks(double_net, n, seed=3)
        assert int(sizes.sum()) == n and np.all(np.diff(sizes) <= 0)
        np.testing.assert_array_equal(sizes, damage.random_cracks(double_net, n, seed=3))
    assert damage.random_cracks(double_net, n_s).tolist() == [n_s]
    with pytest.raises(ValueError, match="n_broken"):
        damage.random_cracks(double_net, n_s + 1)


def test_microcracks_at_a_strain_match_the_snapshots():
    """From the record of breaks, the cracks at the peak's and the end's strains are those of
    the stored snapshots (the ring: nothing broken at the peak, its weak bond at the end)."""
    from dnet_jax import toy

    run = toy.ring_run()
    for name in ("peak", "end"):
        at = float(run.snapshots[name]["eps"])
        np.testing.assert_array_equal(damage.microcracks(run, at, kind=None),
                                      damage.microcracks(run, name, kind=None))
    assert damage.microcracks(run, "end", kind=None).tolist() == [1]
