"""One HDF5 file per stretch run, written incrementally so that a killed run resumes exactly.

Layout::

    /network                 the network at the start (io.write_network_group), with its spec
    /run.attrs               schema, protocol (JSON), provenance
    /events/<field>          one row per recorded equilibrium (resizable; see FIELDS)
    /breaks/{event, bond, kind, ratio}   one row per broken bond (event index, bond index,
                             kind, strain / lam just before it broke), in event order
    /checkpoint/{0,1}/{n_events, eps, positions, intact, break_ratio, velocity}   two
                             alternating slots with the full `StretchState`
    /snapshots/<name>/{valid, event, eps, sigma, positions, intact}   states after an event:
                             ``peak`` (the stress maximum so far, i.e. failure), ``end`` (written
                             when the run finishes) and ``eps_<x>`` for each requested strain x
                             (the first event at or beyond it)

Crash safety: the file is opened in HDF5's single-writer/multiple-reader (SWMR) mode, whose
ordered writes keep the file readable at every moment, even after ``kill -9``. Each checkpoint
first writes the events since the last one (they wait in memory until then: one HDF5 write
per field, not per event), invalidates the older checkpoint slot (``n_events = -1``), writes
its state, then stamps its event count. :func:`resume` reads the newest valid slot, keeps the
events up to it and copies everything into a fresh file that replaces the old one
atomically; the run then continues from the exact checkpointed state, so the history is
bitwise the same as an uninterrupted run's.

A full disk (or a file-size limit): the fixed-size parts of the file (network, checkpoint slots,
snapshots) are written when it is created, before it appears at its path; after that the file
grows only by chunks of ``EVENT_CHUNK`` events and ``BREAK_CHUNK`` breaks. Before every write
the writer checks that the file can still grow by ``ROOM`` bytes (`dnet_jax.disk.room`); if not,
it closes the file as a kill would leave it (`dnet_jax.disk.abandon`: nothing more is written)
and raises `RunWriteError`, and the run resumes from its last checkpoint once there is room.
A write that fails inside HDF5 all the same (another process filled the disk between the check
and the write) is reported the same way, but HDF5 may then crash when the process exits.
"""

from __future__ import annotations

import contextlib
import gc
import json
import os
import traceback

import h5py
import jax.numpy as jnp
import numpy as np

from . import disk
from .io import atomic_path, provenance, read_network_group, spec_dict, write_network_group
from .run import event_records, new_breaks

SCHEMA = "dnet_jax.run/1"
# field -> (per-row shape, dtype)
FIELDS = {
    "eps": ((), "f8"), "broke": ((), "u1"), "sigma_before": ((3,), "f8"),
    "stress": ((3, 2, 2), "f8"), "energy": ((), "f8"), "n_broken": ((2,), "i4"),
    "n_intact": ((2,), "i4"), "relaxations": ((), "i4"), "fire_steps": ((), "i4"),
    "converged": ((), "u1"), "bracket": ((), "f8"), "n_over": ((), "i4"),
    "solves": ((), "i4"), "factorizations": ((), "i4"), "psd_retry": ((), "u1"),
    "wall_s": ((), "f8"),
}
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


def _create(path, net, protocol, spec=None, snapshot_strains=()):
    f = h5py.File(path, "w", libver="latest")
    write_network_group(f.create_group("network"), net, spec)
    run = f.create_group("run")
    run.attrs["schema"] = SCHEMA
    run.attrs["protocol"] = json.dumps(spec_dict(protocol))
    run.attrs["snapshot_strains"] = json.dumps([float(x) for x in snapshot_strains])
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
    for name in ["peak", "end"] + [_snapshot_name(x) for x in snapshot_strains]:
        _new_snapshot(f, name, n, net.n_bonds)
    return f


class RunWriter:
    """Append events and breaks to a run file and checkpoint the state (see module docstring).

    Use as a context manager; ``write(state, event, wall_s)`` after every event; the state is
    checkpointed every ``checkpoint_every`` events and on close. Event rows, breaks and
    snapshots wait in memory until the next checkpoint (or a full chunk of ``EVENT_CHUNK``
    events), then go to the file in one write per field: a killed run loses the rows after
    its last checkpoint, which a resume drops and recomputes anyway. ``finish()`` stores the
    ``end`` snapshot. ``snapshot_strains``: strains at which to keep a snapshot (the first
    event at or beyond each).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import os, tempfile
        >>> from dnet_jax.scenes import StretchProtocol
        >>> path = os.path.join(tempfile.mkdtemp(), "run.h5")
        >>> with RunWriter(path, net, StretchProtocol()) as writer:   # the header, no event yet
        ...     writer.n
        0
        >>> run_status(path), read_run(path)["protocol"]["d_eps"]
        ('todo', 0.001)
    """

    def __init__(self, path, net, protocol, spec=None, checkpoint_every: int = 20, _file=None,
                 snapshot_strains=()):
        self.path = path
        if _file is None:  # the header is complete before the file appears at ``path``
            try:
                with atomic_path(path) as tmp:
                    _create(tmp, net, protocol, spec, snapshot_strains).close()
            except (OSError, RuntimeError) as e:
                raise RunWriteError(f"{path}: could not write the run file ({e})") from e
            _file = h5py.File(path, "r+", libver="latest")
        self.f = _file
        self.failed = None
        # SWMR before any object of the file is opened: HDF5 refuses to start it while an
        # attribute is open, and a group that another thread has not yet released (h5py may
        # defer closing it) kept one open: a Dask thread worker failed so once in many runs
        self.f.swmr_mode = True
        self.targets = json.loads(self.f["run"].attrs.get("snapshot_strains", "[]"))
        self.every = checkpoint_every
        self.n = self.f["events/eps"].shape[0]
        self.slot = 0
        self.pending = 0
        self._state = None
        self._prev_intact = None
        g = self.f["snapshots/peak"]
        self.peak = float(g["sigma"][0]) if int(g["valid"][0]) else -np.inf
        # rows and snapshots wait in memory until the next flush (a checkpoint, or a full
        # chunk of events): one HDF5 write per field and flush instead of one per event
        self._rows, self._break_rows, self._snaps = [], [], {}
        self._taken = {x for x in self.targets
                       if int(self.f[f"snapshots/{_snapshot_name(x)}/valid"][0])}

    @contextlib.contextmanager
    def _guard(self):
        """Turn a failed HDF5 write into a `RunWriteError` naming the file; after one, the
        writer writes nothing more (HDF5's in-memory state no longer matches the file, and
        the file's last stamped checkpoint is what a resume needs)."""
        if self.failed is not None:
            raise self.failed
        room = disk.room(self.f)
        if room < ROOM:  # stop as a kill would, before HDF5 meets a write it cannot finish
            self.failed = RunWriteError(
                f"{self.path}: no room for the run file to grow ({room} bytes left, a write "
                f"needs {ROOM}); its last checkpoint is kept: continue with --resume once "
                f"there is space")
            disk.abandon(self.f)
            raise self.failed
        with disk.quiet_h5py_deallocs():
            try:
                yield
                return
            except (OSError, RuntimeError) as e:  # h5py reports a failed extend as either
                self.failed = RunWriteError(
                    f"{self.path}: writing the run file failed ({disk.first_line(e)}); its last "
                    f"checkpoint is kept: continue with --resume once there is space")
                traceback.clear_frames(e.__traceback__)  # release the failed objects here
                del e
                gc.collect()
                disk.abandon(self.f)
        raise self.failed

    def write(self, state, event, wall_s=0.0):
        if self.failed is not None:
            raise self.failed
        self._write(state, event, wall_s)

    def _write(self, state, event, wall_s):
        self._rows.append({name: np.float64(wall_s) if name == "wall_s"
                           else np.asarray(getattr(event, name)) for name in FIELDS})
        intact = np.asarray(state.network.intact)
        if self._prev_intact is None:
            self._prev_intact = np.asarray(self.f["network/intact"][()]).astype(bool) \
                if self.n == 0 else intact
        if bool(event.broke):
            self._break_rows.append(new_breaks(self._prev_intact, state, self.n))
        self._prev_intact = intact
        self.n += 1
        self.pending += 1
        self._state = state
        sig = float(np.asarray(event.stress)[0, 1, 1])
        snap = (self.n - 1, float(event.eps), sig, state.positions, state.network.intact)
        if sig > self.peak:
            self.peak = sig
            self._snaps["peak"] = snap
        for x in self.targets:
            if float(event.eps) >= x and x not in self._taken:
                self._taken.add(x)
                self._snaps[_snapshot_name(x)] = snap
        self._last = snap
        if self.pending >= self.every or len(self._rows) >= EVENT_CHUNK:
            with self._guard():
                self._checkpoint() if self.pending >= self.every else self._flush()

    def _flush(self):
        """Write the waiting event rows, breaks and snapshots (one write per field)."""
        if self._rows:
            ev = self.f["events"]
            m = ev["eps"].shape[0]
            for name in FIELDS:
                d = ev[name]
                d.resize(m + len(self._rows), axis=0)
                d[m:] = np.stack([row[name] for row in self._rows])
            self._rows = []
        if self._break_rows:
            br = self.f["breaks"]
            m = br["bond"].shape[0]
            for name in BREAK_FIELDS:
                vals = np.concatenate([rows[name] for rows in self._break_rows])
                br[name].resize(m + vals.size, axis=0)
                br[name][m:] = vals
            self._break_rows = []
        for name, snap in self._snaps.items():
            _put_snapshot(self.f[f"snapshots/{name}"], *snap)
        self._snaps = {}

    def checkpoint(self):
        """Store the state in the older slot (invalidated first, stamped last)."""
        with self._guard():
            self._checkpoint()

    def _checkpoint(self):
        if self._state is None:
            return
        self._flush()  # the events up to the state, then the state
        g = self.f[f"checkpoint/{self.slot}"]
        g["n_events"][0] = -1
        self.f.flush()
        g["positions"][...] = np.asarray(self._state.positions)
        g["intact"][...] = np.asarray(self._state.network.intact)
        g["break_ratio"][...] = np.asarray(self._state.break_ratio)
        g["velocity"][...] = np.asarray(self._state.velocity)
        g["eps"][0] = float(self._state.eps)
        self.f.flush()
        g["n_events"][0] = self.n
        self.f.flush()
        self.slot = 1 - self.slot
        self.pending = 0

    def finish(self):
        """Store the ``end`` snapshot (the last event's state)."""
        if getattr(self, "_last", None) is not None:
            with self._guard():
                self._flush()
                _put_snapshot(self.f["snapshots/end"], *self._last)

    def close(self):
        """Checkpoint and close. After a failed write `_guard` has already closed the file
        without writing to it again (writing more could tear the stamped checkpoint)."""
        if self.failed is None:
            self.checkpoint()
        if self.failed is None:
            self.f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def read_run(path) -> dict:
    """Read a run file (also one left by a killed run): network, protocol, events, breaks, and
    the newest valid checkpoint (``None`` if none was written).

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "junk.h5")
        >>> _ = open(path, "w").write("not HDF5")
        >>> read_run(path)
        Traceback (most recent call last):
        ...
        dnet_jax.runfile.RunFileError: ...junk.h5: not a readable run file (...)
    """
    try:
        f = h5py.File(path, "r", swmr=True)
    except OSError as e:
        raise RunFileError(f"{path}: not a readable run file ({e})") from e
    try:
        with f:
            out = _read_run(f)
    except RunFileError as e:
        raise RunFileError(f"{path}: {e}") from e
    except (KeyError, ValueError, TypeError, IndexError, OSError) as e:  # a damaged file
        raise RunFileError(f"{path}: a damaged run file ({type(e).__name__}: {e})") from e
    return out


def _read_run(f) -> dict:
    """:func:`read_run` of an open file (its errors get the path there)."""
    if f.get("run") is None or f["run"].attrs.get("schema") != SCHEMA:
        raise RunFileError("not a dnet_jax run file")
    if not isinstance(json.loads(f["run"].attrs["protocol"]), dict):
        raise RunFileError("run/protocol: not a JSON object of protocol settings")
    net = read_network_group(f["network"])
    out = {"network": net, "protocol": json.loads(f["run"].attrs["protocol"]),
           "dtype": str(f["run"].attrs.get("dtype", "float64")),
           "spec": json.loads(f["network"].attrs.get("spec", "{}")),
           "events": _read_events(f["events"]),
           "breaks": {k: f["breaks"][k][()] for k in BREAK_FIELDS}, "checkpoint": None}
    out["snapshot_strains"] = json.loads(f["run"].attrs.get("snapshot_strains", "[]"))
    out["provenance"] = {k: str(f["run"].attrs[k]) for k in provenance()
                         if k in f["run"].attrs}
    out["snapshots"] = {
        name: {"event": int(g["event"][0]), "eps": float(g["eps"][0]),
               "sigma": float(g["sigma"][0]), "positions": g["positions"][()],
               "intact": g["intact"][()].astype(bool)}
        for name, g in f["snapshots"].items() if int(g["valid"][0])}
    out["peak"] = out["snapshots"].get("peak")
    best = -1
    for slot in ("0", "1"):
        g = f[f"checkpoint/{slot}"]
        k = int(g["n_events"][0])
        if k > best and k <= out["events"]["eps"].shape[0]:
            best = k
            out["checkpoint"] = {"n_events": k, "eps": float(g["eps"][0]),
                                 "positions": g["positions"][()],
                                 "intact": g["intact"][()].astype(bool),
                                 "break_ratio": g["break_ratio"][()],
                                 "velocity": g["velocity"][()]}
    _check_shapes(out)
    return out


def _kind(v, kinds: str, where: str):
    """``v`` as an array whose dtype kind is one of ``kinds`` (f: float, i/u: integer, b:
    bool), else a `RunFileError` naming ``where``."""
    v = np.asarray(v)
    if v.dtype.kind not in kinds:
        raise RunFileError(f"{where}: dtype {v.dtype} (expected kind {kinds!r})")
    return v


def _check_shapes(run: dict):
    """Event fields of one length, dtype and per-row shape; snapshots and checkpoint of the
    network's shapes, with finite positions."""
    for k, v in run["events"].items():
        _kind(v, "f" if FIELDS[k][1][0] == "f" else "iub", f"events/{k}")
    for k, v in run["breaks"].items():
        _kind(v, "f" if BREAK_FIELDS[k][0] == "f" else "iu", f"breaks/{k}")
    net = run["network"]
    n, b = net.positions.shape[0], net.bonds.shape[0]
    lengths = {k: v.shape[0] for k, v in run["events"].items()}
    if len(set(lengths.values())) > 1:
        raise RunFileError(f"events: fields of different lengths {lengths}")
    for k, v in run["events"].items():
        if v.shape[1:] != FIELDS[k][0]:
            raise RunFileError(f"events/{k}: shape must be (k, *{FIELDS[k][0]}), got {v.shape}")
    lengths = {k: v.shape[0] for k, v in run["breaks"].items()}
    if len(set(lengths.values())) > 1:
        raise RunFileError(f"breaks: fields of different lengths {lengths}")
    states = [(f"snapshots/{name}", g) for name, g in run["snapshots"].items()]
    if run["checkpoint"] is not None:
        states.append(("checkpoint", run["checkpoint"]))
    for where, g in states:
        _kind(g["positions"], "f", f"{where}/positions")
        if g["positions"].shape != (n, 2) or g["intact"].shape != (b,):
            raise RunFileError(f"{where}: positions {g['positions'].shape} and intact "
                               f"{g['intact'].shape} must be ({n}, 2) and ({b},)")
        if not np.all(np.isfinite(g["positions"])):
            raise RunFileError(f"{where}/positions: not finite")


def run_status(path) -> str:
    """``"done"`` (the run wrote its end), ``"partial"`` (it stopped with a checkpoint to
    resume from) or ``"todo"`` (no file, not a run file, a damaged one, or nothing to
    resume), read from the file's flags alone (not its events).

    Examples:
        >>> import os, tempfile
        >>> run_status(os.path.join(tempfile.mkdtemp(), "none.h5"))
        'todo'
    """
    try:
        f = h5py.File(path, "r", swmr=True)
    except (OSError, FileNotFoundError):
        return "todo"
    with f:
        try:
            if f.get("run") is None or f["run"].attrs.get("schema") != SCHEMA:
                return "todo"
            if int(f["snapshots/end/valid"][0]):
                return "done"
            slots = [int(f[f"checkpoint/{k}/n_events"][0]) for k in ("0", "1")]
        except (KeyError, ValueError, TypeError, IndexError, OSError):
            return "todo"  # a damaged file: nothing to resume from
        return "partial" if max(slots) >= 0 else "todo"


def _read_events(group) -> dict:
    """Every event field; one missing from an older file (solves, factorizations,
    psd_retry) reads as zeros."""
    n = group["eps"].shape[0]
    return {k: group[k][()] if k in group else np.zeros((n,) + FIELDS[k][0], FIELDS[k][1])
            for k in FIELDS}


def _rebuild(tmp, run, protocol, k):
    """Write the run up to its checkpoint (``k`` events) into a fresh file ``tmp``."""
    cp, net = run["checkpoint"], run["network"]
    breaks_keep = run["breaks"]["event"] < k
    f = _create(tmp, net, protocol, None, run["snapshot_strains"])
    f["network"].attrs["spec"] = json.dumps(run["spec"])
    for name in FIELDS:
        d = f["events"][name]
        d.resize(k, axis=0)
        d[...] = run["events"][name][:k]
    for name in BREAK_FIELDS:
        d = f["breaks"][name]
        vals = run["breaks"][name][breaks_keep]
        d.resize(vals.shape[0], axis=0)
        d[...] = vals
    g = f["checkpoint/0"]
    g["positions"][...] = cp["positions"]
    g["intact"][...] = cp["intact"]
    g["break_ratio"][...] = cp["break_ratio"]
    g["velocity"][...] = cp["velocity"]
    g["eps"][0] = cp["eps"]
    g["n_events"][0] = k
    for name, snap in run["snapshots"].items():  # those of the kept events
        if name != "end" and snap["event"] < k:
            _put_snapshot(f[f"snapshots/{name}"], snap["event"], snap["eps"], snap["sigma"],
                          snap["positions"], snap["intact"])
    f.close()


def resume(path, protocol_cls):
    """Reopen a run file for writing from its newest checkpoint.

    Returns ``(writer, state, protocol)``; events after the checkpoint are dropped (they are
    recomputed identically).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> import os, tempfile
        >>> from dnet_jax.scenes import StretchProtocol
        >>> path = os.path.join(tempfile.mkdtemp(), "ring.h5")
        >>> _ = stretch_to_file(ring, StretchProtocol(d_eps=0.05, max_strain=0.5), path)
        >>> writer, state, protocol = resume(path, StretchProtocol)   # from the last checkpoint
        >>> round(float(state.eps), 6), protocol.d_eps
        (0.25, 0.05)
        >>> writer.close()
    """
    from .scenes.stretch import StretchState

    run = read_run(path)
    if run["checkpoint"] is None:
        raise RunFileError(f"{path}: no checkpoint to resume from")
    cp = run["checkpoint"]
    k = cp["n_events"]
    protocol = protocol_cls(**run["protocol"])
    net = run["network"]
    dtype = run["dtype"]
    try:  # the rebuilt file replaces the old one atomically
        with atomic_path(path) as tmp:
            _rebuild(tmp, run, protocol, k)
    except (OSError, RuntimeError) as e:
        raise RunWriteError(f"{path}: could not rebuild the run file to resume it "
                            f"({disk.first_line(e)}); the file is unchanged") from e
    run_net = net.astype(jnp.dtype(dtype))
    state = StretchState(run_net.with_intact(jnp.asarray(cp["intact"])),
                         *(jnp.asarray(cp[k], dtype) for k in ("positions", "eps")),
                         jnp.zeros((), bool),
                         *(jnp.asarray(cp[k], dtype) for k in ("break_ratio", "velocity")))
    writer = RunWriter(path, net, protocol, _file=h5py.File(path, "r+", libver="latest"))
    writer._prev_intact = cp["intact"]
    writer._state = state
    writer.slot = 1  # slot 0 holds the resumed checkpoint
    if k and writer.peak == -np.inf:
        # The stored peak lay in the dropped tail: the recomputed tail will reach it again.
        writer.peak = float(np.max(run["events"]["stress"][:k, 0, 1, 1]))
    if k:
        writer._last = (k - 1, float(run["events"]["eps"][k - 1]),
                        float(run["events"]["stress"][k - 1, 0, 1, 1]), cp["positions"],
                        cp["intact"])
    return writer, state, protocol


def stretch_to_file(net, protocol, path, spec=None, checkpoint_every: int = 20, callback=None,
                    snapshot_strains=(), _resume: bool = False):
    """Run the stretch protocol, writing every event to the run file at ``path``.

    The run uses the dtype of ``net`` (float64 by default; ``net.astype(jnp.float32)`` for
    float32), which is recorded and kept on resume. ``snapshot_strains``: strains at which to
    keep a snapshot besides the peak and the end. With ``_resume`` (see :func:`resume_file`)
    the run continues from the file's checkpoint. Returns the final state.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes import StretchProtocol
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)   # strict, coarse steps

        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "ring.h5")
        >>> state = stretch_to_file(ring, protocol, path)
        >>> run = read_run(path)
        >>> run["events"]["eps"].round(6).tolist(), run["breaks"]["bond"].tolist()
        ([0.05, 0.1, 0.15, 0.2, 0.25], [1])
        >>> run_status(path)
        'done'
    """
    from .scenes.stretch import initial_state, stretch

    with write_lock(path):
        if _resume:
            writer, state, protocol = resume(path, type(protocol))
            history = events_of(read_run(path))
        else:
            writer = RunWriter(path, net, protocol, spec, checkpoint_every,
                               snapshot_strains=snapshot_strains)
            state, history = initial_state(net), []
        writer.every = checkpoint_every

        def record(st, ev, wall):
            writer.write(st, ev, wall)
            if callback is not None:
                callback(st, ev, wall)

        with writer:
            state, _ = stretch(state.network, protocol, state, callback=record,
                               history=history, renew_every=checkpoint_every)
            writer.finish()
    return state


@contextlib.contextmanager
def write_lock(path):
    """Hold ``path + ".lock"`` (an exclusive ``flock``) while a run file is written: a second
    process that starts or resumes the same run file is refused with a `RunFileError` instead
    of writing over the first. The lock dies with its process (a killed run leaves no stale
    lock, only perhaps the empty lock file, which the next writer takes); a run that ends
    removes the file. Where ``fcntl`` is missing (not POSIX) nothing is locked.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "run.h5")
        >>> with write_lock(path):
        ...     with write_lock(path):            # as a second process would
        ...         pass
        Traceback (most recent call last):
        ...
        dnet_jax.runfile.RunFileError: ...run.h5: another process is writing this run file (...)
        >>> os.path.exists(path + ".lock")        # released
        False
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover
        yield
        return
    lock = f"{path}.lock"
    fd = os.open(lock, os.O_CREAT | os.O_RDWR, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        raise RunFileError(f"{path}: another process is writing this run file (it holds "
                           f"{lock})")
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)
        os.close(fd)




def events_of(run: dict) -> list:
    """The events of a run read by :func:`read_run`, as records with `Event`'s field names.

    Examples:
        >>> import numpy as np
        >>> run = {"events": {"eps": np.array([0.1, 0.2]), "broke": np.array([0, 1], "u1")}}
        >>> [(float(e.eps), bool(e.broke)) for e in events_of(run)]
        [(0.1, False), (0.2, True)]
    """
    return event_records(run["events"])


def resume_file(path, protocol_cls=None, checkpoint_every: int = 20, callback=None):
    """Continue a (possibly killed) run in ``path`` to its end; returns the final state.

    A run killed before its first checkpoint (its file holds the network, the protocol and
    perhaps a few events) starts again from the beginning with the file's network, protocol,
    spec and snapshot strains: the same run as the one that was killed.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes import StretchProtocol
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)   # strict, coarse steps

        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "ring.h5")
        >>> _ = stretch_to_file(ring, protocol, path)
        >>> _ = resume_file(path)              # a finished run resumes to itself
        >>> read_run(path)["events"]["eps"].shape
        (5,)
    """
    from .scenes.stretch import StretchProtocol

    cls = protocol_cls or StretchProtocol
    run = read_run(path)
    if run["checkpoint"] is None:
        return stretch_to_file(run["network"], cls(**run["protocol"]), path,
                               spec=run["spec"] or None, checkpoint_every=checkpoint_every,
                               callback=callback, snapshot_strains=run["snapshot_strains"])
    return stretch_to_file(run["network"], cls(**run["protocol"]), path,
                           checkpoint_every=checkpoint_every, callback=callback, _resume=True)
