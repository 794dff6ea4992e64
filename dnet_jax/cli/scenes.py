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
    from ..loading import loading_of
    from ..records.runfile import read_run

    run = read_run(path)
    loading = loading_of(run["protocol"])
    ev = run["events"]
    sig = lambda e: loading.reported(e["stress"][:, 0])
    v = read_run(virgin)["events"] if virgin else None
    ax = plot.cycles(ev["eps"], sig(ev), ev["leg"], None if v is None else v["eps"],
                     None if v is None else sig(v), title=os.path.basename(path))
    _save(ax, f"{stem}_cycles.png")
    return [f"{stem}_cycles.png"]


def _virgin_path(path: str) -> str:
    return os.path.splitext(path)[0] + "_virgin.h5"


def _virgin_run(net, protocol, path: str, spec):
    """The virgin curve: the monotonic stretch of ``net`` by the cycles' protocol into
    ``path``, continued if a run file is there, reused if it is done."""
    from ..records import runfile

    if os.path.exists(path):
        import numpy as np

        run = runfile.read_run(path)
        same = (run["network"].positions.shape == net.positions.shape
                and np.array_equal(np.asarray(run["network"].positions),
                                   np.asarray(net.positions)))
        if run["protocol"] != protocol.saved() or not same:
            raise UsageError(f"{path}: a virgin run of another network or protocol; remove "
                             f"it or give --no-virgin")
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
        ['balance_error', 'broken', 'complete', 'cycle', 'dissipated', 'max_strain']
    """
    from ..scenes.cycle import CycleSettings

    resume = args.resume
    if not resume and args.strains is None:
        raise UsageError("--strains is required (the maximum strain of each cycle, "
                         "increasing), unless --resume")
    if args.max_strain is not None:
        raise UsageError("--max-strain: the last of --strains sets how far a cyclic run goes")
    given, protocol = _protocol_from_args(args)
    if resume and (given or args.preset != "strict" or args.strains is not None
                   or args.min_strain is not None or args.snap_tol is not None):
        raise UsageError("--resume continues a run with its own settings; give no protocol, "
                         "--preset, --strains, --min-strain or --snap-tol options with it")
    settings = None
    if not resume:
        try:
            extra = {k: getattr(args, k) for k in ("min_strain", "snap_tol")
                     if getattr(args, k) is not None}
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
    counts = {"events": 0}

    def progress(state, ev, wall, leg, end):
        counts["events"] += 1
        if sys.stderr.isatty():
            print(f"\rcycle {leg // 2 + 1}/{len(settings.strains)} "
                  f"{'unloading' if leg % 2 else 'loading'}: eps {float(ev.eps):.4f}",
                  end="", file=sys.stderr)

    try:
        cycle_to_file(net, protocol, settings, path, spec=spec, callback=progress,
                      resume=bool(resume))
    except runfile.RunFileError as e:
        raise UsageError(str(e))
    virgin = None
    if not args.no_virgin:
        virgin = _virgin_path(path)
        _virgin_run(net, cycle_protocol(protocol, settings), virgin, spec)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    out = cycle_summary(path, virgin)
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
