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
the writer checks that the file can still grow by ``ROOM`` bytes (`dnet_jax.records.disk.room`); if
not,
it closes the file as a kill would leave it (`dnet_jax.records.disk.abandon`: nothing more is
written)
and raises `RunWriteError`, and the run resumes from its last checkpoint once there is room.
A write that fails inside HDF5 all the same (another process filled the disk between the check
and the write) is reported the same way, but HDF5 may then crash when the process exits.

Modules: `layout` (the schema, the fields and the errors, a fresh file), `status` (`run_status`,
the writer's lock; without JAX, loaded alone by a sweep's table and ``dnet info``), `writer`
(`RunWriter`: events, breaks, snapshots and checkpoints), `reader` (`read_run`, validated on
load) and `resuming` (`stretch_to_file`, `resume_file`, `resume`). The names below load on first use
(`dnet_jax._lazy`).
"""

from ..._lazy import attach as _attach
from .layout import (BREAK_CHUNK, BREAK_FIELDS, EVENT_CHUNK, FIELDS, ROOM, ROOM_METADATA,
                     SCHEMA, RunFileError, RunWriteError)

# errors are named by the public module in tracebacks and pickles (sweep workers)
RunFileError.__module__ = RunWriteError.__module__ = __name__

__getattr__, __dir__, __all__ = _attach(__name__, {
    **{name: ".status:" + name for name in ("run_status", "write_lock", "writer_active",
                                            "live_status")},
    **{name: ".reader:" + name for name in ("events_of", "read_run")},
    **{name: ".resuming:" + name for name in ("resume", "resume_file", "stretch_to_file")},
    "RunWriter": ".writer:RunWriter"}, __path__)
__all__ = [*__all__, "SCHEMA", "FIELDS", "BREAK_FIELDS", "EVENT_CHUNK", "BREAK_CHUNK", "ROOM",
           "ROOM_METADATA", "RunFileError", "RunWriteError"]
