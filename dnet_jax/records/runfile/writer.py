"""`RunWriter`: appends events and breaks to a run file and checkpoints the stretch state in two
alternating slots (see `dnet_jax.records.runfile` for the layout and the crash safety).
"""

from __future__ import annotations

import contextlib
import gc
import json
import traceback

import h5py
import numpy as np

from .. import disk
from ...io import atomic_path, spec_dict
from ...loading import loading_of
from .layout import (EVENT_CHUNK, BREAK_FIELDS, FIELDS, ROOM, SCENE_FIELDS, RunWriteError,
                     _create, _put_snapshot, _snapshot_name, leg_snapshot)


def new_breaks(prev_intact, state, event_index: int) -> dict:
    """The rows of ``breaks`` for the bonds intact in ``prev_intact`` and broken in
    ``state`` (a `StretchState` after event ``event_index``).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes.stretch import initial_state
        >>> state = initial_state(ring.with_intact(np.array([True, False, True])))
        >>> rows = new_breaks(np.ones(3, bool), state, event_index=4)
        >>> rows["bond"].tolist(), rows["event"].tolist(), rows["kind"].tolist()
        ([1], [4], [0])
    """
    intact = np.asarray(state.network.intact)
    new = np.flatnonzero(np.asarray(prev_intact) & ~intact)
    return {"event": np.full(new.size, event_index, np.int64), "bond": new.astype(np.int64),
            "kind": np.asarray(state.network.kind)[new].astype(np.int8),
            "ratio": np.asarray(state.break_ratio)[new].astype(np.float64)}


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
        >>> from dnet_jax.records.runfile import read_run, run_status
        >>> run_status(path), read_run(path)["protocol"]["d_eps"]
        ('todo', 0.001)
    """

    def __init__(self, path, net, protocol, spec=None, checkpoint_every: int = 20, _file=None,
                 snapshot_strains=(), scene=None, legs: int = 0):
        self.path = path
        self.loading = loading_of(spec_dict(protocol))
        if _file is None:  # the header is complete before the file appears at ``path``
            try:
                with atomic_path(path) as tmp:
                    _create(tmp, net, protocol, spec, snapshot_strains, scene, legs).close()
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
        self.legs = int(self.f["run"].attrs.get("legs", 0))  # leg-end snapshots kept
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

    def write(self, state, event, wall_s=0.0, leg: int = 0, leg_end: bool = False):
        """Record ``event`` (and ``state``, the state after it); ``leg`` and ``leg_end``:
        where it lies on the scene's path (`layout.SCENE_FIELDS`)."""
        if self.failed is not None:
            raise self.failed
        self._write(state, event, wall_s, leg, leg_end)

    def _write(self, state, event, wall_s, leg=0, leg_end=False):
        scene = {"wall_s": np.float64(wall_s), "leg": np.int32(leg),
                 "leg_end": np.uint8(bool(leg_end))}
        self._rows.append({name: scene[name] if name in SCENE_FIELDS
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
        sig = float(self.loading.reported(np.asarray(event.stress))[0])
        snap = (self.n - 1, float(event.eps), sig, state.positions, state.network.intact)
        if sig > self.peak:
            self.peak = sig
            self._snaps["peak"] = snap
        for x in self.targets:
            if float(event.eps) >= x and x not in self._taken:
                self._taken.add(x)
                self._snaps[_snapshot_name(x)] = snap
        if leg_end and leg < self.legs:
            self._snaps[leg_snapshot(leg)] = snap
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
