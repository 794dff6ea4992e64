"""The ``dnet`` command line: generate, info, modulus, convert, stretch, sweep, propagator, plot.

Each subcommand parses and checks its arguments, builds a spec, calls the library and writes
its output atomically. Bad arguments give a one-line error naming the parameter and the allowed
range, exit status 2 and no output file. ``--json`` prints one JSON object on stdout and nothing
else there (progress and warnings go to stderr).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import time

# The names of scenes.stretch.PRESETS (not imported here, so that --help stays fast).
PRESET_NAMES = ("strict", "fast", "accurate", "newton")


class UsageError(Exception):
    """Bad user input: reported in one line, exit status 2."""


def _float(name):
    def parse(text):
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}")
        if not math.isfinite(v):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text!r}")
        return v
    return parse


def _int(name):
    def parse(text):
        try:
            return int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}")
    return parse


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise UsageError(message)


def _setup_jax():
    import jax
    jax.config.update("jax_enable_x64", True)


def _jsonable(x):
    """NaN and infinities become null: strict JSON has no such numbers."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def _emit(args, obj: dict, text_lines: list[str]):
    if args.json:
        print(json.dumps(_jsonable(obj), default=float))
    else:
        print("\n".join(text_lines))


def _info_dict(net, meta) -> dict:
    import numpy as np

    from .network import coordination
    box = np.asarray(net.box)
    c = coordination(net)
    out = {"nodes": int(np.asarray(net.node_valid).sum()),
           "bonds": int(np.asarray(net.bond_valid).sum()),
           "bonds_intact": int(np.asarray(net.active).sum()),
           "box": [[float(x) for x in row] for row in box]}
    out.update(c)
    if "n_nodes_s" in c and "n_nodes_m" in c and c["n_nodes_s"] > 0:
        out["M_effective"] = math.sqrt(c["n_nodes_m"] / c["n_nodes_s"])
    spec = meta.get("spec") or {}
    if spec:
        out["spec"] = spec
    return out


def _spec_from_args(args):
    """The `NetworkSpec` of the generation options, checked (a UsageError names the parameter)."""
    from .generate import NetworkSpec
    try:
        return NetworkSpec(network=args.network, n_matrix=args.n_matrix, M=args.M,
                           mu_s=args.mu_s, lam_s=args.lam_s, mu_m=args.mu_m, lam_m=args.lam_m,
                           seed=args.seed, z_m=args.z_m)
    except ValueError as e:
        raise UsageError(str(e))


def cmd_generate(args) -> int:
    spec = _spec_from_args(args)
    if os.path.splitext(args.output)[1].lower() not in (".h5", ".hdf5"):
        raise UsageError(f"-o/--output must end in .h5 or .hdf5, got {args.output!r}")
    _setup_jax()
    from .generate import build
    from .io import save_network
    t = time.perf_counter()
    try:
        net, report = build(spec)
    except ValueError as e:  # e.g. a z_m above the undiluted coordination
        raise UsageError(str(e))
    report["generation_s"] = time.perf_counter() - t
    save_network(args.output, net, spec, report)
    info = _info_dict(net, {"spec": {}})
    info.update(output=args.output, generation_s=report["generation_s"],
                M_effective=report.get("M_effective"))
    _emit(args, info, [f"wrote {args.output}: {info['nodes']} nodes, {info['bonds']} bonds "
                       f"in {report['generation_s']:.1f} s"] +
          [f"  {k} = {v}" for k, v in info.items() if k.startswith(("z_", "rattlers", "M_"))])
    return 0


def _read(path):
    from .io import NetworkFileError, read_any
    try:
        return read_any(path)
    except NetworkFileError as e:
        raise UsageError(str(e))


def cmd_info(args) -> int:
    _setup_jax()
    net, meta = _read(args.network_file)
    info = _info_dict(net, meta)
    _emit(args, info, [f"{k}: {v}" for k, v in info.items()])
    return 0


def cmd_modulus(args) -> int:
    _setup_jax()
    from .response import CGSettings, equilibrate, modulus_report
    if not (0 < args.cg_rtol < 1):
        raise UsageError(f"--cg-rtol must lie in (0, 1), got {args.cg_rtol}")
    net, _ = _read(args.network_file)
    net, pre = equilibrate(net, args.pre_relax_tol)
    t = time.perf_counter()
    out = modulus_report(net, CGSettings(rtol=args.cg_rtol))
    out["wall_s"] = time.perf_counter() - t
    out.update(pre)
    lines = [f"{k} = {v:.10g}" if isinstance(v, float) else f"{k} = {v}" for k, v in out.items()]
    _emit(args, out, lines)
    return 0


def cmd_convert(args) -> int:
    out_ext = os.path.splitext(args.output)[1].lower()
    if out_ext not in (".h5", ".hdf5", ".bin", ".data"):
        raise UsageError(f"OUT must end in .h5, .bin or .data, got {args.output!r}")
    _setup_jax()
    from .io import write_any
    net, meta = _read(args.input)
    write_any(args.output, net, meta)
    if args.json:
        print(json.dumps({"input": args.input, "output": args.output}))
    else:
        print(f"wrote {args.output}")
    return 0


def _save(ax, path):
    import matplotlib.pyplot as plt

    from .io import atomic_path
    with atomic_path(path) as tmp:
        ax.figure.savefig(tmp, dpi=120, bbox_inches="tight", format=os.path.splitext(path)[1][1:])
    plt.close(ax.figure)


def _is_run_file(path) -> bool:
    import h5py
    try:
        with h5py.File(path, "r", swmr=True) as f:
            return "run" in f
    except OSError:
        return False


def plot_run(path, stem) -> list[str]:
    """Every figure of a run file (`plot.run_figures`), saved as ``{stem}_{name}.png``."""
    import matplotlib
    matplotlib.use("Agg")

    from . import plot
    from .run import load_run
    out = []
    for name, ax in plot.run_figures(load_run(path), title=os.path.basename(path)).items():
        _save(ax, f"{stem}_{name}.png")
        out.append(f"{stem}_{name}.png")
    return out


def cmd_plot(args) -> int:
    if os.path.splitext(args.output)[1].lower() not in (".png", ".pdf", ".svg"):
        raise UsageError(f"-o/--output must end in .png, .pdf or .svg, got {args.output!r}")
    _setup_jax()
    if _is_run_file(args.network_file):
        files = plot_run(args.network_file, os.path.splitext(args.output)[0])
        print(json.dumps({"outputs": files}) if args.json else "wrote " + ", ".join(files))
        return 0
    import matplotlib
    matplotlib.use("Agg")

    from . import plot
    net, _ = _read(args.network_file)
    ax = plot.network(net)
    ax.set_title(os.path.basename(args.network_file))
    _save(ax, args.output)
    print(json.dumps({"output": args.output}) if args.json else f"wrote {args.output}")
    return 0


def _summary(path, wall_s) -> tuple[dict, set]:
    """The run's summary row (`run.summarise`) with the command's wall time (compilation
    included), and the names of its parameter columns (spec and protocol)."""
    from .run import load_run, summarise
    run = load_run(path)
    out = summarise(run)
    out["command_wall_s"] = wall_s
    return out, set(run.spec) | set(run.protocol)


PROTOCOL_OPTIONS = ("d_eps", "force_tol", "root_tol", "root_method", "cascade", "max_strain",
                    "warm_start", "max_skip", "minimiser", "locate", "factor", "handoff",
                    "handoff_margin", "cascade_minimiser")


def _protocol_from_args(args):
    """``(options given, StretchProtocol)`` from ``--preset`` and the protocol options."""
    from .scenes.stretch import check_precision, preset
    given = {k: getattr(args, k) for k in PROTOCOL_OPTIONS if getattr(args, k) is not None}
    try:
        protocol = preset(args.preset, **given)
        check_precision(protocol, args.dtype)
    except ValueError as e:
        raise UsageError(str(e))
    return given, protocol


def cmd_stretch(args) -> int:
    given, protocol = _protocol_from_args(args)
    strains = sorted(set(args.snapshot_strain or []))
    if any(not 0 < x <= protocol.max_strain for x in strains):
        raise UsageError(f"--snapshot-strain must lie in (0, max_strain = "
                         f"{protocol.max_strain:g}], got {strains}")
    if args.resume and (given or args.preset != "strict" or args.dtype != "float64" or strains):
        raise UsageError("--resume continues a run with its own settings; give no protocol, "
                         "--preset, --dtype or --snapshot-strain options with it")
    if os.path.splitext(args.output)[1].lower() not in (".h5", ".hdf5"):
        raise UsageError(f"-o/--output must end in .h5, got {args.output!r}")
    spec = None if (args.network_file or args.resume) else _spec_from_args(args)
    _setup_jax()
    from tqdm import tqdm

    from . import runfile
    if args.resume:  # every input is checked before the progress bar appears
        if not os.path.exists(args.resume):
            raise UsageError(f"--resume: no such file {args.resume!r}")
        status = runfile.run_status(args.resume)
        if status == "todo":
            raise UsageError(f"--resume: {args.resume}: not a run file with a checkpoint to "
                             "resume from (start the run again without --resume)")
    elif args.network_file:
        net, _ = _read(args.network_file)
    else:
        from .generate import build
        try:
            net, _ = build(spec)
        except ValueError as e:  # e.g. a z_m above the undiluted coordination
            raise UsageError(str(e))
    tty = sys.stderr.isatty()
    bar = tqdm(total=round(protocol.max_strain, 6), unit="strain", file=sys.stderr,
               mininterval=0.2 if tty else 10.0, disable=args.json and not tty, bar_format=(
                   "{l_bar}{bar}| eps {n:.3f}/{total:.2f} [{elapsed}<{remaining}{postfix}]"))
    t0 = time.perf_counter()
    counts = {"events": 0}

    def progress(state, ev, wall):
        counts["events"] += 1
        bar.n = round(float(ev.eps), 6)
        bar.set_postfix_str(f"stress {float(ev.stress[0, 1, 1]):.4f}, intact S/M "
                            f"{int(ev.n_intact[0])}/{int(ev.n_intact[1])}, "
                            f"{counts['events'] / (time.perf_counter() - t0):.0f} ev/s",
                            refresh=False)
        bar.update(0)  # redraws at most every mininterval

    if args.resume:
        try:
            runfile.resume_file(args.resume, callback=progress)
        except runfile.RunFileError as e:
            bar.close()
            raise UsageError(str(e))
        path = args.resume
    else:
        import jax.numpy as jnp
        path = args.output
        runfile.stretch_to_file(net.astype(jnp.dtype(args.dtype)), protocol, path, spec=spec,
                                callback=progress, snapshot_strains=strains)
    bar.close()
    out, params = _summary(path, time.perf_counter() - t0)
    out["output"] = path
    if not args.no_plots:
        out["plots"] = plot_run(path, os.path.splitext(path)[0])
    _emit(args, out, [f"{k} = {v}" for k, v in out.items() if k not in params])
    return 0


def _sweep_definition(args):
    """``(grid, fixed spec fields, seeds, protocol)`` from a TOML file and the options; a
    parameter given in both is an error."""
    from . import sweep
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
        except (OSError, tomllib.TOMLDecodeError) as e:
            raise UsageError(f"{args.sweep_file}: {e}")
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
    from . import sweep, workers
    from .io import spec_dict
    grid, fixed, seeds, protocol = _sweep_definition(args)
    if args.workers is not None and args.workers < 0:
        raise UsageError(f"--workers must be >= 0, got {args.workers}")
    if args.batch < 0:
        raise UsageError(f"--batch must be >= 0, got {args.batch}")
    if args.batch and protocol.minimiser != "fire":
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
    out = {"points": len(rows), "done": len(rows) - len(failed), "failed": len(failed),
           "table": os.path.join(args.output, "summary.csv"),
           "wall_s": time.perf_counter() - t0,
           "errors": {r["point"]: r["error"] for r in failed}}
    _emit(args, out, [f"{k} = {v}" for k, v in out.items() if k != "errors"]
          + [f"failed {p}: {e}" for p, e in out["errors"].items()])
    return 1 if failed else 0


def cmd_propagator(args) -> int:
    from .scenes.propagator import PropagatorSettings
    try:
        settings = PropagatorSettings(eps0=args.eps0, n_origins=args.n_origins,
                                      max_angle=args.max_angle, half_width=args.half_width,
                                      seed=args.seed, nonlinear=args.nonlinear,
                                      solver=args.solver)
    except ValueError as e:
        raise UsageError(str(e))
    if os.path.splitext(args.output)[1].lower() not in (".h5", ".hdf5"):
        raise UsageError(f"-o/--output must end in .h5, got {args.output!r}")
    _setup_jax()
    import warnings

    from .scenes.propagator import propagator, write_propagator
    net, _ = _read(args.network_file)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # empty squares average to NaN
        try:
            res = propagator(net, settings)
        except ValueError as e:
            raise UsageError(str(e))
    wall = time.perf_counter() - t0
    write_propagator(args.output, res, settings, source=os.path.abspath(args.network_file))
    out = {"x": res["x"].tolist(), "dsigma_sb": res["dsigma_sb_profile"].tolist(),
           "dsigma_sb_sem": res["dsigma_sb_profile_sem"].tolist(),
           "dsigma_yy": res["dsigma_yy_profile"].tolist(),
           "dsigma_yy_sem": res["dsigma_yy_profile_sem"].tolist(),
           "n_origins": res["n_origins"], "converged": res["converged"], "wall_s": wall,
           "output": args.output}
    h = len(res["x"]) // 2
    lines = [f"n_origins = {res['n_origins']}, wall_s = {wall:.1f}, wrote {args.output}",
             "x  dsigma_sb  dsigma_yy (y = 0 row, per unit origin sigma_sb)"]
    lines += [f"{x:+.0f}  {a:+.4f}  {b:+.4f}" for x, a, b in
              zip(res["x"][h - 3:h + 4], res["dsigma_sb_profile"][h - 3:h + 4],
                  res["dsigma_yy_profile"][h - 3:h + 4])]
    _emit(args, out, lines)
    return 0


def _generation_options(p, default_n):
    p.add_argument("--network", choices=["double", "single-s", "single-m"], default="double")
    p.add_argument("--n-matrix", type=_int("--n-matrix"), default=default_n,
                   help=f"number of matrix disks N_M (default {default_n}; the paper: 320**2)")
    p.add_argument("--M", type=_float("--M"), default=3.0, help="R_s / R_m > 1 (default 3)")
    p.add_argument("--mu-s", type=_float("--mu-s"), default=1.0)
    p.add_argument("--lam-s", type=_float("--lam-s"), default=0.5)
    p.add_argument("--mu-m", type=_float("--mu-m"), default=0.2)
    p.add_argument("--lam-m", type=_float("--lam-m"), default=3.0)
    p.add_argument("--z-m", type=_float("--z-m"), default=None,
                   help="dilute the matrix to this mean coordination")
    p.add_argument("--seed", type=_int("--seed"), default=0)


def _protocol_options(st):
    """The protocol options of ``dnet stretch`` (and ``dnet sweep``)."""
    st.add_argument("--preset", choices=sorted(PRESET_NAMES), default="strict",
                    help="protocol settings to start from (default strict: the paper's "
                         "protocol); the options below override it")
    st.add_argument("--d-eps", type=_float("--d-eps"), default=None,
                    help="strain step (strict 1e-3)")
    st.add_argument("--force-tol", type=_float("--force-tol"), default=None,
                    help="rms force at which a relaxation stops (strict 1e-6)")
    st.add_argument("--root-tol", type=_float("--root-tol"), default=None,
                    help="strain resolution of a break (strict 1e-8)")
    st.add_argument("--root-method", choices=["bisect", "secant"], default=None,
                    help="how the first crossing is bracketed (strict: bisect)")
    st.add_argument("--warm-start", choices=["affine", "extrapolate"], default=None,
                    help="start of each relaxation (strict: affine)")
    st.add_argument("--max-skip", type=_int("--max-skip"), default=None,
                    help="largest number of strain steps one relaxation may jump while no bond "
                         "is predicted to cross (strict: 1)")
    st.add_argument("--max-strain", type=_float("--max-strain"), default=None,
                    help="stop at this strain (default 3)")
    st.add_argument("--cascade", choices=["quasistatic", "all", "overdamped"], default=None,
                    help="cascade rule (strict: quasistatic)")
    st.add_argument("--handoff", type=_float("--handoff"), default=None,
                    help="overdamped cascade: rms force below which, with no bond over "
                         "threshold, the minimiser relaxes the rest (default 1e-4; 0: integrate to "
                         "the end)")
    st.add_argument("--handoff-margin", type=_float("--handoff-margin"), default=None,
                    help="overdamped cascade: hand off only while every bond is below "
                         "1 - this of its threshold (default 0)")
    st.add_argument("--minimiser", choices=["fire", "newton"], default=None,
                    help="relaxation engine (strict: fire; newton: sparse Cholesky-"
                         "preconditioned Newton, float64 CPU)")
    st.add_argument("--cascade-minimiser", choices=["same", "fire"], default=None,
                    help="relaxation engine of the cascades (default same; fire: Newton "
                         "steps and locates, FIRE relaxes the cascades)")
    st.add_argument("--locate", choices=["multiple", "every"], default=None,
                    help="which crossings are located to --root-tol (strict: multiple, the "
                         "paper's wording; every: each first crossing, as the authors' code)")
    st.add_argument("--factor", choices=["exact", "equilibrium", "tensile"], default=None,
                    help="Newton: which tangent is factorised (default exact; equilibrium: "
                         "exact at equilibria only; tensile: its tensile part always)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="dnet", description="Double-network spring models in JAX.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("generate", help="generate a network and save it to HDF5")
    _generation_options(g, default_n=48**2)
    g.add_argument("-o", "--output", default="net.h5")
    g.add_argument("--json", action="store_true")
    g.set_defaults(func=cmd_generate)

    i = sub.add_parser("info", help="nodes, bonds, coordination, rattlers, box")
    i.add_argument("network_file")
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=cmd_info)

    m = sub.add_parser("modulus", help="linear-response moduli at zero strain")
    m.add_argument("network_file")
    m.add_argument("--cg-rtol", type=_float("--cg-rtol"), default=1e-10)
    m.add_argument("--pre-relax-tol", type=_float("--pre-relax-tol"), default=1e-10,
                   help="relax with FIRE first if the rms force exceeds this")
    m.add_argument("--json", action="store_true")
    m.set_defaults(func=cmd_modulus)

    c = sub.add_parser("convert", help="convert between .h5, .bin (BinV2) and .data (LAMMPS)")
    c.add_argument("input")
    c.add_argument("output")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_convert)

    st = sub.add_parser("stretch", help="quasistatic stretch to failure (the main job)")
    st.add_argument("network_file", nargs="?", default=None,
                    help="a network (.h5 or .bin); default: generate one from the options")
    _generation_options(st, default_n=32**2)
    _protocol_options(st)
    st.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    st.add_argument("--snapshot-strain", type=_float("--snapshot-strain"), action="append",
                    metavar="EPS", help="also keep a snapshot at this strain (repeatable)")
    st.add_argument("--resume", default=None, metavar="RUN.h5",
                    help="continue a killed or unfinished run file")
    st.add_argument("--no-plots", action="store_true")
    st.add_argument("-o", "--output", default="run.h5")
    st.add_argument("--json", action="store_true")
    st.set_defaults(func=cmd_stretch)

    sw = sub.add_parser("sweep", help="stretch a grid of networks to failure, one run file "
                                      "per point, and tabulate them")
    sw.add_argument("sweep_file", nargs="?", default=None,
                    help="a TOML file with [grid], [network], seeds and [protocol]")
    for axis, conv in (("network", str), ("n_matrix", _int("--n-matrix")), ("M", _float("--M")),
                       ("mu_s", _float("--mu-s")), ("lam_s", _float("--lam-s")),
                       ("mu_m", _float("--mu-m")), ("lam_m", _float("--lam-m")),
                       ("z_m", _float("--z-m"))):
        sw.add_argument(f"--{axis.replace('_', '-')}", dest=f"grid_{axis}", nargs="+",
                        type=conv, default=None, metavar="V",
                        help=f"values of {axis} (generation defaults otherwise)")
    sw.add_argument("--seeds", default=None, help="seeds, e.g. 0-4 or 0,3,5 (default 0)")
    sw.add_argument("--workers", type=_int("--workers"), default=None,
                    help="local worker processes (default: one per core; 0: in this process)")
    sw.add_argument("--batch", type=_int("--batch"), default=0, metavar="N",
                    help="run new points as vmapped batches of up to N networks of one kind "
                         "and size (for a GPU; on a CPU separate processes are faster)")
    sw.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="run the points on a Dask cluster: a scheduler's address "
                         "(tcp://host:8786; out_dir on a file system its workers share), or "
                         "'local' for a LocalCluster of --workers processes (needs "
                         "dnet-jax[cluster])")
    _protocol_options(sw)
    sw.set_defaults(preset=None, dtype="float64")
    sw.add_argument("-o", "--output", required=True, help="the sweep's directory")
    sw.add_argument("--json", action="store_true")
    sw.set_defaults(func=cmd_sweep)

    pr = sub.add_parser("propagator", help="stress propagator of one broken sacrificial bond")
    pr.add_argument("network_file")
    pr.add_argument("-o", "--output", default="prop.h5")
    pr.add_argument("--n-origins", type=_int("--n-origins"), default=200)
    pr.add_argument("--eps0", type=_float("--eps0"), default=1e-3,
                    help="pre-strain (for the origin choice and --nonlinear)")
    pr.add_argument("--max-angle", type=_float("--max-angle"), default=20.0,
                    help="largest angle of an origin bond to the y axis, degrees")
    pr.add_argument("--half-width", type=_int("--half-width"), default=6)
    pr.add_argument("--seed", type=_int("--seed"), default=0, help="seed of the origin draw")
    pr.add_argument("--nonlinear", action="store_true",
                    help="delete each origin and relax with FIRE instead of linear response")
    pr.add_argument("--solver", choices=["direct", "cg"], default="direct")
    pr.add_argument("--json", action="store_true")
    pr.set_defaults(func=cmd_propagator)

    pl = sub.add_parser("plot", help="draw a network, or a run's curves and snapshots")
    pl.add_argument("network_file")
    pl.add_argument("-o", "--output", default="net.png")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(func=cmd_plot)
    return p


def _check_output(path: str, name: str = "-o/--output"):
    """An output file's directory must exist and be writable (checked before any work)."""
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise UsageError(f"{name}: the directory {folder!r} of {path!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise UsageError(f"{name}: the directory {folder!r} of {path!r} is not writable")
    if os.path.isdir(path):
        raise UsageError(f"{name}: {path!r} is a directory, not a file")


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if getattr(args, "output", None) and args.func is not cmd_sweep:
            _check_output(args.output)  # (a sweep's output is a directory it creates)
        return args.func(args)
    except UsageError as e:
        print(f"dnet: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
