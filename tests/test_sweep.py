"""Sweeps: grids, the sweep directory, resuming, the table, and the ``dnet sweep`` command.

The sweeps run two points, the double test network (N_M = 400, seed 11) with lam_m = 3 and
with lam_m = 2.5, under the run-file tests' protocol. The network file is put where the sweep
keeps its networks (both points share it: thresholds do not enter the packing), so nothing is
generated and both points share one compiled event.
"""

import json
import os

import numpy as np
import pytest
from conftest import NETWORK_FILES, SMALL
from test_runfile import PROTO as _PROTO

from dnet_jax import io, sweep
from dnet_jax.records import runfile
from dnet_jax.sweep import workers
from dnet_jax.cli import main
from dnet_jax.generate import NetworkSpec
from dnet_jax.io.hdf5 import spec_dict
from dnet_jax.scenes import StretchProtocol

PROTO = {**_PROTO, "max_strain": 0.35}  # traced: the run-file tests' compiled event
GRID = {"lam_m": [3.0, 2.5]}
FIXED = {k: v for k, v in SMALL.items() if k != "lam_m"}


def _points():
    return sweep.grid_points(GRID, [11], FIXED)


def _prepare(out, proto=PROTO):
    """A sweep directory with the test networks in place."""
    protocol = spec_dict(StretchProtocol(**proto))
    manifest = sweep.open_sweep(str(out), protocol, _points())
    net, _ = io.load_network(NETWORK_FILES["double"])
    ids = {sweep.geometry_id(spec) for spec in _points()}
    assert len(ids) == 1  # one packing for both thresholds
    io.save_network(os.path.join(out, "networks", f"{ids.pop()}.h5"), net,
                    NetworkSpec(**_points()[0]))
    return manifest


def _comparable(rows):
    """Rows without the wall time, NaN made comparable."""
    nan = lambda v: "nan" if isinstance(v, float) and v != v else v  # noqa: E731
    return [{k: nan(v) for k, v in r.items() if k != "wall_s"} for r in rows]


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    rows = sweep.run_sweep(str(out), _prepare(out), workers=0, progress=False)
    return out, rows


def test_grid_and_seeds():
    pts = sweep.grid_points({"M": [2.5, 3.0], "mu_m": [0.1, 0.2]}, sweep.parse_seeds("0-2"),
                            {"n_matrix": 400})
    assert len(pts) == 12 and len({sweep.point_id(p, {}) for p in pts}) == 12
    assert pts[0] == spec_dict(NetworkSpec(n_matrix=400, M=2.5, mu_m=0.1, seed=0))
    for bad, match in (({"Mu": [1.0]}, "unknown"), ({"M": []}, "no values"),
                       ({"M": [3.0, 3.0]}, "repeated"), ({"M": [0.5]}, "M")):
        with pytest.raises(sweep.SweepError, match=match):
            sweep.grid_points(bad, [0])
    with pytest.raises(sweep.SweepError, match="both"):
        sweep.grid_points({"M": [3.0]}, [0], {"M": 2.0})
    for text in ("x", "3-1", "-2", ""):
        with pytest.raises(sweep.SweepError):
            sweep.parse_seeds(text)


def test_sweep_table(finished):
    """One row per point, in the manifest's order, with the run's summary; the point's run
    file is where its id says."""
    out, rows = finished
    assert [r["status"] for r in rows] == ["done", "done"]
    assert [r["lam_m"] for r in rows] == [3.0, 2.5]
    assert all(r["converged"] and r["events"] > 50 for r in rows)
    # weaker matrix bonds: at least as many matrix bonds broken by the same strain
    assert rows[1]["broken_matrix"] >= rows[0]["broken_matrix"]
    table = sweep.read_table(str(out / "summary.csv"))
    assert _comparable(table) == _comparable(rows)
    for r in rows:
        assert (out / "runs" / f"{r['point']}.h5").exists()
    # the columns read: point, the network's parameters, the results, then the settings
    with open(out / "summary.csv") as f:
        header = f.readline().strip().split(",")
    assert header.index("lam_m") < header.index("eps_star") < header.index("wall_s") \
        < header.index("d_eps") < header.index("force_tol")


def test_rerun_reads_only(finished):
    out, rows = finished
    again = sweep.run_sweep(str(out), json.load(open(out / "manifest.json")), workers=0,
                            progress=False)
    assert _comparable(again) == _comparable(rows)
    assert [a["wall_s"] for a in again] == [r["wall_s"] for r in rows]  # nothing recomputed
    assert {sweep.point_status(str(out), r["point"]) for r in rows} == {"done"}
    table = str(out / "summary.csv")
    # a finished point's complete row is taken from the table, not recomputed
    marked = [{**r, "eps_star": -1.0} if i == 0 else r for i, r in enumerate(rows)]
    sweep.write_table(table, marked)
    again = sweep.run_sweep(str(out), json.load(open(out / "manifest.json")), workers=0,
                            progress=False)
    assert [a["eps_star"] for a in again] == [-1.0, rows[1]["eps_star"]]
    # a row without one of today's columns (an older version's table) is read from its run file
    sweep.write_table(table, [{k: v for k, v in r.items() if k != "f"} for r in marked])
    again = sweep.run_sweep(str(out), json.load(open(out / "manifest.json")), workers=0,
                            progress=False)
    assert _comparable(again) == _comparable(rows)
    (out / "runs" / "junk.h5").write_text("not hdf5")
    assert sweep.point_status(str(out), "junk") == sweep.point_status(str(out), "nope") == "todo"


def test_progress_of_a_sweep_and_of_a_run_being_written(finished, tmp_path, capsys):
    """`sweep.progress` and ``dnet info`` tell done, running (a process holds the run file's
    write lock) and todo points apart; ``dnet info`` on a run file gives its summary row."""
    import shutil

    out, rows = finished
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    pids = list(json.loads((copy / "manifest.json").read_text())["points"])
    assert sweep.progress(str(copy))["done"] == 2
    os.remove(copy / "runs" / f"{pids[1]}.h5")
    run = str(copy / "runs" / f"{pids[0]}.h5")
    assert not runfile.writer_active(run)
    with runfile.write_lock(run):  # as a worker writing it would
        p = sweep.progress(str(copy))
        assert (p["n_points"], p["done"], p["running"], p["todo"]) == (2, 0, 1, 1)
        assert p["points"] == {pids[0]: "running", pids[1]: "todo"}
        assert main(["info", run, "--json"]) == 0
        info = json.loads(capsys.readouterr().out)
        assert main(["info", str(copy)]) == 0
        text = capsys.readouterr().out
    assert info["status"] == "running" and not runfile.writer_active(run)
    assert info["events"] == rows[0]["events"] == info["checkpoint_events"]
    assert info["summary"]["sigma_star"] == rows[0]["sigma_star"]
    assert info["summary"]["f"] == rows[0]["f"]
    assert "running 1" in text and f"{pids[1]}: todo" in text
    (tmp_path / "empty").mkdir()
    assert main(["info", str(tmp_path / "empty")]) == 2  # no manifest: a usage error
    assert "not a readable sweep manifest" in capsys.readouterr().err


@pytest.mark.slow  # a second stretch; run files resume bit for bit in test_runfile.py
def test_interrupted_point_resumes(finished, tmp_path):
    """A point whose run stopped part-way (an exception after 40 events: what a killed worker
    leaves) is resumed from its checkpoint, and the table is the uninterrupted sweep's."""
    out, rows = finished
    manifest = _prepare(tmp_path)
    pid, spec = next(iter(manifest["points"].items()))
    net = runfile.read_run(str(out / "runs" / f"{pid}.h5"))["network"]
    count = {"n": 0}

    def crash(state, event, wall):
        count["n"] += 1
        if count["n"] == 40:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        runfile.stretch_to_file(net, StretchProtocol(**PROTO), str(tmp_path / "runs" /
                                f"{pid}.h5"), spec=NetworkSpec(**spec), callback=crash,
                                checkpoint_every=7)
    assert sweep.point_status(str(tmp_path), pid) == "partial"
    resumed = sweep.run_sweep(str(tmp_path), manifest, workers=0, progress=False)
    assert _comparable(resumed) == _comparable(rows)


def test_foreign_directory_and_other_protocol_refused(finished, tmp_path):
    out, _ = finished
    before = (out / "manifest.json").read_text()
    with pytest.raises(sweep.SweepError, match="another protocol"):
        sweep.open_sweep(str(out), spec_dict(StretchProtocol(**{**PROTO, "d_eps": 1e-2})),
                         _points())
    assert (out / "manifest.json").read_text() == before
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(sweep.SweepError, match="not empty"):
        sweep.open_sweep(str(tmp_path), {}, _points())
    assert sorted(os.listdir(tmp_path)) == ["notes.txt"]
    # a grid that grew adds its points and keeps the old ones
    grown = sweep.open_sweep(str(out), json.load(open(out / "manifest.json"))["protocol"],
                             sweep.grid_points({"lam_m": [3.0, 2.5, 2.0]}, [11], FIXED))
    assert len(grown["points"]) == 3


def test_cli_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "sw"
    for args in (["--M", "0.5"], ["--seeds", "4-1"], ["--d-eps", "-1"],
                 ["--M", "3", "3"], ["--workers", "-1"], ["--batch", "-2"],
                 ["--batch", "2", "--minimiser", "newton"]):
        assert main(["sweep", *args, "-o", str(out)]) == 2, args
        assert not out.exists()
    bad = tmp_path / "bad.toml"
    bad.write_text('[grid]\nMu = [1.0]\n')
    assert main(["sweep", str(bad), "-o", str(out)]) == 2 and not out.exists()
    bad.write_text('[grid]\nM = [3.0]\n')
    assert main(["sweep", str(bad), "--M", "2", "-o", str(out)]) == 2 and not out.exists()
    assert "also given" in capsys.readouterr().err


@pytest.mark.slow  # two worker processes, each loading the compiled event
def test_worker_processes_give_the_same_table(finished, tmp_path):
    out, rows = finished
    procs = sweep.run_sweep(str(tmp_path), _prepare(tmp_path), workers=2, progress=False)
    assert _comparable(procs) == _comparable(rows)


def test_select_keeps_the_references():
    """The M sweep at one mu_m out of a table that also holds a mu_m sweep: the double
    networks at other mu_m go, the single sacrificial network (no matrix) stays, the single
    matrix network of another mu_m goes."""
    from dnet_jax import analysis

    rows = [{"network": n, "M": m, "mu_m": mu} for n in ("double", "single-s", "single-m")
            for m in (2.0, 3.0) for mu in (0.2, 0.5)]
    kept = analysis.select(rows, mu_m=0.2)
    assert [(r["network"], r["mu_m"]) for r in kept] == [
        ("double", 0.2), ("double", 0.2), ("single-s", 0.2), ("single-s", 0.5),
        ("single-s", 0.2), ("single-s", 0.5), ("single-m", 0.2), ("single-m", 0.2)]
    assert len(analysis.select(rows, M=3, mu_m=0.2 + 1e-15)) == 4  # 1e-12 relative
    assert analysis.select(rows, M=4.0) == []


def test_seed_means_and_the_fig4_plot():
    """Means and standard errors over seeds of a synthetic table (the double networks only;
    failed points and NaN left out), and the Fig. 4 plot: one error-bar curve per lam_m, one
    reference line per single network."""
    import matplotlib
    matplotlib.use("Agg")
    import numpy as np

    from dnet_jax import analysis, plot

    rows = [{"network": "double", "M": m, "lam_m": lam, "seed": s, "status": "done",
             "eps_star": m + lam + 0.1 * s} for m in (2.0, 3.0) for lam in (1.0, 3.0)
            for s in (0, 1, 2)]
    rows += [{"network": "double", "M": 2.0, "lam_m": 1.0, "seed": 9, "status": "failed",
              "eps_star": None},
             {"network": "double", "M": 2.0, "lam_m": 1.0, "seed": 8, "status": "done",
              "eps_star": float("nan")}]
    rows += [{"network": "single-s", "M": 3.0, "lam_m": 3.0, "seed": s, "status": "done",
              "eps_star": 0.4 + 0.01 * s} for s in (0, 1)]
    groups = analysis.seed_means(rows, "M", "eps_star", hue="lam_m")
    assert [g["hue"] for g in groups] == [1.0, 3.0]
    np.testing.assert_allclose(groups[0]["x"], [2.0, 3.0])
    np.testing.assert_allclose(groups[0]["mean"], [3.1, 4.1])
    np.testing.assert_allclose(groups[0]["sem"], 0.1 / np.sqrt(3))  # std 0.1 over 3 seeds
    assert groups[0]["n"].tolist() == [3, 3]
    ref = analysis.seed_means(rows, "network", "eps_star", network="single-s")
    np.testing.assert_allclose(ref[0]["mean"], [0.405])
    ax = plot.failure_vs(rows, x="M", y="eps_star", hue="lam_m")
    labels = ax.get_legend_handles_labels()[1]
    assert sorted(labels) == sorted([r"$\lambda_m$ = 1", r"$\lambda_m$ = 3", "single S"])
    assert ax.lines[-1].get_ydata()[0] == pytest.approx(0.405)  # one M: a horizontal line
    # single S at two M: a curve against M; single M at two lam_m: one line for each
    rows += [{"network": "single-s", "M": 2.0, "lam_m": 3.0, "seed": 0, "status": "done",
              "eps_star": 0.5}]
    rows += [{"network": "single-m", "M": 3.0, "lam_m": lam, "seed": 0, "status": "done",
              "eps_star": lam} for lam in (1.0, 3.0)]
    ax = plot.failure_vs(rows, x="M", y="eps_star", hue="lam_m")
    lines = {l.get_label(): l for l in ax.lines}
    np.testing.assert_allclose(lines["single S"].get_xdata(), [2.0, 3.0])
    np.testing.assert_allclose(lines["single S"].get_ydata(), [0.5, 0.405])
    for lam in (1, 3):
        assert lines[rf"single M ($\lambda_m$ = {lam})"].get_ydata()[0] == lam
    for r in rows:
        r.update(G=2.0, G_S=1.5 if r["M"] == 2.0 else 1.0)
    axes = plot.failure_panels(rows, x="M", hue="lam_m")
    share = axes[2].containers[0].lines[0]  # the first lam_m curve's markers
    np.testing.assert_allclose(share.get_ydata(), [0.75, 0.5])


def test_dask_cluster_gives_the_same_table(finished, tmp_path):
    """The Dask backend (a LocalCluster; its workers as threads here, so they share this
    process's compiled event) runs the same points to the same table."""
    out, rows = finished
    with workers.dask_executor("local", workers=1, processes=False) as executor:
        got = sweep.run_sweep(str(tmp_path), _prepare(tmp_path), executor=executor,
                              progress=False)
    assert _comparable(got) == _comparable(rows)
    with pytest.raises(sweep.SweepError, match="cannot connect"):
        with workers.dask_executor("nonsense://host:8786", timeout=1):
            pass


@pytest.mark.slow  # two Dask worker processes, each compiling the event
def test_dask_worker_processes_give_the_same_table(finished, tmp_path):
    out, rows = finished
    with workers.dask_executor("local", workers=2) as executor:
        got = sweep.run_sweep(str(tmp_path), _prepare(tmp_path), executor=executor,
                              progress=False)
        # Dask's own MALLOC_TRIM_THRESHOLD_ (1.19x slower points here) is not passed on
        trim = executor.submit(lambda: __import__("os").environ.get("MALLOC_TRIM_THRESHOLD_"))
        assert trim.result() == os.environ.get("MALLOC_TRIM_THRESHOLD_")
    assert _comparable(got) == _comparable(rows)


@pytest.mark.slow  # compiles a vmapped event; the slow 2 x 2 x 2 sweep runs a batch of 8 too
def test_vmapped_batch_gives_the_same_table(finished, tmp_path):
    """Both points as one vmapped batch (`--batch 2`): the same events as the separate runs
    (strains to 1e-12, counts exactly; the batch's reductions may order sums differently, so
    floats to 1e-7 relative), and run files that read back like a single run's."""
    out, rows = finished
    got = sweep.run_sweep(str(tmp_path), _prepare(tmp_path), workers=0, progress=False,
                          batch=2)
    assert [r["status"] for r in got] == ["done", "done"], [r["error"] for r in got]
    for a, b in zip(_comparable(got), _comparable(rows)):
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(b[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-7, abs=1e-12), k
            else:
                assert a[k] == b[k], k
    for r in got:
        one = runfile.read_run(str(tmp_path / "runs" / f"{r['point']}.h5"))
        ref = runfile.read_run(str(out / "runs" / f"{r['point']}.h5"))
        for name in ("bond", "event", "kind"):
            assert one["breaks"][name].tolist() == ref["breaks"][name].tolist()
    with pytest.raises(sweep.SweepError, match="batch"):
        sweep.run_sweep(str(tmp_path), _prepare(tmp_path), workers=0, batch=-1)
    newton = json.load(open(tmp_path / "manifest.json"))
    newton["protocol"]["minimiser"] = "newton"
    with pytest.raises(sweep.SweepError, match="FIRE"):
        sweep.run_sweep(str(tmp_path), newton, workers=0, batch=2)


def _alive(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            return "\nState:\tZ" not in f.read()
    except FileNotFoundError:
        return False


@pytest.mark.slow  # two fresh interpreters importing dnet_jax (10-40 s here)
@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_workers_end_when_the_sweep_process_is_killed(tmp_path):
    """`kill -9` of the process running a sweep: its local workers notice and exit (they
    would otherwise run their points on, writing files nobody reads)."""
    import signal
    import subprocess
    import sys
    import time

    pidfile = tmp_path / "worker.pid"
    script = tmp_path / "parent.py"  # a file: spawned workers import its ``work``
    script.write_text(f"""
import os, time
from dnet_jax.sweep.workers import process_executor
def work(path):
    open(path, "w").write(str(os.getpid()))
    time.sleep(120)
if __name__ == "__main__":
    ex = process_executor(1)
    ex.submit(work, {str(pidfile)!r}).result()
""")
    parent = subprocess.Popen([sys.executable, str(script)])
    try:
        t0 = time.time()
        while not (pidfile.exists() and pidfile.read_text()) and time.time() - t0 < 60:
            time.sleep(0.2)
        worker = int(pidfile.read_text())
        assert _alive(worker)
        parent.send_signal(signal.SIGKILL)
        parent.wait()
        t0 = time.time()
        while _alive(worker) and time.time() - t0 < 10:
            time.sleep(0.2)
        assert not _alive(worker)
    finally:
        parent.kill()


def test_table_is_written_as_points_finish(finished, tmp_path, monkeypatch):
    """A sweep stopped after its first point (here: an interrupt as the second starts)
    leaves a table with the first point's row."""
    out, rows = finished
    manifest = _prepare(tmp_path)
    real, calls = workers.run_point, []

    def stop_at_second(*args):
        calls.append(args)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args)

    monkeypatch.setattr(workers, "run_point", stop_at_second)
    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(str(tmp_path), manifest, workers=0, progress=False)
    assert _comparable(sweep.read_table(str(tmp_path / "summary.csv"))) == _comparable(rows[:1])


GRID_222 = {"mu_m": [0.2, 0.3], "lam_m": [2.5, 3.0]}


@pytest.mark.slow  # 24 stretches and a vmapped batch of 8: 3.3 min here (beside a sweep)
def test_a_2x2x2_sweep_gives_one_table_on_every_backend(tmp_path):
    """mu_m x lam_m x two seeds at N_M = 100, M = 2 (two packings of different bond counts, so the
    vmapped batch pads its members to one shape): in this process, on a Dask LocalCluster
    (threads) and as one vmapped batch of all 8, the same table (the batch's floats to 1e-7,
    its integers and flags exactly). Worker processes: the slow tests above."""
    proto = spec_dict(StretchProtocol(**PROTO))
    points = sweep.grid_points(GRID_222, [1, 2], {"n_matrix": 100, "M": 2.0})
    tables = {}
    for name in ("one", "dask", "batch"):
        out = tmp_path / name
        manifest = sweep.open_sweep(str(out), proto, points)
        if name == "one" or name == "batch":
            rows = sweep.run_sweep(str(out), manifest, workers=0, progress=False,
                                   batch=8 if name == "batch" else 0)
        else:
            with workers.dask_executor("local", workers=1, processes=False) as ex:
                rows = sweep.run_sweep(str(out), manifest, executor=ex, progress=False)
        assert [r["status"] for r in rows] == ["done"] * 8, [r["error"] for r in rows]
        tables[name] = _comparable(rows)
    assert len({r["n_matrix"] for r in tables["one"]}) == 1
    assert tables["dask"] == tables["one"]
    for a, b in zip(tables["batch"], tables["one"]):
        for k in b:
            if isinstance(b[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-7, abs=1e-12), k
            else:
                assert a[k] == b[k], k


@pytest.mark.slow  # 21 sweeps in fresh interpreters: about 15 min here
def test_sweep_killed_at_20_random_moments_resumes_bitwise(tmp_path):
    """SIGKILL of a `dnet sweep` (its whole process group, as a batch scheduler kills a job) at
    20 seeded random moments: rerunning the same command finishes the sweep, and its table and
    every point's run file equal the uninterrupted sweep's bit for bit (wall times aside). Two
    points (lam_m = 2, 3) on one generated network, run in the sweep's process."""
    import csv
    import random
    import signal
    import subprocess
    import sys
    import time

    import h5py

    def command(out):
        return [sys.executable, "-m", "dnet_jax.cli", "sweep", "--network", "double",
                "--n-matrix", "400", "--M", "3", "--mu-m", "0.2", "--lam-m", "2", "3",
                "--seeds", "11", "--preset", "fast", "--max-strain", "0.3", "--workers", "0",
                "-o", str(out)]

    def table(out):
        with open(out / "summary.csv") as f:
            return [{k: v for k, v in r.items() if k != "wall_s"} for r in csv.DictReader(f)]

    def histories(out):
        got = {}
        for path in sorted((out / "runs").glob("*.h5")):
            with h5py.File(path, "r") as f:
                f.visititems(lambda n, o: got.__setitem__(
                    (path.name, n), o[()].tobytes()) if isinstance(o, h5py.Dataset)
                    and not n.endswith("wall_s") else None)
        return got

    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.perf_counter()
    subprocess.run(command(tmp_path / "ref"), check=True, timeout=900, **quiet)
    duration = time.perf_counter() - t0
    ref_table, ref_runs = table(tmp_path / "ref"), histories(tmp_path / "ref")
    assert len(ref_table) == 2 and all(r["status"] == "done" for r in ref_table)
    rng = random.Random(20261217)
    outcomes = []
    for k in range(20):
        out = tmp_path / f"k{k}"
        p = subprocess.Popen(command(out), start_new_session=True, **quiet)
        time.sleep(rng.uniform(0.2, duration))
        os.killpg(p.pid, signal.SIGKILL)
        p.wait()
        outcomes.append(len(list((out / "runs").glob("*.h5"))) if out.exists() else -1)
        subprocess.run(command(out), check=True, timeout=900, **quiet)
        assert table(out) == ref_table, k
        got = histories(out)
        assert got.keys() == ref_runs.keys(), k
        assert all(got[key] == ref_runs[key] for key in ref_runs), k
    print("run files present at each kill:", outcomes)
    assert len(set(outcomes)) > 1  # the kills fell at different stages


def test_workers_default_to_the_cores_the_process_may_use():
    """Pinned to one core (``taskset``, a batch scheduler), a sweep starts one worker, not one
    per core of the machine."""
    import os

    from dnet_jax.sweep.workers import usable_cores

    if not hasattr(os, "sched_setaffinity"):
        pytest.skip("no CPU affinity on this platform")
    before = os.sched_getaffinity(0)
    try:
        os.sched_setaffinity(0, {min(before)})
        assert usable_cores() == 1
    finally:
        os.sched_setaffinity(0, before)
    assert usable_cores() == len(before)


def test_a_stalled_point_is_flagged_not_counted_as_done(tmp_path, capsys):
    """FIRE capped at 3 steps cannot follow the network: each run stops ``stalled`` after
    three unconverged events. Such a point is finished but has no failure point: the table
    says ``stalled``, `sweep.progress` and ``dnet info`` count it apart from the done ones,
    and `analysis.seed_means` leaves its eps* out (counting it in ``stalled``)."""
    from dnet_jax.analysis import seed_means
    from dnet_jax.cli import main

    rows = sweep.run_sweep(str(tmp_path), _prepare(tmp_path, {**PROTO, "max_fire_steps": 3}),
                           workers=0, progress=False)
    assert [r["status"] for r in rows] == ["stalled", "stalled"]
    assert all(r["stop_reason"] == "stalled" for r in rows)
    p = sweep.progress(str(tmp_path))
    assert (p["stalled"], p["done"], p["failed"]) == (2, 0, 0)
    (means,) = seed_means(rows, "lam_m", "eps_star")
    assert means["n"].tolist() == [0, 0] and means["stalled"].tolist() == [1, 1]
    assert np.isnan(means["mean"]).all()
    capsys.readouterr()
    assert main(["info", str(tmp_path)]) == 0
    assert "done 0, stalled 2" in capsys.readouterr().out
