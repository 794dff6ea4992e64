"""The layout of a run file: its schema, the per-event and per-break fields, the room a write
needs, the errors, and a fresh file with every fixed-size part allocated (see
`dnet_jax.records.runfile`
for the layout and how it survives a kill or a full disk).
"""

from __future__ import annotations

import json

import h5py
import numpy as np

from ...io.files import provenance, spec_dict

SCHEMA = "dnet_jax.run/1"
POSITIONS = "unwrapped"
"""``run.attrs["positions"]`` of files whose states' positions are unwrapped (each bond on its
fixed image, `network.bond_images`); files without it stored them wrapped into the cell, and a
resume brings those back with `network.unwrap`."""
# field -> (per-row shape, dtype)
FIELDS = {
    "eps": ((), "f8"), "broke": ((), "u1"), "sigma_before": ((3,), "f8"),
    "stress": ((3, 2, 2), "f8"), "energy": ((), "f8"), "n_broken": ((2,), "i4"),
    "n_intact": ((2,), "i4"), "relaxations": ((), "i4"), "fire_steps": ((), "i4"),
    "converged": ((), "u1"), "bracket": ((), "f8"), "n_over": ((), "i4"),
    "solves": ((), "i4"), "factorizations": ((), "i4"), "psd_retry": ((), "u1"),
    "energy_before": ((), "f8"), "conjugate_before": ((), "f8"),
    "wall_s": ((), "f8"), "leg": ((), "i4"), "leg_end": ((), "u1"),
}
SCENE_FIELDS = ("wall_s", "leg", "leg_end")
"""Fields the writer takes from the scene, not from the kernel's `Event`: the event's wall time,
and where it lies on the scene's loading path: a path is a sequence of *legs* (a leg drives the
control parameter towards one target: the stretch has one; a cyclic test loads and unloads,
two a cycle), ``leg`` numbers them and ``leg_end`` marks the event that ends one."""
MISSING = {"energy_before": np.nan, "conjugate_before": np.nan}
"""What a field that an older file lacks reads as (others: zero): not recorded."""
BREAK_FIELDS = {"event": "i8", "bond": "i8", "kind": "i1", "ratio": "f8"}
EVENT_CHUNK, BREAK_CHUNK = 64, 1024  # rows per HDF5 chunk: the file grows by one at a time
# Room a write must find on disk before it starts: one chunk of every event and break field
# (what the file grows by) and HDF5's metadata (object headers, chunk indices) around it
ROOM_METADATA = 64 * 1024
ROOM = (EVENT_CHUNK * sum(np.dtype(dt).itemsize * int(np.prod(shape))
                          for shape, dt in FIELDS.values())
        + BREAK_CHUNK * sum(np.dtype(dt).itemsize for dt in BREAK_FIELDS.values())
        + ROOM_METADATA)


class RunFileError(ValueError):
    """A run file that cannot be read, resumed or written.

    Examples:
        >>> issubclass(RunWriteError, RunFileError), issubclass(RunFileError, ValueError)
        (True, True)
    """


class RunWriteError(RunFileError):
    """A write to a run file that failed midway (a full disk, a file-size limit, an I/O
    error). The file keeps its last checkpoint, from which ``resume_file`` continues.

    Examples:
        >>> str(RunWriteError("run.h5: no room for the run file to grow"))
        'run.h5: no room for the run file to grow'
    """


def _snapshot_name(x: float) -> str:
    return f"eps_{x:.6g}"


def _new_snapshot(f, name, n, b):
    g = f.create_group(f"snapshots/{name}")
    g.create_dataset("valid", data=np.array([0], "u1"))
    g.create_dataset("event", data=np.array([-1], "i8"))
    g.create_dataset("eps", data=np.zeros(1))
    g.create_dataset("sigma", data=np.zeros(1))
    g.create_dataset("positions", data=np.zeros((n, 2)))  # written now: allocated now
    g.create_dataset("intact", data=np.zeros(b, "u1"))
    return g


def _put_snapshot(g, event, eps, sigma, positions, intact):
    g["valid"][0] = 0
    g["positions"][...] = np.asarray(positions)
    g["intact"][...] = np.asarray(intact)
    g["event"][0], g["eps"][0], g["sigma"][0] = event, eps, sigma
    g["valid"][0] = 1


def leg_snapshot(leg: int) -> str:
    """The name of the snapshot of the state that ends leg ``leg`` (scenes that keep them).

    Examples:
        >>> leg_snapshot(3)
        'leg_3'
    """
    return f"leg_{leg}"


def _create(path, net, protocol, spec=None, snapshot_strains=(), scene=None, legs: int = 0):
    """A fresh run file; ``scene`` (a dict with its ``name``; default the stretch) is stored
    in ``run.attrs["scene"]``, and ``legs`` snapshots (`leg_snapshot`) are allocated."""
    from ...io.hdf5 import write_network_group  # JAX: loaded where a run file is made

    f = h5py.File(path, "w", libver="latest")
    write_network_group(f.create_group("network"), net, spec)
    run = f.create_group("run")
    run.attrs["schema"] = SCHEMA
    run.attrs["positions"] = POSITIONS
    run.attrs["protocol"] = json.dumps(spec_dict(protocol))
    if hasattr(protocol, "backend"):  # how it computed (the compiled FIRE step): not physics
        run.attrs["backend"] = json.dumps(protocol.backend(net.positions.dtype))
    run.attrs["snapshot_strains"] = json.dumps([float(x) for x in snapshot_strains])
    run.attrs["scene"] = json.dumps(scene or {"name": "stretch"})
    run.attrs["legs"] = int(legs)
    run.attrs["dtype"] = str(np.dtype(net.positions.dtype))
    for k, v in provenance().items():
        run.attrs[k] = v
    ev = f.create_group("events")
    for name, (shape, dt) in FIELDS.items():
        ev.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape, dtype=dt,
                          chunks=(EVENT_CHUNK,) + shape)
    br = f.create_group("breaks")
    for name, dt in BREAK_FIELDS.items():
        br.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dt, chunks=(BREAK_CHUNK,))
    n = net.n_nodes
    for slot in ("0", "1"):
        g = f.create_group(f"checkpoint/{slot}")
        g.create_dataset("n_events", data=np.array([-1], "i8"))
        g.create_dataset("eps", data=np.zeros(1))
        g.create_dataset("positions", data=np.zeros((n, 2)))
        g.create_dataset("intact", data=np.zeros(net.n_bonds, "u1"))
        g.create_dataset("break_ratio", data=np.zeros(net.n_bonds))
        g.create_dataset("velocity", data=np.zeros((n, 2)))
    for name in (["peak", "end"] + [_snapshot_name(x) for x in snapshot_strains]
                 + [leg_snapshot(j) for j in range(legs)]):
        _new_snapshot(f, name, n, net.n_bonds)
    return f
