"""Running a stretch into a run file, and continuing one: `stretch_to_file`, `resume_file`,
`resume` (the newest checkpoint, copied into a fresh file that replaces the old one
atomically), holding the writer's lock (`status.write_lock`: one writer per file).
"""

from __future__ import annotations

import json

import h5py
import jax.numpy as jnp
import numpy as np

from .. import disk
from ...io import atomic_path
from .layout import BREAK_FIELDS, FIELDS, RunFileError, RunWriteError, _create, _put_snapshot
from .reader import events_of, read_run
from .status import run_status, write_lock, writer_active  # noqa: F401 (re-exported)
from .writer import RunWriter


def _rebuild(tmp, run, protocol, k):
    """Write the run up to its checkpoint (``k`` events) into a fresh file ``tmp``."""
    cp, net = run["checkpoint"], run["network"]
    breaks_keep = run["breaks"]["event"] < k
    f = _create(tmp, net, protocol, None, run["snapshot_strains"], run.get("scene"),
                run.get("legs", 0))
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


def protocol_of(run: dict, protocol_cls, fire_step: str | None = None,
                fire_threads: int | None = None):
    """The protocol a run file ran (`read_run`'s dict), with the FIRE step it ran its
    relaxations by (its ``backend``; a file from before the compiled step ran XLA), unless
    ``fire_step`` / ``fire_threads`` say otherwise.

    Examples:
        >>> from dnet_jax.scenes import StretchProtocol
        >>> run = {"protocol": StretchProtocol(d_eps=0.05).saved(), "backend": {}}
        >>> protocol_of(run, StretchProtocol).backend()      # an older file: it ran XLA
        {'fire_step': 'xla', 'fire_threads': 1}
    """
    protocol = protocol_cls.from_saved(run["protocol"])
    step = fire_step or run["backend"].get("fire_step", "xla")
    threads = fire_threads or run["backend"].get("fire_threads", 1)
    if protocol.minimiser.name == "fire":
        protocol = protocol.with_fire_step(step, threads)
    return protocol


def resume(path, protocol_cls, protocol=None):
    """Reopen a run file for writing from its newest checkpoint.

    Returns ``(writer, state, protocol)``; events after the checkpoint are dropped (they are
    recomputed identically). ``protocol`` (default: the file's, with its FIRE step:
    :func:`protocol_of`) is what the run goes on with; the rebuilt file records its backend.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> import os, tempfile
        >>> from dnet_jax.scenes import StretchProtocol
        >>> path = os.path.join(tempfile.mkdtemp(), "ring.h5")
        >>> _ = stretch_to_file(ring, StretchProtocol(d_eps=0.05, max_strain=0.5), path)
        >>> writer, state, protocol = resume(path, StretchProtocol)   # from the last checkpoint
        >>> round(float(state.eps), 6), protocol.stepping.d_eps
        (0.25, 0.05)
        >>> writer.close()
    """
    from ...scenes.stretch import StretchState

    run = read_run(path)
    if run["checkpoint"] is None:
        raise RunFileError(f"{path}: no checkpoint to resume from")
    cp = run["checkpoint"]
    k = cp["n_events"]
    protocol = protocol_of(run, protocol_cls) if protocol is None else protocol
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
        writer.peak = float(np.max(writer.loading.reported(run["events"]["stress"][:k, 0])))
    if k:
        writer._last = (k - 1, float(run["events"]["eps"][k - 1]),
                        float(writer.loading.reported(run["events"]["stress"][k - 1, 0])),
                        cp["positions"], cp["intact"])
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
        >>> from dnet_jax.records.runfile import run_status
        >>> run = read_run(path)
        >>> run["events"]["eps"].round(6).tolist(), run["breaks"]["bond"].tolist()
        ([0.05, 0.1, 0.15, 0.2, 0.25], [1])
        >>> run_status(path)
        'done'
    """
    from ...scenes.stretch import initial_state, stretch

    with write_lock(path):
        if _resume:
            writer, state, protocol = resume(path, type(protocol), protocol)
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


def resume_file(path, protocol_cls=None, checkpoint_every: int = 20, callback=None,
                fire_step: str | None = None, fire_threads: int | None = None):
    """Continue a (possibly killed) run in ``path`` to its end; returns the final state.

    A run killed before its first checkpoint (its file holds the network, the protocol and
    perhaps a few events) starts again from the beginning with the file's network, protocol,
    spec and snapshot strains: the same run as the one that was killed. It runs its FIRE steps
    as the file says it ran them (its ``backend``: the step and the threads), so that it
    continues bit for bit; ``fire_step`` / ``fire_threads`` change that (a machine without a
    C++ compiler must go on with ``fire_step="xla"``: the same run to round-off).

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
    from ...scenes.stretch import StretchProtocol

    cls = protocol_cls or StretchProtocol
    run = read_run(path)
    scene = run["scene"].get("name", "stretch")
    if scene != "stretch":
        raise RunFileError(f"{path}: a {scene} run, not a stretch; continue it with its own "
                           f"scene (dnet {scene} --resume)")
    protocol = protocol_of(run, cls, fire_step, fire_threads)
    if run["checkpoint"] is None:
        return stretch_to_file(run["network"], protocol, path,
                               spec=run["spec"] or None, checkpoint_every=checkpoint_every,
                               callback=callback, snapshot_strains=run["snapshot_strains"])
    return stretch_to_file(run["network"], protocol, path,
                           checkpoint_every=checkpoint_every, callback=callback, _resume=True)
