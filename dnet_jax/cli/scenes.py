"""The ``dnet`` subcommands of the scenes beyond the stretch to failure: ``cycle`` (cyclic
loading). Each checks its arguments before any work, runs its scene into a run file
(resumable with ``--resume``) and prints its summary."""

from __future__ import annotations

import os
import sys
import time

from .common import UsageError, _emit, _read, _save, _setup_jax
from .networks import run_backend
from .runs import _fire_backend, _note_fire_step, _protocol_from_args


def plot_run_cycles(path: str, virgin: str | None, stem: str) -> list[str]:
    """The loops of a cyclic run file over its virgin curve (`plot.cycles`), saved as
    ``{stem}_cycles.png``."""
    import matplotlib
    matplotlib.use("Agg")

    from .. import plot
    from ..records.runfile import read_run

    ax = plot.cycle_run(read_run(path), read_run(virgin) if virgin else None,
                        title=os.path.basename(path))
    _save(ax, f"{stem}_cycles.png")
    return [f"{stem}_cycles.png"]


def _virgin_path(path: str) -> str:
    return os.path.splitext(path)[0] + "_virgin.h5"


def _check_virgin(net, protocol, path: str) -> bool:
    """Whether a virgin run file is at ``path`` (a `UsageError` if it is of another network
    or protocol): checked before the cyclic run starts."""
    import numpy as np

    from ..records import runfile

    if not os.path.exists(path):
        return False
    try:
        run = runfile.read_run(path)
    except runfile.RunFileError as e:
        raise UsageError(f"{path}: {e}; remove it or give --no-virgin")
    a, b = run["network"], net
    same = all(np.shape(getattr(a, k)) == np.shape(getattr(b, k)) and np.array_equal(
        np.asarray(getattr(a, k)), np.asarray(getattr(b, k)))
        for k in ("positions", "box", "bonds", "l0", "mu", "lam", "kind"))
    from ..io import spec_dict
    from ..scenes.protocol import saved_protocol
    if run["protocol"] != saved_protocol(spec_dict(protocol)) or not same:  # as files store it
        raise UsageError(f"{path}: a virgin run of another network or protocol; remove it or "
                         f"give --no-virgin")
    return True


def _virgin_run(net, protocol, path: str, spec, exists: bool):
    """The virgin curve: the monotonic stretch of ``net`` by the cycles' protocol into
    ``path``, continued if a run file is there, reused if it is done."""
    from ..records import runfile

    if exists:
        if runfile.run_status(path) != "done":
            runfile.resume_file(path)
        return
    runfile.stretch_to_file(net, protocol, path, spec=spec)


def cmd_cycle(args) -> int:
    """``dnet cycle``: load a network to each strain in turn, unload it to zero stress, reload.

    Examples:
        The stored 400-node double network (`dnet_jax.toy`) to 0.2 and 0.3 in steps of 0.01:

        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.cli import call
        >>> out = os.path.join(tempfile.mkdtemp(), "cyc.h5")
        >>> rc, res = call(["cycle", toy.NETWORK_FILES["double"], "--strains", "0.2", "0.3",
        ...                 "--d-eps", "0.01", "-o", out, "--no-plots", "--json"])
        >>> rc, res["stop_reason"], [c["max_strain"] for c in res["cycles"]]
        (0, 'done', [0.2, 0.3])
        >>> sorted(res["cycles"][0])[:6]
        ['balance_error', 'broken', 'broken_by_kind', 'complete', 'cycle', 'dissipated']
    """
    from ..scenes.cycle import CycleSettings

    resume = args.resume
    if not resume and args.strains is None:
        raise UsageError("--strains is required (the maximum strain of each cycle, "
                         "increasing), unless --resume")
    given, protocol = _protocol_from_args(args)
    if resume and (given or args.preset != "strict" or args.strains is not None
                   or args.min_strain is not None):
        raise UsageError("--resume continues a run with its own settings; give no protocol, "
                         "--preset, --strains or --min-strain options with it")
    if args.snap_tol is not None and not 0 < args.snap_tol < 1:
        raise UsageError(f"--snap-tol must lie in (0, 1), got {args.snap_tol}")
    settings = None
    if not resume:
        try:
            extra = {k: getattr(args, k) for k in ("min_strain",) if getattr(args, k) is not None}
            settings = CycleSettings(args.strains, **extra)
        except ValueError as e:
            raise UsageError(f"--{str(e).replace('_', '-')}")
        if not protocol.minimiser.name == "fire":
            raise UsageError("dnet cycle runs the FIRE minimiser (--minimiser fire)")
        backend = _fire_backend(args, protocol.minimiser.name, "float64")
        if backend:
            protocol = protocol.with_fire_step(backend.get("fire_step", "auto"),
                                               backend.get("fire_threads", 1))
        if os.path.splitext(args.output)[1].lower() not in (".h5", ".hdf5"):
            raise UsageError(f"-o/--output must end in .h5, got {args.output!r}")
        if not args.network_file:
            raise UsageError("a network file is required (make one with dnet generate)")
        _setup_jax()  # float64 arrays from the file
        net, meta = _read(args.network_file)
        import jax.numpy as jnp
        net = net.astype(jnp.float64)
    else:
        if not os.path.exists(resume):
            raise UsageError(f"--resume: no such file {resume!r}")
    _setup_jax()
    from ..records import runfile
    from ..scenes.cycle import cycle_protocol
    from ..scenes.cycle_files import cycle_summary, cycle_to_file

    if resume:
        try:
            old = runfile.read_run(resume)
        except runfile.RunFileError as e:
            raise UsageError(f"--resume: {e}")
        if old["scene"].get("name") != "cycle":
            raise UsageError(f"--resume: {resume} is a {old['scene'].get('name')} run; "
                             f"continue it with dnet {old['scene'].get('name')} --resume")
        net, spec, path = old["network"], old["spec"] or None, resume
        settings = CycleSettings.from_saved(old["scene"])
        from ..records.runfile.resuming import protocol_of
        protocol = protocol_of(old, type(protocol))
    else:
        spec, path = meta.get("spec") or None, args.output
        _note_fire_step(protocol, "float64")
    t0 = time.perf_counter()

    def progress(state, ev, wall, leg, end):
        if sys.stderr.isatty():
            print(f"\rcycle {leg // 2 + 1}/{len(settings.strains)} "
                  f"{'unloading' if leg % 2 else 'loading'}: eps {float(ev.eps):.4f}",
                  end="", file=sys.stderr)

    virgin = None if args.no_virgin else _virgin_path(path)
    virgin_there = virgin is not None and _check_virgin(net, cycle_protocol(protocol, settings),
                                                        virgin)
    try:
        cycle_to_file(net, protocol, settings, path, spec=spec, callback=progress,
                      resume=bool(resume))
    except runfile.RunFileError as e:
        raise UsageError(str(e))
    if virgin is not None:
        _virgin_run(net, cycle_protocol(protocol, settings), virgin, spec, virgin_there)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    out = cycle_summary(path, virgin, **({} if args.snap_tol is None else
                                         {"snap_tol": args.snap_tol}))
    out.update({"output": path, "virgin": virgin, "command_wall_s": time.perf_counter() - t0,
                **run_backend(path)})
    if not args.no_plots:
        out["plots"] = plot_run_cycles(path, virgin, os.path.splitext(path)[0])
    lines = [f"stop_reason = {out['stop_reason']}, events = {out['events']}, wrote {path}"]
    lines += [f"cycle {c['cycle'] + 1}: max_strain {c['max_strain']}, work {c['work']:.4g}, "
              f"dissipated {c['dissipated']:.4g}, snaps {c['snaps']:.3g}, residual_strain "
              f"{c['residual_strain']}, reload_modulus {c['reload_modulus']}, rejoins "
              f"{c['rejoins']}" for c in out["cycles"]]
    _emit(args, out, lines)
    return 0
