"""Where a run file stands, read without JAX: its flags (`run_status`) and its writer's lock
(`write_lock`, `writer_active`, `live_status`).

A sweep's table and ``dnet info`` ask this of every point, so it needs h5py and the standard
library alone: ``done`` when the run wrote its end, ``partial`` with a checkpoint to resume
from, ``todo`` otherwise, and ``running`` while a process holds the file's lock.
"""

from __future__ import annotations

import contextlib
import os

import h5py

from .layout import SCHEMA, RunFileError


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
    except OSError:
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
        dnet_jax.records.runfile.RunFileError: ...run.h5: another process is writing this run file
        (...)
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


def writer_active(path) -> bool:
    """Whether a process holds the write lock of the run file ``path`` now (`write_lock`):
    the run is being written (running, or resuming). Tests the lock without taking it for
    longer than the test, and creates no lock file.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "run.h5")
        >>> writer_active(path)
        False
        >>> with write_lock(path):
        ...     writer_active(path)
        True
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover
        return False
    try:
        fd = os.open(f"{path}.lock", os.O_RDWR)
    except OSError:  # no lock file: nobody writes
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    finally:
        os.close(fd)


def live_status(path) -> str:
    """`run_status` with ``"running"`` where a process holds the file's write lock now
    (`writer_active`): what ``dnet info`` shows for a run file or a sweep's point.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "run.h5")
        >>> with write_lock(path):
        ...     live_status(path)
        'running'
        >>> live_status(path)
        'todo'
    """
    return "running" if writer_active(path) else run_status(path)
