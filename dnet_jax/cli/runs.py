"""The ``dnet`` subcommands that run the physics: ``stretch`` (one run file, quasistatic or at a
finite rate) and ``sweep`` (a sweep directory). Each checks its arguments before any work, calls the
library and writes its output atomically (`cli.common`); the parser that reaches them is in
``cli/__init__.py``, the commands on single files in `cli.networks`."""

from __future__ import annotations

import contextlib
import os
import sys
import time

import numpy as np

from .common import UsageError, _emit, _read, _setup_jax

from .networks import _spec_from_args, plot_run, run_backend


def _summary(path, wall_s) -> tuple[dict, set]:
    """The run's summary row (`analysis.summarise`) with the command's wall time (compilation
    included), and the names of its parameter columns (spec and protocol)."""
    from ..analysis.summary import summarise
    from ..records.run import load_run
    run = load_run(path)
    out = summarise(run)
    out["command_wall_s"] = wall_s
    out.update(run_backend(path))  # how its FIRE steps ran (`StretchProtocol.backend`)
    return out, set(run.spec) | set(run.protocol)


PROTOCOL_OPTIONS = ("d_eps", "force_tol", "root_tol", "root_method", "cascade", "max_strain",
                    "warm_start", "max_skip", "minimiser", "locate", "factor", "handoff",
                    "handoff_margin", "cascade_minimiser", "cascade_factor_limit", "fire_alpha",
                    "overdamped_scheme", "overdamped_atol", "cascade_coarse_tol",
                    "cascade_coarse_margin")


def _protocol_from_args(args):
    """``(options given, StretchProtocol)`` from ``--preset`` and the protocol options."""
    from ..scenes.stretch import check_precision, preset
    given = {k: getattr(args, k) for k in PROTOCOL_OPTIONS if getattr(args, k) is not None}
    try:
        protocol = preset(args.preset, **given)
        check_precision(protocol, args.dtype)
    except ValueError as e:
        raise UsageError(str(e))
    return given, protocol


RATE_OPTIONS = ("d_eps", "max_strain")
QUASISTATIC_ONLY = (set(PROTOCOL_OPTIONS) - set(RATE_OPTIONS)) | {
    "max_fire_steps", "max_root_trials", "renew_cg", "low_rank", "cholmod", "fire_step",
    "fire_threads", "solves", "factorizations", "psd_retries"}
"""Summary keys a finite-rate run leaves out: settings and counts of the quasistatic
relaxations that its dynamics replaces."""
"""The protocol options a finite-rate stretch uses (the recording interval, the end); the
others set the quasistatic minimiser, root finding and cascades, which the dynamics replaces."""


def _rate_settings(args, given: dict):
    """`scenes.rate.RateSettings` from ``--rate`` (None without it), the protocol options it
    cannot use refused."""
    if args.rate is None:
        return None
    from ..scenes.rate import RateSettings
    unused = sorted(set(given) - set(RATE_OPTIONS))
    if unused or args.preset != "strict":
        names = [f"--{k.replace('_', '-')}" for k in unused] or [f"--preset {args.preset}"]
        raise UsageError(f"{', '.join(names)}: not used by a finite-rate stretch (--rate), "
                         f"whose dynamics replaces the quasistatic relaxations; it takes "
                         f"--d-eps (the recording interval) and --max-strain")
    if args.resume:
        raise UsageError("--resume continues a run with its own settings; give no --rate")
    try:
        return RateSettings(rate=args.rate, **({} if args.rate_atol is None
                                               else {"atol": args.rate_atol}))
    except ValueError as e:
        raise UsageError(f"--{str(e).replace('atol', 'rate_atol').replace('_', '-')}")


def _fire_backend(args, minimiser: str, dtype: str, ran: str | None = None) -> dict:
    """``{"fire_step", "fire_threads"}`` from ``--fire-step`` and ``--threads`` (those given;
    empty if neither), checked against the run's minimiser and dtype (a resumed run's own, and
    ``ran``, the FIRE step its file says it ran): the compiled step runs FIRE in float64 on a
    CPU and needs its library to build here."""
    if args.fire_step is None and ran == "compiled":  # a resumed run goes on as it ran
        from .. import native
        if not native.available():
            raise UsageError(f"--resume: {args.resume} ran with the compiled FIRE step, which "
                             f"cannot build here ({native.reason()}); resume with --fire-step "
                             f"xla (the same run to round-off)")
    out = {}
    if args.fire_step is not None:
        out["fire_step"] = args.fire_step
    if args.threads is not None:
        if not 1 <= args.threads <= 64:
            raise UsageError(f"--threads must lie in [1, 64], got {args.threads}")
        out["fire_threads"] = args.threads
    if not out:
        return out
    if minimiser != "fire":
        raise UsageError(f"--fire-step and --threads are FIRE's; the minimiser is {minimiser!r}")
    if args.fire_step == "xla" and args.threads not in (None, 1):
        raise UsageError("--threads is for --fire-step compiled or auto")
    if args.fire_step == "compiled":
        if dtype != "float64":
            raise UsageError(f"--fire-step compiled runs in float64 only, the run is {dtype}; "
                             f"use --fire-step xla")
        from .. import native
        if not native.available():
            raise UsageError(f"--fire-step compiled: {native.reason()}")
    return out


def _note_fire_step(protocol, dtype: str) -> None:
    """One line on stderr where the default FIRE step cannot be the compiled one on a CPU in
    float64 (no C++ compiler, a failed build): the run goes on by jax-md's, and says why."""
    import jax

    from ..minimise.fire import resolved_step
    fire = protocol.minimiser.fire
    if (fire.step == "auto" and dtype == "float64" and jax.default_backend() == "cpu"
            and resolved_step(fire, dtype) == "xla"):
        from .. import native
        print(f"note: FIRE runs by jax-md's step, not the compiled one (about 2x slower at "
              f"large sizes): {native.reason()}", file=sys.stderr)


def cmd_stretch(args) -> int:
    """``dnet stretch``: stretch a network to failure into a run file (or resume one).

    Examples:
        The ring of `dnet_jax.toy` stretched in coarse steps: its weak bond (threshold 0.2) is
        found over threshold at eps = 0.25 and the open chain carries nothing after.

        >>> import os, tempfile
        >>> from dnet_jax import io, toy
        >>> from dnet_jax.cli import call
        >>> folder = tempfile.mkdtemp()
        >>> io.save_network(os.path.join(folder, "ring.h5"), toy.ring())
        >>> rc, out = call(["stretch", os.path.join(folder, "ring.h5"), "-o",
        ...                os.path.join(folder, "run.h5"), "--d-eps", "0.05", "--max-strain", "0.5",
        ...                "--json"])
        >>> rc, out["eps_star"], out["broken_sacrificial"], out["stop_reason"]
        (0, 0.2, 1, 'stress_drop')
        >>> sorted(os.path.basename(p) for p in out["plots"])   # the run's figures
        ['run_cascades.png', 'run_end.png', 'run_peak.png', 'run_stress_strain.png']
    """
    given, protocol = _protocol_from_args(args)
    rate = _rate_settings(args, given)
    backend = {}
    if not args.resume:
        backend = _fire_backend(args, protocol.minimiser.name, args.dtype)
        if backend:
            protocol = protocol.with_fire_step(backend.get("fire_step", "auto"),
                                               backend.get("fire_threads", 1))
    strains = sorted(set(args.snapshot_strain or []))
    if any(not 0 < x <= protocol.stop.max_strain for x in strains):
        raise UsageError(f"--snapshot-strain must lie in (0, max_strain = "
                         f"{protocol.stop.max_strain:g}], got {strains}")
    if args.resume and (given or args.preset != "strict" or args.dtype != "float64" or strains):
        raise UsageError("--resume continues a run with its own settings; give no protocol, "
                         "--preset, --dtype or --snapshot-strain options with it")
    if os.path.splitext(args.output)[1].lower() not in (".h5", ".hdf5"):
        raise UsageError(f"-o/--output must end in .h5, got {args.output!r}")
    spec = None if (args.network_file or args.resume) else _spec_from_args(args)
    _setup_jax()
    _note_fire_step(protocol, args.dtype)
    from tqdm import tqdm

    from ..records import runfile
    if args.resume:  # every input is checked before the progress bar appears
        if not os.path.exists(args.resume):
            raise UsageError(f"--resume: no such file {args.resume!r}")
        try:  # (a run killed before its first checkpoint starts again from its start)
            old = runfile.read_run(args.resume)
        except runfile.RunFileError as e:
            raise UsageError(f"--resume: {e}")
        backend = _fire_backend(args, old["protocol"].get("minimiser", "fire"), old["dtype"],
                                ran=old["backend"].get("fire_step"))
    elif args.network_file:
        net, meta = _read(args.network_file)
        spec = meta.get("spec") or None   # the file's generation spec: the run's row names it
    else:
        from ..generate import build
        try:
            net, _ = build(spec)
        except ValueError as e:  # e.g. a z_m above the undiluted coordination
            raise UsageError(str(e))
    tty = sys.stderr.isatty()
    bar = tqdm(total=round(protocol.stop.max_strain, 6), unit="strain", file=sys.stderr,
               mininterval=0.2 if tty else 10.0, disable=args.json and not tty, bar_format=(
                   "{l_bar}{bar}| eps {n:.3f}/{total:.2f} [{elapsed}<{remaining}{postfix}]"))
    t0 = time.perf_counter()
    counts = {"events": 0}

    def progress(state, ev, wall):
        counts["events"] += 1
        bar.n = round(float(ev.eps), 6)
        sigma = float(protocol.loading.reported(np.asarray(ev.stress))[0])
        bar.set_postfix_str(f"stress {sigma:.4f}, intact S/M "
                            f"{int(ev.n_intact[0])}/{int(ev.n_intact[1])}, "
                            f"{counts['events'] / (time.perf_counter() - t0):.0f} ev/s",
                            refresh=False)
        bar.update(0)  # redraws at most every mininterval

    if args.resume:
        try:
            if old["scene"].get("name") == "rate":
                from ..scenes.rate import resume_rate_file
                resume_rate_file(args.resume, callback=progress)
            else:
                runfile.resume_file(args.resume, callback=progress, **backend)
        except runfile.RunFileError as e:
            bar.close()
            raise UsageError(str(e))
        path = args.resume
    else:
        import jax.numpy as jnp
        path = args.output
        try:
            if rate is not None:
                from ..scenes.rate import rate_to_file
                rate_to_file(net.astype(jnp.dtype(args.dtype)), protocol, rate, path,
                             spec=spec, callback=progress)
            else:
                runfile.stretch_to_file(net.astype(jnp.dtype(args.dtype)), protocol, path,
                                        spec=spec, callback=progress, snapshot_strains=strains)
        except runfile.RunFileError as e:  # another process is writing the same file
            bar.close()
            raise UsageError(str(e))
    bar.close()
    out, params = _summary(path, time.perf_counter() - t0)
    out["output"] = path
    scene = runfile.read_run(path)["scene"]
    if scene.get("name") == "rate":  # the quasistatic settings it did not use left out
        out = {k: v for k, v in out.items() if k not in QUASISTATIC_ONLY}
        params -= QUASISTATIC_ONLY
        out.update(rate=scene["rate"], rate_atol=scene["atol"])
    if not args.no_plots:
        out["plots"] = plot_run(path, os.path.splitext(path)[0])
    _emit(args, out, [f"{k} = {v}" for k, v in out.items() if k not in params])
    return 0


def _sweep_definition(args):
    """``(grid, fixed spec fields, seeds, protocol)`` from a TOML file and the options; a
    parameter given in both is an error."""
    from .. import sweep
    grid, fixed, seeds, proto = {}, {}, None, {}
    if args.sweep_file:
        try:
            import tomllib
        except ImportError:  # Python 3.10
            raise UsageError("a sweep file needs Python >= 3.11 (tomllib); give the grid as "
                             "options instead")
        try:
            with open(args.sweep_file, "rb") as f:
                doc = tomllib.load(f)
        except FileNotFoundError:
            raise UsageError(f"{args.sweep_file}: no such sweep file")
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise UsageError(f"{args.sweep_file}: {e}")
        except UnicodeDecodeError:
            raise UsageError(f"{args.sweep_file}: not a TOML sweep file (not UTF-8 text)")
        unknown = sorted(set(doc) - {"grid", "network", "seeds", "protocol"})
        if unknown:
            raise UsageError(f"{args.sweep_file}: unknown section(s) {unknown}; allowed: grid, "
                             f"network, seeds, protocol")
        grid = {k: list(v) if isinstance(v, list) else [v] for k, v in doc.get("grid", {}).items()}
        fixed = dict(doc.get("network", {}))
        seeds = doc.get("seeds")
        proto = dict(doc.get("protocol", {}))
    for axis in sweep.AXES:
        values = getattr(args, f"grid_{axis}")
        if values is not None:
            if axis in grid or axis in fixed:
                raise UsageError(f"--{axis.replace('_', '-')}: also given in {args.sweep_file}")
            grid[axis] = values
    if args.seeds is not None:
        if seeds is not None:
            raise UsageError(f"--seeds: also given in {args.sweep_file}")
        seeds = args.seeds
    try:
        seeds = sweep.parse_seeds(",".join(map(str, seeds)) if isinstance(seeds, list)
                                  else "0" if seeds is None else seeds)
    except sweep.SweepError as e:
        raise UsageError(str(e))
    for k, v in proto.items():  # the file's protocol options, unless given on the command line
        if k == "preset":
            args.preset = v if args.preset is None else args.preset
        elif k not in PROTOCOL_OPTIONS:
            raise UsageError(f"{args.sweep_file}: unknown protocol option {k!r}; allowed: "
                             f"preset, {', '.join(PROTOCOL_OPTIONS)}")
        elif getattr(args, k) is None:
            setattr(args, k, v)
    args.preset = args.preset or "strict"
    return grid, fixed, seeds, _protocol_from_args(args)[1]


def cmd_sweep(args) -> int:
    """``dnet sweep``: run a grid of networks and protocols into a sweep directory.

    Examples:
        Two thresholds of one small generated network (``N_M = 144``), stretched in coarse steps
        to eps = 0.3, in this process (``--workers 0``):

        >>> import os, tempfile
        >>> from dnet_jax.cli import call
        >>> out_dir = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> rc, out = call(["sweep", "--n-matrix", "144", "--lam-m", "2", "3", "--d-eps", "0.05",
        ...                "--max-strain", "0.3", "--workers", "0", "-o", out_dir, "--json"])
        >>> rc, out["points"], out["done"], out["failed"]
        (0, 2, 2, 0)
        >>> sorted(os.listdir(out_dir))
        ['manifest.json', 'networks', 'runs', 'summary.csv']
    """
    from .. import sweep
    from ..sweep import workers
    from ..io import spec_dict
    grid, fixed, seeds, protocol = _sweep_definition(args)
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers must be >= 0, got {args.workers}")
    if args.batch < 0:
        raise UsageError(f"--batch must be >= 0, got {args.batch}")
    if args.batch and not protocol.minimiser.batchable:
        raise UsageError("--batch runs the FIRE minimiser only (--minimiser fire)")
    progress = not args.json or sys.stderr.isatty()
    with contextlib.ExitStack() as stack:
        try:
            points = sweep.grid_points(grid, seeds, fixed)
            executor = None
            if args.scheduler:  # connect (or start the local cluster) before writing
                executor = stack.enter_context(workers.dask_executor(args.scheduler,
                                                                     args.workers))
            manifest = sweep.open_sweep(args.output, spec_dict(protocol), points)
        except sweep.SweepError as e:
            raise UsageError(str(e))
        _setup_jax()
        t0 = time.perf_counter()
        rows = sweep.run_sweep(args.output, manifest, workers=args.workers,
                               progress=progress, executor=executor, batch=args.batch)
    failed = [r for r in rows if r["status"] == "failed"]
    stalled = sum(r["status"] == "stalled" for r in rows)
    out = {"points": len(rows), "done": len(rows) - len(failed) - stalled, "stalled": stalled,
           "failed": len(failed),
           "table": os.path.join(args.output, "summary.csv"),
           "wall_s": time.perf_counter() - t0,
           "errors": {r["point"]: r["error"] for r in failed}}
    _emit(args, out, [f"{k} = {v}" for k, v in out.items() if k != "errors"]
          + [f"failed {p}: {e}" for p, e in out["errors"].items()])
    return 1 if failed else 0
