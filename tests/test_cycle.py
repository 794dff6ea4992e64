"""The cyclic test (`scenes.cycle`, `analysis.work`, `analysis.cycles`, ``dnet cycle``).

Physics checked: a network loaded and unloaded before anything breaks or snaps retraces its
curve (work and dissipation zero, residual strain zero); on a damaging cycle the work done
equals what breaks release, what snap-throughs release and the elastic energy left, to the
integration error of the smooth steps (the check that the conjugate stress is the right one:
with ``Sigma_yy`` the balance misses by a few per cent); no step stores more than its work; the
reload after damage is softer and rejoins the virgin curve past the previous maximum. The
400-node double network of `dnet_jax.toy` keeps each test to seconds.
"""

import os

import h5py
import numpy as np
import pytest

from dnet_jax import toy
from dnet_jax.analysis.cycles import cycle_observables, virgin_stress
from dnet_jax.analysis.work import energy_balance
from dnet_jax.cli import call
from dnet_jax.energy import area
from dnet_jax.loading import UNIAXIAL
from dnet_jax.network import make_network
from dnet_jax.records import runfile
from dnet_jax.scenes import StretchProtocol
from dnet_jax.scenes.cycle import CycleSettings, cycle
from dnet_jax.scenes.cycle_files import cycle_summary, cycle_to_file, start_of

STRICT = StretchProtocol(d_eps=5e-3)
SNAP = 1e-2  # snap_tol at d_eps = 5e-3 (`analysis.work.SNAP_TOL`)
FIELDS = ("eps", "stress", "energy", "energy_before", "conjugate_before", "n_broken",
          "sigma_before")


def table(path):
    ev = {k: np.stack([np.asarray(getattr(e, k)) for e in path.events]) for k in FIELDS}
    ev["leg"], ev["leg_end"] = np.asarray(path.legs), np.asarray(path.leg_ends)
    return ev


@pytest.fixture(scope="module")
def damaging(tmp_path_factory):
    """The double network cycled to 0.5 and 0.8 (the first breaks near 0.45) by ``dnet cycle``
    in steps of 5e-3, with its virgin curve: ``(network, the run file's events, its path, the
    virgin run's path, the command's JSON)``."""
    folder = tmp_path_factory.mktemp("cycle")
    path = str(folder / "cyc.h5")
    rc, out = call(["cycle", toy.NETWORK_FILES["double"], "--strains", "0.5", "0.8",
                    "--d-eps", str(STRICT.stepping.d_eps), "--snap-tol", str(SNAP), "-o", path,
                    "--no-plots", "--json"])
    assert rc == 0, out
    return toy.double_network(), runfile.read_run(path)["events"], path, out["virgin"], out


def test_below_the_first_break_and_snap_a_cycle_retraces_its_curve():
    """To eps = 0.05 and back: no bond breaks and nothing snaps, so the work over the cycle is
    the trapezoid's error, ``d_eps^2 c'' / 12`` relative (3.3e-5 of the work of loading alone
    at d_eps = 5e-3, 2e-6 at 2e-3; 1e-4 allowed), the residual strain zero to the zero-stress
    search's tolerance and the energy back to its start (6e-9)."""
    net = toy.double_network()
    run = cycle(net, STRICT, CycleSettings(strains=(0.05,)))
    assert run.reason == "done"
    ev = table(run)
    start = start_of(net, UNIAXIAL)
    b = energy_balance(ev, UNIAXIAL, float(area(net.box)), start["energy"], start["conjugate"])
    (rec,) = cycle_observables(ev, UNIAXIAL, float(area(net.box)), (0.05,), start,
                               {"virgin": 1.0, "zero": [1.0]})
    loading_work = float(np.sum(b["work"][ev["leg"] == 0]))
    assert rec["broken"] == 0 and rec["n_snaps"] == 0 and rec["dissipated"] == 0.0
    assert abs(rec["work"]) < 1e-4 * loading_work
    assert abs(rec["residual_energy"]) < 1e-6 * loading_work
    assert abs(rec["residual_strain"]) < 1e-6


def test_work_is_breaks_plus_snaps_plus_residual_energy_on_every_cycle(damaging):
    """Per cycle, ``work - dissipated - snaps - residual_energy`` is the integration error of
    the smooth steps: 2.5e-5 and 1.6e-6 of the work here (the trapezoid's ``d_eps^2 c'' / 12``
    at d_eps = 5e-3); 1e-4 allowed. Every break releases energy, no step stores more than its
    work beyond the trapezoid's error (5e-3 of the step's scale allowed; 1.1e-3 seen), and every
    snap-through loses energy (8 and 12 of them, 7 % and 4 % of what the breaks release)."""
    net, ev, _, _, _ = damaging
    start = start_of(net, UNIAXIAL)
    a0 = float(area(net.box))
    cycles = cycle_observables(ev, UNIAXIAL, a0, (0.5, 0.8), start,
                               {"virgin": 1.0, "zero": [1.0, 1.0]}, snap_tol=SNAP)
    assert [c["complete"] for c in cycles] == [True, True]
    for c in cycles:
        assert c["broken"] == sum(c["broken_by_kind"]) > 0 and c["dissipated"] > 0
        assert abs(c["balance_error"]) < 1e-4 * c["work"]
    b = energy_balance(ev, UNIAXIAL, a0, start["energy"], start["conjugate"], snap_tol=SNAP)
    scale = np.abs(np.diff(np.concatenate([[0.0], ev["eps"]]))) * np.maximum(
        np.abs(b["conjugate"]), 1e-3 * np.abs(b["conjugate"]).max())
    assert np.all(b["released"] >= -1e-12)
    assert np.all(b["loss"] >= -5e-3 * scale)
    assert np.all(b["loss"][b["snap"]] > SNAP * scale[b["snap"]])


def test_the_balance_needs_the_conjugate_stress_not_sigma_yy(damaging):
    """With ``Sigma_yy`` in place of ``(Sigma_yy - Sigma_xx) / (1 + eps)`` the same path's
    energy does not balance (by 155 % and 133 % of the work): the check above can fail."""
    net, ev, _, _, _ = damaging

    class YY(type(UNIAXIAL)):
        def conjugate(self, stress, eps):
            return stress[..., 1, 1]

    start = start_of(net, UNIAXIAL)
    ev = dict(ev, conjugate_before=np.asarray(ev["sigma_before"])[:, 0])
    wrong = cycle_observables(ev, YY(), float(area(net.box)), (0.5, 0.8), start,
                              {"virgin": 1.0, "zero": [1.0, 1.0]}, snap_tol=SNAP)
    assert min(abs(c["balance_error"]) / c["work"] for c in wrong) > 0.5


def test_the_reload_is_softer_and_rejoins_the_virgin_curve(damaging):
    """Mullins softening: the second loading starts softer (the modulus at the first cycle's
    zero-stress end, below the virgin one), stays below the virgin curve to the first maximum
    and meets it within 2 % past it.
    (The strain left is zero here: the reference state, every bond at its rest length, is a
    zero-stress state of the damaged network too, and this one unloads back into it.)"""
    _, _, path, virgin, out = damaging
    assert out == {**cycle_summary(path, virgin, SNAP), **{k: out[k] for k in (
        "output", "virgin", "command_wall_s", "fire_step", "fire_threads")}}
    first, second = out["cycles"]
    assert out["stop_reason"] == "done"
    assert first["rejoins"] is None and second["rejoins"] is True
    assert 0.5 < second["rejoin_strain"] <= 0.8
    assert first["reload_modulus"] == first["virgin_modulus"]
    assert second["reload_modulus"] == first["modulus_at_zero"] < first["virgin_modulus"]
    assert second["modulus_at_zero"] < first["modulus_at_zero"]
    # below the first maximum the reload is softer than the virgin curve (by more than the
    # 2 % that counts as rejoining): the test of rejoining can fail
    ev = runfile.read_run(path)["events"]
    v = runfile.read_run(virgin)["events"]
    mid = np.flatnonzero((ev["leg"] == 2) & (np.abs(ev["eps"] - 0.3) < 1e-9))
    got, ref = ev["sigma_before"][mid, 0], virgin_stress(v, ev["eps"][mid], UNIAXIAL)
    assert got.size == 1 and got[0] < 0.9 * ref[0]
    assert abs(first["residual_strain"]) < 1e-9
    # the zero-stress ends are located: |c| within zero_tol of the cycle's largest
    ev = read = runfile.read_run(path)["events"]
    ends = np.flatnonzero(ev["leg_end"].astype(bool) & (ev["leg"] % 2 == 1))
    c = UNIAXIAL.conjugate(read["stress"][:, 0], read["eps"])
    for k, i in enumerate(ends):
        assert abs(c[i]) <= 1e-6 * np.max(c[ev["leg"] // 2 == k]) + 1e-15


def test_a_cyclic_run_resumes_from_a_checkpoint_bit_for_bit(damaging, tmp_path, monkeypatch):
    """Killed inside the second loading, between checkpoints (the writer closes its file
    without the checkpoint a clean stop writes, as a kill leaves it), and resumed: the same
    events, bit for bit."""
    net, ev, path, _, _ = damaging
    stop_at = int(np.flatnonzero(ev["leg"] == 2)[3])

    class Stop(Exception):
        pass

    def stop(state, ev, wall, leg, end, count=[0]):
        count[0] += 1
        if count[0] == stop_at:
            raise Stop

    part = str(tmp_path / "part.h5")
    with monkeypatch.context() as m:
        m.setattr(runfile.RunWriter, "close", lambda self: self.f.close())
        with pytest.raises(Stop):
            cycle_to_file(net, STRICT, CycleSettings(strains=(0.5, 0.8)), part,
                          checkpoint_every=20, callback=stop)
    assert runfile.read_run(part)["checkpoint"]["n_events"] < stop_at
    cycle_to_file(None, None, None, part, checkpoint_every=20, resume=True)
    a, b = runfile.read_run(path)["events"], runfile.read_run(part)["events"]
    for k in ("eps", "stress", "energy", "leg", "leg_end", "fire_steps"):
        np.testing.assert_array_equal(a[k], b[k])


def test_an_unloading_with_no_zero_stress_in_reach_is_a_stated_stop():
    """A chain along y whose springs are pre-stretched (rest length 0.7 of their spacing)
    pulls at every strain above -0.3: unloaded to min_strain = -0.2 it stops there."""
    pos = np.stack([np.full(6, 0.5), (np.arange(6) + 0.5) / 6], axis=1)
    chain = make_network(pos, 6 * np.eye(2), [[i, (i + 1) % 6] for i in range(6)], 0.7, 1.0,
                         1.0, 0)
    run = cycle(chain, StretchProtocol(d_eps=0.05), CycleSettings(strains=(0.1,)))
    assert run.reason == "no_zero_stress"
    assert abs(float(run.events[-1].eps) + 0.2) < 1e-9 and not run.leg_ends[-1]


def test_old_run_files_read_the_new_fields_as_not_recorded(tmp_path):
    path = str(tmp_path / "ring.h5")
    runfile.stretch_to_file(toy.ring(), StretchProtocol(d_eps=0.05, max_strain=0.5), path)
    with h5py.File(path, "r+") as f:
        for k in ("energy_before", "conjugate_before", "leg", "leg_end"):
            del f["events"][k]
    ev = runfile.read_run(path)["events"]
    assert np.isnan(ev["energy_before"]).all() and (ev["leg"] == 0).all()


def test_virgin_curve_is_the_branch_before_each_break():
    t = lambda s: np.array([[[0.0, 0.0], [0.0, s]]] * 3)
    virgin = {"eps": np.array([0.1, 0.2, 0.3]), "stress": np.stack([t(1.0), t(0.5), t(1.0)]),
              "sigma_before": np.array([[1.0] * 3, [2.0] * 3, [1.0] * 3])}
    got = virgin_stress(virgin, np.array([0.05, 0.15, 0.25, 0.3]), UNIAXIAL)
    np.testing.assert_allclose(got, [np.nan, 1.5, 0.75, 1.0])


@pytest.mark.parametrize("argv, says", [
    (["--strains", "0.6", "0.5"], "--strains must be increasing"),
    (["--strains", "0.0", "0.5"], "--strains must be increasing, each > 0"),
    (["--strains", "0.5", "--min-strain", "0.1"], "--min-strain must lie in (-0.5, 0)"),
    (["--strains", "0.5", "--max-strain", "2"], "unrecognized arguments: --max-strain"),
    (["--strains", "0.5", "--snap-tol", "1"], "--snap-tol must lie in (0, 1)"),
    ([], "--strains is required"),
])
def test_bad_cycle_input_is_refused_before_anything_is_written(tmp_path, argv, says):
    out = str(tmp_path / "c.h5")
    rc, err = call(["cycle", toy.NETWORK_FILES["double"], *argv, "-o", out])
    assert rc == 2 and says in err
    assert os.listdir(tmp_path) == []


def test_a_finished_cyclic_run_resumes_to_its_summary_and_recounts_snaps(damaging):
    """``dnet cycle --resume`` on a finished run (and its virgin run) gives its summary again;
    with ``--snap-tol`` the snap-throughs are recounted from the same file."""
    _, _, path, _, out = damaging
    rc, again = call(["cycle", "--resume", path, "--snap-tol", str(SNAP), "--no-plots",
                      "--json"])
    assert rc == 0, again
    assert again["cycles"] == out["cycles"] and again["virgin"] == out["virgin"]
    rc, loose = call(["cycle", "--resume", path, "--snap-tol", "0.5", "--no-plots", "--json"])
    assert rc == 0 and sum(c["n_snaps"] for c in loose["cycles"]) < sum(
        c["n_snaps"] for c in out["cycles"])


def test_a_stretch_resume_refuses_a_cyclic_run(damaging):
    rc, err = call(["stretch", "--resume", damaging[2]])
    assert rc == 2 and "dnet cycle --resume" in err


def test_the_conjugate_stress_is_the_energy_derivative_along_the_loading():
    """At an equilibrium ``dE/deps / A0`` equals `Loading.conjugate`: central differences of
    relaxed energies (FIRE to rms force 1e-11, h = 1e-4: error ~h^2 E''' ~ 1e-8 relative) on
    the double network under the uniaxial stretch at eps = 0.2, and on the series chain of
    `test_kernel` held by the clamped strip's clamps at eps = 0.03."""
    import jax.numpy as jnp

    from dnet_jax.energy import stress, total_energy
    from dnet_jax.loading import ClampedStrip, strip_network
    from dnet_jax.minimise.fire import FireSettings, relax_jit

    from test_breaking import chain

    fire = FireSettings(force_tol=1e-11, max_steps=200_000)
    series = strip_network(chain(lam=(0.5,) * 6).with_params(
        mu=jnp.array([1.0, 2.0, 1.0, 4.0, 1.0, 1.0])))
    for net, loading, eps in ((toy.double_network(), UNIAXIAL, 0.2),
                              (series, ClampedStrip(clamp=0.05), 0.03)):
        free = loading.constrained(net)
        h = 1e-4
        energies, s_mid = [], None
        for e in (eps - h, eps, eps + h):
            box = loading.box(net.box, e)
            r = relax_jit(free, box, net.positions if s_mid is None else s_mid, fire)
            assert bool(r.converged)
            s_mid = r.positions if s_mid is None else s_mid
            energies.append(float(total_energy(net, r.positions, box)))
            if e == eps:
                c = float(loading.conjugate(stress(net, r.positions, box)["total"], e))
        derivative = (energies[2] - energies[0]) / (2 * h) / float(area(net.box))
        np.testing.assert_allclose(derivative, c, rtol=1e-6)
