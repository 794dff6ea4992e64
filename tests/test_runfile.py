"""Run files: incremental writing, kill -9, resume to the same history bit for bit."""

import os
import subprocess
import sys
import textwrap

import numpy as np

from dnet_jax import runfile
from dnet_jax.scenes import StretchProtocol

PROTO = dict(d_eps=5e-3, force_tol=1e-7, max_strain=0.6)

CHILD = textwrap.dedent("""
    import os, signal, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    from dnet_jax import generate, runfile
    from dnet_jax.scenes import StretchProtocol
    net = generate.build(generate.NetworkSpec(n_matrix=400, M=3.0, seed=11))[0]
    kill_at = int(sys.argv[2])
    def cb(state, ev, wall, k=[0]):
        k[0] += 1
        if k[0] == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)
    runfile.stretch_to_file(net, StretchProtocol(**{proto}), sys.argv[1], checkpoint_every=7,
                            callback=cb)
""").replace("{proto}", repr(PROTO))


def _run_child(path, kill_at):
    env = dict(os.environ)
    return subprocess.run([sys.executable, "-c", CHILD, str(path), str(kill_at)], env=env,
                          capture_output=True, text=True, timeout=600)


def test_killed_run_is_readable_and_resumes_bitwise(tmp_path, double_net):
    full = tmp_path / "full.h5"
    runfile.stretch_to_file(double_net, StretchProtocol(**PROTO), str(full), checkpoint_every=7)
    ref = runfile.read_run(str(full))
    n_ref = ref["events"]["eps"].shape[0]
    assert n_ref > 60 and ref["breaks"]["bond"].size > 0

    killed = tmp_path / "killed.h5"
    p = _run_child(killed, kill_at=53)
    assert p.returncode == -9, p.stderr[-2000:]
    part = runfile.read_run(str(killed))  # readable after kill -9
    assert 0 < part["checkpoint"]["n_events"] <= part["events"]["eps"].shape[0] <= 53
    runfile.resume_file(str(killed), checkpoint_every=7)
    back = runfile.read_run(str(killed))
    for k in runfile.FIELDS:
        if k == "wall_s":
            continue
        assert np.array_equal(back["events"][k], ref["events"][k]), k
    for k in runfile.BREAK_FIELDS:
        assert np.array_equal(back["breaks"][k], ref["breaks"][k], equal_nan=True), k
    # the final checkpoint is the final state
    assert back["checkpoint"]["n_events"] == n_ref
    assert np.array_equal(back["checkpoint"]["intact"], ref["checkpoint"]["intact"])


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
