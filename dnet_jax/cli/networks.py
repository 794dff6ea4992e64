"""The ``dnet`` subcommands on single files: ``generate`` (a network), ``info`` (a network
file, a run file or a sweep directory), ``modulus``, ``convert``, ``plot`` and ``propagator``
(the stress propagator of one network). Each checks its
arguments, calls the library and writes its output atomically (`cli.common`); the parser that
reaches them is in ``cli/__init__.py``, the commands that run stretches in `cli.runs`."""

from __future__ import annotations

import json
import math
import os
import time

from .common import UsageError, _emit, _read, _save, _setup_jax


def _info_dict(net, meta) -> dict:
    """Sizes and coordination of a `Network`, or of a file's arrays (`io.files.load_arrays`,
    as a namespace), with numpy alone."""
    import numpy as np

    from ..topology import coordination, intact_counts
    box = np.asarray(net.box)
    c = coordination(net)
    out = {"nodes": int(np.asarray(net.node_valid).sum()),
           "bonds": int(np.asarray(net.bond_valid).sum()),
           "bonds_intact": sum(intact_counts(net)),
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
    from ..generate import NetworkSpec
    try:
        return NetworkSpec(network=args.network, n_matrix=args.n_matrix, M=args.M,
                           mu_s=args.mu_s, lam_s=args.lam_s, mu_m=args.mu_m, lam_m=args.lam_m,
                           seed=args.seed, z_m=args.z_m, phi_m=args.phi_m,
                           aspect=args.aspect)
    except ValueError as e:
        raise UsageError(str(e))


def cmd_generate(args) -> int:
    """``dnet generate``: build a network from its spec and save it (HDF5).

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax.cli import call
        >>> path = os.path.join(tempfile.mkdtemp(), "net.h5")
        >>> rc, out = call(["generate", "--n-matrix", "144", "--seed", "0", "-o", path, "--json"])
        >>> rc, out["nodes"], out["n_nodes_s"], os.path.exists(path)    # N_S = 144 / 3**2
        (0, 144, 16, True)
    """
    spec = _spec_from_args(args)
    if os.path.splitext(args.output)[1].lower() not in (".h5", ".hdf5"):
        raise UsageError(f"-o/--output must end in .h5 or .hdf5, got {args.output!r}")
    _setup_jax()
    from ..generate import build
    from ..io import save_network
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


def cmd_info(args) -> int:
    """``dnet info``: sizes, coordination and rattlers of a network file; where a run file
    stands (also while it is being written: `analysis.progress`); how far a sweep directory has
    got (`sweep.progress`).

    Examples:
        The stored double network that the package ships (`dnet_jax.toy`):

        >>> from dnet_jax import toy
        >>> from dnet_jax.cli import call
        >>> rc, out = call(["info", toy.NETWORK_FILES["double"], "--json"])
        >>> rc, out["nodes"], out["bonds"], out["n_nodes_s"]
        (0, 400, 1157, 44)
    """
    path = args.network_file
    if os.path.isdir(path):
        return _sweep_info(args, path)
    if _is_run_file(path):
        _setup_jax()
        return _run_info(args, path)
    from ..io.files import NATIVE_EXTENSIONS
    if os.path.splitext(path)[1].lower() in NATIVE_EXTENSIONS:
        net, meta = _read_arrays(path)   # the native file, read without JAX
    else:
        _setup_jax()
        net, meta = _read(path)
    info = _info_dict(net, meta)
    _emit(args, info, [f"{k}: {v}" for k, v in info.items()])
    return 0


def _hours(seconds: float) -> str:
    """A wall time as a person reads it: seconds under 100 s, minutes under 100 min, hours.

    Examples:
        >>> _hours(17.04), _hours(1190.4), _hours(7200.0)
        ('17.0 s', '19.8 min', '2.00 h')
    """
    if seconds < 100:
        return f"{seconds:.1f} s"
    if seconds < 6000:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.2f} h"


def _run_info(args, path) -> int:
    from ..analysis.summary import progress
    from ..records.runfile import RunFileError

    try:
        p = progress(path)
    except RunFileError as e:
        raise UsageError(str(e))
    lines = [f"run file: {path}", f"status: {p['status']}",
             f"events: {p['events']} (checkpoint at event {p['checkpoint_events']})"]
    row = p.get("summary")
    if row is not None:
        where = f"N_M = {row.get('n_matrix')}, seed {row.get('seed')}"
        lines[1:1] = [f"network: {row.get('network')}, {where}"]
        lines += [f"break events: {row['break_events']}",
                  f"now: eps = {p['eps']:.6g}, Sigma_yy = {p['sigma']:.6g}",
                  f"bonds broken: {p['broken'][0]} sacrificial, {p['broken'][1]} matrix "
                  f"(f = {row['f']:.4g})",
                  f"peak so far: Sigma* = {row['sigma_star']:.6g} at eps* = "
                  f"{row['eps_star']:.6g}",
                  f"wall time: {_hours(row['wall_s'])}, {row['fire_steps']} minimiser "
                  f"steps, {row['relaxations']} relaxations",
                  f"stop reason: {row['stop_reason']}"]
    backend = run_backend(path)
    if backend:
        p = {**p, **backend}
        lines.append(f"FIRE step: {backend.get('fire_step')} "
                     f"({backend.get('fire_threads', 1)} thread(s))")
    scene = run_scene(path)
    p = {**p, "scene": scene}
    if scene.get("name") != "stretch":
        what = ", ".join(f"{k} {v}" for k, v in scene.items() if k != "name")
        lines.insert(1, f"scene: {scene.get('name')} ({what})")
        if scene.get("name") == "cycle":  # its own stop rules: dnet cycle --resume reports them
            lines = [line for line in lines if not line.startswith("stop reason:")]
    _emit(args, p, lines)
    return 0


def run_scene(path) -> dict:
    """The scene a run file ran (``run.attrs["scene"]``: its name and settings; a file from
    before scenes were named is a stretch)."""
    import json

    import h5py
    with h5py.File(path, "r", swmr=True) as f:
        return json.loads(f["run"].attrs.get("scene", '{"name": "stretch"}')) if "run" in f \
            else {"name": "stretch"}


def run_backend(path) -> dict:
    """How a run file's FIRE steps ran (``fire_step``, ``fire_threads``; empty for a file from
    before the compiled step, which ran jax-md's)."""
    import json

    import h5py
    with h5py.File(path, "r", swmr=True) as f:  # (a run being written: its writer has it open)
        return json.loads(f["run"].attrs.get("backend", "{}")) if "run" in f else {}


def _sweep_info(args, path) -> int:
    from ..sweep.grid import SweepError, progress

    try:
        p = progress(path)
    except SweepError as e:
        raise UsageError(str(e))
    lines = [f"sweep: {path}",
             f"points: {p['n_points']} (done {p['done']}, stalled {p['stalled']}, running "
             f"{p['running']}, partial {p['partial']}, todo {p['todo']}; failed in the last "
             f"run {p['failed']})"]
    lines += [f"{pid}: {status}" for pid, status in p["points"].items() if status != "done"]
    _emit(args, p, lines)
    return 0


def cmd_modulus(args) -> int:
    """``dnet modulus``: the linear-response moduli of a network file (relaxed first if
    it is not at force balance).

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import io, toy
        >>> from dnet_jax.cli import call
        >>> path = os.path.join(tempfile.mkdtemp(), "ring.h5")
        >>> io.save_network(path, toy.ring())      # a ring of 3 along y, one weak

        >>> rc, out = call(["modulus", path, "--json"])
        >>> rc, round(out["G"], 9)          # mu / L for a ring along y
        (0, 0.333333333)
    """
    _setup_jax()
    from ..response.linear import CGSettings, equilibrate, modulus_report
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
    """``dnet convert``: a network file to another format (HDF5, BinV2, LAMMPS data).

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import io, toy
        >>> from dnet_jax.cli import call
        >>> out = os.path.join(tempfile.mkdtemp(), "double.bin")
        >>> rc, _ = call(["convert", toy.NETWORK_FILES["double"], out])
        >>> rc, io.read_binv2(out).n_bonds
        (0, 1157)
    """
    out_ext = os.path.splitext(args.output)[1].lower()
    if out_ext not in (".h5", ".hdf5", ".bin", ".data"):
        raise UsageError(f"OUT must end in .h5, .bin or .data, got {args.output!r}")
    _setup_jax()
    from ..io import write_any
    net, meta = _read(args.input)
    write_any(args.output, net, meta)
    if args.json:
        print(json.dumps({"input": args.input, "output": args.output}))
    else:
        print(f"wrote {args.output}")
    return 0


def _read_arrays(path):
    """A native network file's checked arrays as a namespace (no JAX), and its metadata."""
    from types import SimpleNamespace

    from ..io import NetworkFileError
    from ..io.files import load_arrays
    if not os.path.exists(path):
        raise UsageError(f"{path}: no such file")
    try:
        arrays, meta = load_arrays(path)
    except NetworkFileError as e:
        raise UsageError(str(e))
    return SimpleNamespace(**arrays), meta


def _is_run_file(path) -> bool:
    import h5py
    try:
        with h5py.File(path, "r", swmr=True) as f:
            return "run" in f
    except OSError:
        return False


def plot_run(path, stem) -> list[str]:
    """Every figure of a run file (`plot.run_figures`), saved as ``{stem}_{name}.png``.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.records import runfile
        >>> from dnet_jax.scenes import StretchProtocol
        >>> folder = tempfile.mkdtemp()
        >>> path = os.path.join(folder, "run.h5")
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)
        >>> _ = runfile.stretch_to_file(toy.ring(), protocol, path)

        >>> files = plot_run(path, os.path.join(folder, "ring"))
        >>> all(os.path.exists(f) for f in files), os.path.basename(files[0])
        (True, 'ring_stress_strain.png')
    """
    import matplotlib
    matplotlib.use("Agg")

    from .. import plot
    from ..records.run import load_run
    out = []
    for name, ax in plot.run_figures(load_run(path), title=os.path.basename(path)).items():
        _save(ax, f"{stem}_{name}.png")
        out.append(f"{stem}_{name}.png")
    return out


def cmd_plot(args) -> int:
    """``dnet plot``: draw a network file, or a run file's curves and snapshots on one sheet
    (`plot.run_sheet`), into the file ``-o`` names.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.cli import call
        >>> png = os.path.join(tempfile.mkdtemp(), "double.png")
        >>> rc, _ = call(["plot", toy.NETWORK_FILES["double"], "-o", png])
        >>> rc, os.path.exists(png)
        (0, True)
    """
    if os.path.splitext(args.output)[1].lower() not in (".png", ".pdf", ".svg"):
        raise UsageError(f"-o/--output must end in .png, .pdf or .svg, got {args.output!r}")
    _setup_jax()
    if _is_run_file(args.network_file):
        import matplotlib
        matplotlib.use("Agg")

        from .. import plot
        from ..records.run import load_run
        from ..records.runfile import RunFileError
        try:  # (the run is read before any figure is written)
            run = load_run(args.network_file)
        except RunFileError as e:
            raise UsageError(str(e))
        fig = plot.run_sheet(run, title=os.path.basename(args.network_file))
        _save(fig.axes[0], args.output)
        print(json.dumps({"output": args.output}) if args.json else f"wrote {args.output}")
        return 0
    import matplotlib
    matplotlib.use("Agg")

    from .. import plot
    net, _ = _read(args.network_file)
    ax = plot.network(net)
    ax.set_title(os.path.basename(args.network_file))
    _save(ax, args.output)
    print(json.dumps({"output": args.output}) if args.json else f"wrote {args.output}")
    return 0


def cmd_propagator(args) -> int:
    """``dnet propagator``: the stress propagator of one broken sacrificial bond.

    Examples:
        The propagator of the stored double network (`dnet_jax.toy`), 20 origins asked (all 16
        that qualify are used):

        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.cli import call
        >>> path = os.path.join(tempfile.mkdtemp(), "prop.h5")
        >>> rc, out = call(["propagator", toy.NETWORK_FILES["double"], "-o", path,
        ...                "--n-origins", "20", "--half-width", "2", "--json"])
        >>> rc, out["n_origins"], out["x"], os.path.exists(path)
        (0, 16, [-2.0, -1.0, 0.0, 1.0, 2.0], True)
        >>> [round(v, 3) for v in out["dsigma_sb"]]       # y = 0 row: the x-neighbours gain stress
        [0.006, 0.085, 0.124, 0.069, 0.011]
    """
    from ..response.propagator import PropagatorSettings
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

    from ..io import write_propagator
    from ..response.propagator import propagator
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
