"""Determinism: the same seed and settings give bit for bit the same network, history and
summary in a fresh process on one thread as in this process (XLA's thread pool over the
machine's cores). The child is pinned to one core before JAX starts, so XLA's pool has one
thread (it sizes the pool from the cores the process may use) and BLAS is held to one thread;
its XLA flags are this process's, so it loads what this run has compiled."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np

from dnet_jax.cli import main
from dnet_jax.sweep.workers import ONE_THREAD_BLAS

from conftest import NETWORK_FILES

GENERATE = ["generate", "--n-matrix", "400", "--M", "3", "--mu-m", "0.2", "--lam-m", "3",
            "--seed", "11"]
STRETCH = ["stretch", NETWORK_FILES["double"], "--d-eps", "1e-2", "--max-strain", "0.4",
           "--no-plots"]
CLOCKS = {"wall_s", "generation_s", "command_wall_s"}  # may differ: time taken


def _datasets(path):
    out = {}
    with h5py.File(path, "r") as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) and name.split("/")[-1] not in CLOCKS
                     else None)
    return out


def _same(a, b):
    assert a.keys() == b.keys()
    for k in a:
        x, y = np.asarray(a[k]), np.asarray(b[k])
        assert x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes(), k


def _summary(capsys, args):
    capsys.readouterr()
    assert main(args + ["--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    return {k: v for k, v in row.items() if k not in CLOCKS}


def test_fresh_process_on_one_thread_is_bitwise_the_same(tmp_path, capsys):
    child = (
        "import os, sys; os.sched_setaffinity(0, {min(os.sched_getaffinity(0))});"
        "import jax; jax.config.update('jax_enable_x64', True);"
        "from dnet_jax.cli import main; a = sys.argv[1:];"
        "k = a.index('--');"
        "sys.exit(main(a[:k]) or main(a[k + 1:]))")
    env = {**os.environ, **ONE_THREAD_BLAS}
    one = tmp_path / "one"
    one.mkdir()
    proc = subprocess.run(
        [sys.executable, "-c", child, *GENERATE, "-o", str(one / "net.h5"), "--json", "--",
         *STRETCH, "-o", str(one / "run.h5"), "--json"],
        env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert len(rows) == 2
    here_gen = _summary(capsys, GENERATE + ["-o", str(tmp_path / "net.h5")])
    here_run = _summary(capsys, STRETCH + ["-o", str(tmp_path / "run.h5")])
    assert here_run["events"] > 10 and here_run["converged"]  # a history worth comparing
    _same(_datasets(one / "net.h5"), _datasets(tmp_path / "net.h5"))
    _same(_datasets(one / "run.h5"), _datasets(tmp_path / "run.h5"))
    strip = ({"output"}, {"output", "plots"})
    for row, here, drop in zip(rows, (here_gen, here_run), strip):
        row = {k: v for k, v in row.items() if k not in CLOCKS | drop}
        assert row == {k: v for k, v in here.items() if k not in drop}
