"""The run record: the same `Run` from memory and from its run file, and its summary row."""

import numpy as np
import pytest

from dnet_jax import analysis
from dnet_jax.records import runfile
from dnet_jax.network import MATRIX, SACRIFICIAL
from dnet_jax.analysis.summary import stop_reason, summarise, summary_columns
from dnet_jax.records.run import Recorder, load_run
from dnet_jax.scenes import StretchProtocol, stretch

from test_runfile import PROTO as _PROTO

PROTO = {**_PROTO, "max_strain": 0.4}  # the run-file tests' compiled event (max_strain traced)

@pytest.fixture(scope="module")
def runs(tmp_path_factory, double_net):
    """One stretch recorded in memory and written to a file (same protocol and network: the
    same arithmetic, so the same history bit for bit)."""
    protocol = StretchProtocol(**PROTO)
    rec = Recorder(double_net, protocol, snapshot_strains=[0.2])
    stretch(double_net, protocol, callback=rec)
    path = tmp_path_factory.mktemp("run") / "run.h5"
    runfile.stretch_to_file(double_net, protocol, str(path), snapshot_strains=[0.2])
    return rec.run(), load_run(str(path))


def test_memory_and_file_give_the_same_run(runs):
    mem, disk = runs
    assert mem.protocol == disk.protocol and mem.n_events == disk.n_events > 40
    for k in mem.events:
        if k != "wall_s":
            np.testing.assert_array_equal(mem.events[k], disk.events[k], err_msg=k)
    for k in mem.breaks:
        np.testing.assert_array_equal(mem.breaks[k], disk.breaks[k], err_msg=k)
    assert sorted(mem.snapshots) == sorted(disk.snapshots) == ["end", "eps_0.2", "peak"]
    for name in mem.snapshots:
        for k in ("event", "eps", "sigma", "positions", "intact"):
            np.testing.assert_array_equal(mem.snapshots[name][k], disk.snapshots[name][k])
    a, b = summarise(mem), summarise(disk)
    for k in a:
        if k != "wall_s":
            assert a[k] == b[k] or (a[k] != a[k] and b[k] != b[k]), k  # NaN == NaN


def test_summary_row(runs):
    """Every column there, the failure point as analysis.failure computes it, bond counts
    consistent with the break list, and percolation as the physics says: at the stress peak
    of a double network (here the end of the stretch at strain 0.4, a few percent of the
    bonds broken) the matrix and the whole network still span the box."""
    run = runs[1]
    row = summarise(run)
    assert list(row) == summary_columns(run.spec, run.protocol)
    out = analysis.failure(run)
    assert row["eps_star"] == out["eps_star"] and row["sigma_star"] == out["sigma_star"]
    kinds = run.breaks["kind"]
    assert row["broken_sacrificial"] == int(np.sum(kinds == SACRIFICIAL))
    assert row["broken_matrix"] == int(np.sum(kinds == MATRIX))
    assert row["break_events"] == len(np.unique(run.breaks["event"]))
    assert row["percolates_peak"] and row["percolates_matrix_peak"]
    assert row["converged"] and row["d_eps"] == PROTO["d_eps"]
    assert row["events"] == run.n_events and row["wall_s"] > 0


def test_failure_needs_the_start(runs):
    events = runs[0].event_records()
    with pytest.raises(ValueError, match="n_intact0"):
        analysis.failure(events)
    a, b = analysis.failure(events, runs[0].network), analysis.failure(runs[0])
    assert a["eps_star"] == b["eps_star"] and a["f"] == b["f"] and a["G"] == b["G"]


def test_killed_run_ends_at_its_checkpoint(tmp_path, double_net):
    """A file whose writer never finished (no ``end`` snapshot) reads with its newest
    checkpoint as the end."""
    protocol = StretchProtocol(**{**PROTO, "max_strain": 0.05})
    path = tmp_path / "killed.h5"
    writer = runfile.RunWriter(str(path), double_net, protocol, checkpoint_every=4)
    with writer:  # closes (checkpoints) without finish(): no end snapshot
        stretch(double_net, protocol, callback=writer.write)
    run = load_run(str(path))
    assert run.snapshots["end"]["event"] == run.n_events - 1
    assert summarise(run)["percolates_end"] is True


def test_every_run_states_why_it_stopped(runs, tmp_path, double_net):
    """The summary names the rule that stopped the run: the strain limit here; a network with
    no intact bond stops at its first event with zero stress and no NaN; a run cut short
    before its rule stopped it is "unfinished"."""
    import jax.numpy as jnp
    assert summarise(runs[1])["stop_reason"] == "max_strain"
    broken = double_net.with_intact(jnp.zeros_like(double_net.intact))
    path = tmp_path / "broken.h5"
    runfile.stretch_to_file(broken, StretchProtocol(**{**PROTO, "max_strain": 10.0}), str(path))
    run = load_run(str(path))
    row = summarise(run)
    assert run.n_events == 1 and row["stop_reason"] == "no_intact_bonds"
    assert row["eps_star"] != row["eps_star"] and row["sigma_star"] != row["sigma_star"]  # NaN
    assert float(run.events["stress"][0, 0, 1, 1]) == 0.0
    assert not np.isnan(run.snapshots["end"]["positions"]).any()
    import equinox as eqx
    whole = runs[1]
    cut = eqx.tree_at(lambda r: r.events, whole, {k: v[:5] for k, v in whole.events.items()})
    assert stop_reason(cut) == "unfinished"
