"""Run files: incremental writing, kill -9, resume to the same history bit for bit."""

import json
import os
import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from dnet_jax import io
from dnet_jax.records import runfile
from dnet_jax.scenes import StretchProtocol

# secant root finding and extrapolated warm starts: the checkpoint must carry the velocity
PROTO = dict(d_eps=5e-3, force_tol=1e-7, max_strain=0.6, root_method="secant",
             warm_start="extrapolate")
# the Newton engine: each event starts from a factor of its own equilibrium, so a resumed run
# repeats the same solves bit for bit. Its static settings are those of test_stretch_newton's
# runs (d_eps and max_strain are traced), so the event compiles once in a test run.
PROTO_NEWTON = dict(d_eps=5e-3, force_tol=1e-9, max_strain=0.45, root_method="secant",
                    minimiser="newton", locate="every")

CHILD = textwrap.dedent("""
    import json, os, signal, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    from dnet_jax import io
    from dnet_jax.records import runfile
    from dnet_jax.scenes import StretchProtocol
    net = io.load_network(sys.argv[4])[0]
    kill_at = int(sys.argv[2])
    def cb(state, ev, wall, k=[0]):
        k[0] += 1
        if k[0] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
    runfile.stretch_to_file(net, StretchProtocol(**json.loads(sys.argv[3])), sys.argv[1],
                            checkpoint_every=7, callback=cb, snapshot_strains=[0.2, 0.4])
""")


def _run_child(path, kill_at, proto, net_path):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-c", CHILD, str(path), str(kill_at),
                           json.dumps(proto), str(net_path)], env=env, capture_output=True,
                          text=True, timeout=600)


# FIRE (the default engine) in the default suite; the Newton engine's resume in the slow one
@pytest.mark.parametrize("proto", [PROTO, pytest.param(PROTO_NEWTON, marks=pytest.mark.slow)],
                         ids=["fire", "newton"])
def test_killed_run_is_readable_and_resumes_bitwise(tmp_path, double_net, proto):
    full = tmp_path / "full.h5"
    runfile.stretch_to_file(double_net, StretchProtocol(**proto), str(full), checkpoint_every=7,
                            snapshot_strains=[0.2, 0.4])
    ref = runfile.read_run(str(full))
    n_ref = ref["events"]["eps"].shape[0]
    assert n_ref > 60 and ref["breaks"]["bond"].size > 0

    killed = tmp_path / "killed.h5"
    io.save_network(str(tmp_path / "net.h5"), double_net)
    p = _run_child(killed, kill_at=41, proto=proto, net_path=tmp_path / "net.h5")
    assert p.returncode == -9, p.stderr[-2000:]
    part = runfile.read_run(str(killed))  # readable after kill -9
    assert 0 < part["checkpoint"]["n_events"] <= part["events"]["eps"].shape[0] <= 41
    runfile.resume_file(str(killed), checkpoint_every=7)
    back = runfile.read_run(str(killed))
    for k in runfile.FIELDS:
        if k == "wall_s":
            continue
        assert np.array_equal(back["events"][k], ref["events"][k]), k
    for k in runfile.BREAK_FIELDS:
        assert np.array_equal(back["breaks"][k], ref["breaks"][k], equal_nan=True), k
    # the final checkpoint is the final state; the snapshots are the uninterrupted run's
    assert back["checkpoint"]["n_events"] == n_ref
    assert np.array_equal(back["checkpoint"]["intact"], ref["checkpoint"]["intact"])
    assert sorted(back["snapshots"]) == sorted(ref["snapshots"]) == [
        "end", "eps_0.2", "eps_0.4", "peak"]
    for name, snap in ref["snapshots"].items():
        for k in ("event", "eps", "sigma", "positions", "intact"):
            assert np.array_equal(back["snapshots"][name][k], snap[k]), (name, k)


def test_foreign_file_is_refused(tmp_path):
    import h5py
    import pytest
    p = tmp_path / "x.h5"
    with h5py.File(p, "w") as f:
        f["a"] = 1
    with pytest.raises(runfile.RunFileError):
        runfile.read_run(str(p))


def test_peak_snapshot_is_the_stress_maximum(tmp_path, double_net):
    p = tmp_path / "run.h5"
    runfile.stretch_to_file(double_net, StretchProtocol(**PROTO), str(p), checkpoint_every=7)
    run = runfile.read_run(str(p))
    sig = run["events"]["stress"][:, 0, 1, 1]
    i = int(np.argmax(sig))
    assert run["peak"]["sigma"] == sig[i] and run["peak"]["eps"] == run["events"]["eps"][i]
    n_intact = run["events"]["n_intact"][i].sum()
    assert int(run["peak"]["intact"].sum()) == n_intact


def test_snapshots_at_requested_strains_and_float32(tmp_path, double_net):
    """A snapshot is the first event at or past its strain; a float32 run records its dtype
    and its snapshots are float32 states."""
    import jax.numpy as jnp
    p = tmp_path / "run32.h5"
    proto = StretchProtocol(d_eps=5e-3, force_tol=1e-5, root_tol=1e-5, max_strain=0.3)
    runfile.stretch_to_file(double_net.astype(jnp.float32), proto, str(p),
                            snapshot_strains=[0.1, 0.2])
    run = runfile.read_run(str(p))
    assert run["dtype"] == "float32"
    eps = run["events"]["eps"]
    for x in (0.1, 0.2):
        snap = run["snapshots"][f"eps_{x:g}"]
        assert snap["event"] == int(np.argmax(eps >= x)) and snap["eps"] == eps[snap["event"]]
    assert run["snapshots"]["end"]["event"] == eps.size - 1
    assert run["events"]["converged"].all()


def test_run_killed_before_its_first_checkpoint_starts_again(tmp_path, double_net):
    """A run killed after a few events, before its first checkpoint, leaves a file that
    resume_file runs again from the start with the file's network, protocol and snapshot
    strains: the same events and breaks as an uninterrupted run."""
    proto = StretchProtocol(**{**PROTO, "max_strain": 0.05})
    full = tmp_path / "full.h5"
    runfile.stretch_to_file(double_net, proto, str(full), snapshot_strains=[0.03])
    ref = runfile.read_run(str(full))

    class Stop(Exception):
        pass

    seen = []

    def stop_at_third(state, ev, wall):
        seen.append(ev)
        if len(seen) == 3:
            raise Stop

    early = tmp_path / "early.h5"
    with pytest.raises(Stop):
        runfile.stretch_to_file(double_net, proto, str(early), checkpoint_every=50,
                                callback=stop_at_third, snapshot_strains=[0.03])
    with h5py.File(early, "a") as f:  # as kill -9 leaves it: events, no checkpoint yet
        for slot in ("0", "1"):
            f[f"checkpoint/{slot}/n_events"][0] = -1
    assert runfile.read_run(str(early))["events"]["eps"].shape[0] == 3
    assert runfile.read_run(str(early))["checkpoint"] is None
    assert runfile.run_status(str(early)) == "todo"
    runfile.resume_file(str(early))
    back = runfile.read_run(str(early))
    assert runfile.run_status(str(early)) == "done"
    for k in runfile.FIELDS:
        if k != "wall_s":
            assert np.array_equal(back["events"][k], ref["events"][k]), k
    for k in runfile.BREAK_FIELDS:
        assert np.array_equal(back["breaks"][k], ref["breaks"][k], equal_nan=True), k
    assert sorted(back["snapshots"]) == sorted(ref["snapshots"])


@pytest.mark.slow  # 20 child processes: 5.4 min here (beside a two-worker sweep)
def test_killed_at_20_random_moments_resumes_bitwise(tmp_path, double_net):
    """SIGKILL of a stretch at 20 seeded random moments of its run (start-up, the first
    events before any checkpoint, checkpoint writes, the end): every file left behind
    resumes to the uninterrupted run's events and breaks bit for bit (or was never created,
    or is already finished)."""
    import random
    import time

    full = tmp_path / "full.h5"
    runfile.stretch_to_file(double_net, StretchProtocol(**PROTO), str(full), checkpoint_every=7,
                            snapshot_strains=[0.3, 0.5])
    ref = runfile.read_run(str(full))
    io.save_network(str(tmp_path / "net.h5"), double_net)

    def child(path):
        return subprocess.Popen([sys.executable, "-c", CHILD, str(path), str(10**9),
                                 json.dumps(PROTO), str(tmp_path / "net.h5")],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    t0 = time.perf_counter()
    assert child(tmp_path / "timed.h5").wait(timeout=600) == 0
    duration = time.perf_counter() - t0
    rng = random.Random(20261216)
    outcomes = []
    for k in range(20):
        path = tmp_path / f"k{k}.h5"
        p = child(path)
        time.sleep(rng.uniform(0.2, duration))
        p.kill()
        p.wait()
        if not path.exists():
            outcomes.append("no file")
            continue
        outcomes.append(runfile.run_status(str(path)))
        runfile.resume_file(str(path), checkpoint_every=7)
        back = runfile.read_run(str(path))
        for f in runfile.FIELDS:
            if f != "wall_s":
                assert np.array_equal(back["events"][f], ref["events"][f]), (k, f)
        for f in runfile.BREAK_FIELDS:
            assert np.array_equal(back["breaks"][f], ref["breaks"][f], equal_nan=True), (k, f)
    print("kills:", outcomes)
    assert outcomes.count("no file") < 20


def test_a_second_writer_of_one_run_file_is_refused(tmp_path, double_net):
    """While one process writes a run file (it holds the file's lock), starting or resuming
    the same file elsewhere is a RunFileError naming it, and the file is untouched; the lock
    is gone once the writer is."""
    path = tmp_path / "run.h5"
    proto = StretchProtocol(**{**PROTO, "max_strain": 0.05})
    runfile.stretch_to_file(double_net, proto, str(path))
    before = path.read_bytes()
    assert not (tmp_path / "run.h5.lock").exists()  # removed at the end
    with runfile.write_lock(str(path)):  # as another process writing it would hold it
        with pytest.raises(runfile.RunFileError, match="another process is writing"):
            runfile.stretch_to_file(double_net, proto, str(path))
        with pytest.raises(runfile.RunFileError, match="another process is writing"):
            runfile.resume_file(str(path))
    assert path.read_bytes() == before
    runfile.resume_file(str(path))  # free again (a finished run resumes to itself)


def test_a_full_disk_stops_the_run_at_a_checkpoint_and_it_resumes_bitwise(tmp_path,
                                                                          double_net):
    """A run whose file cannot grow (a file-size limit, RLIMIT_FSIZE, as on a full disk; set
    for this call only) stops with a `RunWriteError` naming the file before HDF5 meets a
    write it cannot finish; the file is left as a kill would leave it (readable, its last
    checkpoint stamped), and once there is room it resumes to the uninterrupted run's
    events and breaks bit for bit."""
    import resource
    import signal

    proto = StretchProtocol(**PROTO)
    full = tmp_path / "full.h5"
    runfile.stretch_to_file(double_net, proto, str(full), checkpoint_every=7)
    ref = runfile.read_run(str(full))
    header = tmp_path / "header.h5"  # the file as created, before any event
    runfile.RunWriter(str(header), double_net, proto).close()
    start, end = header.stat().st_size, full.stat().st_size
    assert end - start > 2 * 1024  # the file grows during the run (by chunks of events)
    limit = start + runfile.ROOM + (end - start) // 2  # room for about half of the growth

    path = tmp_path / "run.h5"
    limits = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a kill
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limits[1]))
        with pytest.raises(runfile.RunWriteError, match="run.h5: no room for the run file"):
            runfile.stretch_to_file(double_net, proto, str(path), checkpoint_every=7)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)
        signal.signal(signal.SIGXFSZ, handler)
    assert path.stat().st_size <= limit
    part = runfile.read_run(str(path))
    assert runfile.run_status(str(path)) == "partial"
    assert 0 < part["checkpoint"]["n_events"] < ref["events"]["eps"].shape[0]
    assert sorted(os.listdir(tmp_path)) == ["full.h5", "header.h5", "run.h5"]  # no lock left
    runfile.resume_file(str(path), checkpoint_every=7)
    back = runfile.read_run(str(path))
    for k in runfile.FIELDS:
        if k != "wall_s":
            assert np.array_equal(back["events"][k], ref["events"][k]), k
    for k in runfile.BREAK_FIELDS:
        assert np.array_equal(back["breaks"][k], ref["breaks"][k], equal_nan=True), k


def test_a_file_with_wrapped_positions_reads_unwrapped(tmp_path, double_net):
    """Run files written before bonds kept fixed images stored positions wrapped into the cell
    (and no ``run.attrs["positions"]``): reading one gives the states unwrapped, the positions
    that the fixed images expect. Here every node has moved by 0.03 of the cell along x from
    its reference, so those near the edge left the cell; stored wrapped, they read back as
    they were, and every bond has its length again."""
    from dnet_jax import energy

    path = str(tmp_path / "run.h5")
    runfile.stretch_to_file(double_net, StretchProtocol(d_eps=2e-2, max_strain=0.04), path,
                            checkpoint_every=1)
    moved = np.asarray(double_net.positions) + np.array([0.03, 0.0])
    assert np.any(moved >= 1.0)
    with h5py.File(path, "r+") as f:  # as the old code wrote it
        assert f["run"].attrs["positions"] == "unwrapped"
        del f["run"].attrs["positions"]
        for slot in ("0", "1"):
            f[f"checkpoint/{slot}"]["positions"][...] = np.mod(moved, 1.0)
    old = runfile.read_run(path)["checkpoint"]
    np.testing.assert_allclose(old["positions"], moved, atol=1e-15)
    np.testing.assert_allclose(energy.bond_lengths(double_net, old["positions"], double_net.box),
                               energy.bond_lengths(double_net, double_net.positions,
                                                   double_net.box), atol=1e-12)


def test_overdamped_scheme_defaults_to_rkc_and_saved_protocols_keep_theirs(tmp_path):
    """A new overdamped protocol integrates by RKC and saves its scheme; one saved without the
    field (every file from before, and a Heun run now) reads back as Heun; a protocol with
    another cascade rule saves no scheme, so its point ids and manifests do not change."""
    from dnet_jax import toy
    from dnet_jax.io import spec_dict
    from dnet_jax.scenes.protocol import saved_protocol
    from dnet_jax.sweep import SweepError, grid_points, open_sweep

    quasi, rkc = StretchProtocol(), StretchProtocol(cascade="overdamped")
    heun = StretchProtocol(cascade="overdamped", overdamped_scheme="heun")
    assert rkc.cascade.scheme == "rkc" and "overdamped_scheme" not in spec_dict(quasi)
    assert spec_dict(rkc)["overdamped_scheme"] == "rkc"
    assert "overdamped_scheme" not in spec_dict(heun)                 # saved as before
    for p in (quasi, rkc, heun):                                     # read as it ran
        assert StretchProtocol(**saved_protocol(spec_dict(p))) == p
        assert StretchProtocol.from_saved(spec_dict(p)) == p
        assert StretchProtocol(**p.flat()) == p                      # flat() says what it is
    path = str(tmp_path / "heun.h5")
    runfile.stretch_to_file(toy.ring(), StretchProtocol(
        cascade="overdamped", overdamped_scheme="heun", d_eps=0.05, max_strain=0.3), path)
    assert runfile.read_run(path)["protocol"]["overdamped_scheme"] == "heun"
    # an old overdamped sweep resumes under Heun and refuses RKC, naming the field
    points = grid_points({"mu_m": [0.2]}, [0], base={"n_matrix": 400})
    old = spec_dict(heun)       # what a Heun sweep's manifest held, before and now
    assert "overdamped_scheme" not in old
    open_sweep(str(tmp_path / "s"), old, points)
    open_sweep(str(tmp_path / "s"), spec_dict(heun), points)
    with pytest.raises(SweepError, match="overdamped_scheme"):
        open_sweep(str(tmp_path / "s"), spec_dict(rkc), points)
