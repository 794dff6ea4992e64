"""The finite-rate stretch (`scenes.rate`, ``dnet stretch --rate``).

Physics checked: under a slow drive the dynamics follows the quasistatic branch (the elastic
stress of a chain to round-off of the integrator, the stored sacrificial network's curve to
1 % at 1e-3 per tau, the double network's failure point to 0.5 %, the last in the slow
suite), and its limit is the quasistatic protocol with the overdamped cascade rule, whose
cascades are the same dynamics; a fast drive carries the network past it (a higher peak,
later). A run killed between checkpoints resumes bit for bit; bad rates are refused before
anything is written.
"""

import os

import numpy as np
import pytest

from dnet_jax import toy
from dnet_jax.cli import call
from dnet_jax.records import runfile
from dnet_jax.scenes import StretchProtocol, stretch
from dnet_jax.scenes.rate import RateSettings, rate_to_file, resume_rate_file, stretch_at_rate

from test_breaking import chain


def peak(events):
    sig = np.array([float(e.stress[0, 1, 1]) for e in events])
    i = int(np.argmax(sig))
    return float(events[i].eps), float(sig[i])


def test_a_slow_drive_follows_the_elastic_branch():
    """A chain along y deforms affinely, so at any rate its nodes move with the background and
    the stress is the quasistatic ``6 eps (1 + eps) / 36`` (to the integrator's round-off)."""
    net = chain(lam=(0.5,) * 6)
    _, events = stretch_at_rate(net, StretchProtocol(d_eps=0.01, max_strain=0.05),
                                RateSettings(rate=0.1))
    for ev in events:
        e = float(ev.eps)
        np.testing.assert_allclose(float(ev.stress[0, 1, 1]), 6 * e * (1 + e) / 36, atol=1e-12)


def test_the_curve_approaches_the_quasistatic_one_as_the_rate_falls():
    """The stored sacrificial network (44 nodes) to eps = 0.6, past its failure near 0.4,
    every 5e-3: its curve departs from the quasistatic protocol's (overdamped cascades) by a
    mean 2.5 % of the largest stress at 1e-2 per tau and 0.37 % at 1e-3 (1 % allowed)."""
    net = toy.sacrificial_network()
    protocol = StretchProtocol(d_eps=5e-3, max_strain=0.6)
    curve = lambda evs: (np.array([float(e.eps) for e in evs]),
                         np.array([float(e.stress[0, 1, 1]) for e in evs]))
    e_ref, s_ref = curve(stretch(net, protocol.replace(cascade="overdamped"))[1])
    dev = {}
    for rate in (1e-2, 1e-3):
        e, sig = curve(stretch_at_rate(net, protocol, RateSettings(rate=rate))[1])
        # the quasistatic curve at the same strains (its steps leave the grid after a located
        # crossing): the mean deviation, relative to the largest stress
        dev[rate] = float(np.mean(np.abs(sig - np.interp(e, e_ref, s_ref))) / s_ref.max())
    assert dev[1e-3] < dev[1e-2] and dev[1e-3] < 1e-2, dev


@pytest.mark.slow
def test_the_slow_limit_is_the_quasistatic_protocol_with_overdamped_cascades():
    """The stored double network, recorded every 2e-3 of strain: at rates 1e-2 and 1e-3 per tau
    eps* and Sigma* approach the quasistatic protocol's with the overdamped cascade rule; at
    1e-3 within 0.5 % (measured 0.1 % and 0.2 % at d_eps = 1e-3); at 0.1 the network is carried
    past it (Sigma* 18 % higher)."""
    net = toy.double_network()
    eps_q, sig_q = peak(stretch(net, StretchProtocol(d_eps=2e-3, cascade="overdamped"))[1])
    errors = {}
    for rate in (0.1, 1e-2, 1e-3):
        protocol = StretchProtocol(d_eps=2e-3, max_strain=2.6)
        eps, sig = peak(stretch_at_rate(net, protocol, RateSettings(rate=rate))[1])
        errors[rate] = (abs(eps / eps_q - 1), abs(sig / sig_q - 1), sig / sig_q)
    assert errors[1e-3][0] < 5e-3 and errors[1e-3][1] < 5e-3
    assert errors[0.1][2] > 1.1


def test_a_killed_rate_run_resumes_bit_for_bit(tmp_path, monkeypatch):
    net = toy.double_network()
    protocol = StretchProtocol(d_eps=5e-3, max_strain=0.6)
    settings = RateSettings(rate=1e-2)
    whole, part = str(tmp_path / "whole.h5"), str(tmp_path / "part.h5")
    rate_to_file(net, protocol, settings, whole, checkpoint_every=20)

    class Stop(Exception):
        pass

    def stop(state, ev, wall, count=[0]):
        count[0] += 1
        if count[0] == 47:
            raise Stop

    with monkeypatch.context() as m:   # closed as a kill leaves it: no last checkpoint
        m.setattr(runfile.RunWriter, "close", lambda self: self.f.close())
        with pytest.raises(Stop):
            rate_to_file(net, protocol, settings, part, checkpoint_every=20, callback=stop)
    assert runfile.read_run(part)["checkpoint"]["n_events"] == 40
    resume_rate_file(part, checkpoint_every=20)
    a, b = runfile.read_run(whole)["events"], runfile.read_run(part)["events"]
    for k in ("eps", "stress", "energy", "n_broken", "fire_steps"):
        np.testing.assert_array_equal(a[k], b[k])


def test_dnet_stretch_at_a_rate_reports_it(tmp_path):
    out = str(tmp_path / "r.h5")
    rc, res = call(["stretch", toy.NETWORK_FILES["double"], "--rate", "0.05", "--d-eps", "0.01",
                    "--max-strain", "0.3", "-o", out, "--no-plots", "--json"])
    assert rc == 0 and res["rate"] == 0.05 and res["stop_reason"] == "max_strain"
    assert res["rate_atol"] == 1e-5 and "cascade" not in res and "force_tol" not in res
    rc, res = call(["stretch", "--resume", out, "--no-plots", "--json"])
    assert rc == 0 and res["rate"] == 0.05


@pytest.mark.parametrize("argv, says", [
    (["--rate", "0"], "--rate must be > 0"),
    (["--rate", "nan"], "--rate: must be a finite number"),
    (["--rate", "-1"], "--rate must be > 0"),
    (["--rate", "0.1", "--cascade", "overdamped"], "--cascade: not used by a finite-rate"),
    (["--rate", "0.1", "--preset", "fast"], "--preset fast: not used by a finite-rate"),
    (["--rate", "0.1", "--rate-atol", "1"], "--rate-atol must lie in (0, 0.1)"),
])
def test_bad_rates_are_refused_before_anything_is_written(tmp_path, argv, says):
    rc, err = call(["stretch", toy.NETWORK_FILES["double"], *argv, "-o",
                    str(tmp_path / "r.h5")])
    assert rc == 2 and says in err, err
    assert os.listdir(tmp_path) == []
