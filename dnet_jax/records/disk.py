"""Writing files that survive a full disk, a second writer and a kill.

The run files (`dnet_jax.records.runfile`) are written in place, event by event, in HDF5's
single-writer/multiple-reader mode, so that a killed run leaves a readable file. What HDF5
does not survive is a write that fails midway: on a full disk (or past a file-size limit,
``RLIMIT_FSIZE``) it keeps changes in memory that it cannot write, retries them at every
close and, at interpreter exit, crashes. So a run file is never let to meet that write:

- :func:`room` says how many bytes the open file can still grow by (free disk space, less
  what HDF5 allocated and has not yet written, and the file-size limit); the writer checks
  it before every write against what one write can need (``runfile.ROOM``).
- :func:`abandon` closes a file without touching it again, as a kill would leave it: HDF5's
  descriptor is pointed at an anonymous in-memory file first, which takes the last writes.
- :func:`quiet_h5py_deallocs` holds back h5py's per-object tracebacks when a write does
  fail inside HDF5 anyway (another process filled the disk between the check and the
  write); the failure is then reported once, by the caller.

Examples:
    A file closed by `abandon` keeps what was written before and stays readable:

    >>> import h5py, os, tempfile
    >>> from dnet_jax.records import disk
    >>> path = os.path.join(tempfile.mkdtemp(), "f.h5")
    >>> f = h5py.File(path, "w")
    >>> f["x"] = [1.0, 2.0]
    >>> f.flush()
    >>> disk.room(f) > 0
    True
    >>> f["x"][0] = 5.0
    >>> disk.abandon(f)
    >>> bool(f.id.valid)
    False
    >>> h5py.File(path, "r")["x"][()]
    array([5., 2.])
"""

from __future__ import annotations

import contextlib
import os
import sys

try:
    import resource
except ImportError:  # pragma: no cover (not POSIX)
    resource = None


def first_line(e: BaseException) -> str:
    """The first line of an exception's message (HDF5's run over several).

    Examples:
        >>> first_line(OSError("Unable to write" + chr(10) + "(details)"))
        'Unable to write'
        >>> first_line(ValueError())
        'ValueError'
    """
    return str(e).splitlines()[0] if str(e) else type(e).__name__


def _is_h5py_dealloc(exc, obj=None) -> bool:
    return isinstance(exc, RuntimeError) and ("h5py" in repr(obj) or "ref count" in str(exc))


@contextlib.contextmanager
def quiet_h5py_deallocs():
    """Hold back the reports of h5py objects whose release fails: on a full disk HDF5 tries
    to flush each released object of the file, and h5py (Cython) prints a traceback per
    object through ``sys.excepthook`` and ``sys.unraisablehook``. The failure itself is
    reported once, by the caller; every other report still shows.

    Examples:
        >>> import sys
        >>> hooks = sys.excepthook, sys.unraisablehook
        >>> with quiet_h5py_deallocs():
        ...     (sys.excepthook, sys.unraisablehook) != hooks     # filtering hooks installed
        True
        >>> (sys.excepthook, sys.unraisablehook) == hooks        # and restored
        True
    """
    excepthook, unraisablehook = sys.excepthook, sys.unraisablehook

    def quiet_except(kind, value, tb):
        if not _is_h5py_dealloc(value):
            excepthook(kind, value, tb)

    def quiet_unraisable(u):
        if not _is_h5py_dealloc(u.exc_value, u.object):
            unraisablehook(u)

    sys.excepthook, sys.unraisablehook = quiet_except, quiet_unraisable
    try:
        yield
    finally:
        sys.excepthook, sys.unraisablehook = excepthook, unraisablehook


def room(f) -> int:
    """Bytes the open HDF5 file ``f`` can still grow by: the free disk space less what HDF5
    has allocated and not yet written, and the soft file-size limit (RLIMIT_FSIZE) less the
    file's allocated size.

    Examples:
        >>> import h5py, os, tempfile
        >>> f = h5py.File(os.path.join(tempfile.mkdtemp(), "f.h5"), "w")
        >>> room(f) > 0           # free disk space (and any file-size limit) left to grow by
        True
        >>> f.close()
    """
    fd = f.id.get_vfd_handle()
    allocated = f.id.get_filesize()
    st = os.fstat(fd)
    vfs = os.fstatvfs(fd)
    room = vfs.f_bavail * vfs.f_frsize - max(0, allocated - st.st_size)
    if resource is not None:
        soft = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
        if soft != resource.RLIM_INFINITY:
            room = min(room, soft - allocated)
    return int(room)


@contextlib.contextmanager
def file_size_unlimited():
    """Lift the soft file-size limit to the hard one for a moment (POSIX; else nothing).

    Examples:
        >>> import resource
        >>> with file_size_unlimited():
        ...     soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
        ...     soft == hard
        True
    """
    try:
        limits = resource.getrlimit(resource.RLIMIT_FSIZE)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limits[1], limits[1]))
    except (AttributeError, OSError, ValueError):  # (AttributeError: no resource module)
        yield
        return
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)


def abandon(f) -> None:
    """Close the open h5py file ``f`` without writing to it again.

    HDF5 may hold changes it cannot write (and retries them at every close and at exit,
    where it crashes), so its descriptor is first pointed at an anonymous in-memory file,
    which takes those writes. What is on disk stays as the last completed write left it
    (like a kill at that moment). Nothing is raised.

    Examples:
        >>> import h5py, os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "f.h5")
        >>> f = h5py.File(path, "w")
        >>> f["x"] = [1.0]
        >>> f.flush()                            # (what was never flushed is not kept)
        >>> abandon(f)                           # closed, nothing raised
        >>> bool(f.id.valid), h5py.File(path, "r")["x"][()].tolist()
        (False, [1.0])
    """
    with contextlib.suppress(OSError, RuntimeError, ValueError, AttributeError):
        fd = f.id.get_vfd_handle()
        sink = os.memfd_create("dnet-abandoned-file")  # Linux
        os.dup2(sink, fd)
        os.close(sink)
    with file_size_unlimited(), contextlib.suppress(OSError, RuntimeError):
        f.close()  # (a file-size limit would stop the sink too)
