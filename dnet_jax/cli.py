"""The ``dnet`` command line: generate, info, modulus, convert, plot.

Each subcommand parses and checks its arguments, builds a spec, calls the library and writes
its output atomically. Bad arguments give a one-line error naming the parameter and the allowed
range, exit status 2 and no output file. ``--json`` prints one JSON object on stdout and nothing
else there (progress and warnings go to stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time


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


def _emit(args, obj: dict, text_lines: list[str]):
    if args.json:
        print(json.dumps(obj, default=float))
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


def cmd_generate(args) -> int:
    from .generate import NetworkSpec
    try:
        spec = NetworkSpec(network=args.network, n_matrix=args.n_matrix, M=args.M,
                           mu_s=args.mu_s, lam_s=args.lam_s, mu_m=args.mu_m, lam_m=args.lam_m,
                           seed=args.seed, z_m=args.z_m)
    except ValueError as e:
        raise UsageError(str(e))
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
    from .response import CGSettings, modulus_report
    if not (0 < args.cg_rtol < 1):
        raise UsageError(f"--cg-rtol must lie in (0, 1), got {args.cg_rtol}")
    net, _ = _read(args.network_file)
    net, pre = _equilibrate(net, args.pre_relax_tol)
    t = time.perf_counter()
    out = modulus_report(net, CGSettings(rtol=args.cg_rtol))
    out["wall_s"] = time.perf_counter() - t
    out.update(pre)
    lines = [f"{k} = {v:.10g}" if isinstance(v, float) else f"{k} = {v}" for k, v in out.items()]
    _emit(args, out, lines)
    return 0


def _equilibrate(net, tol):
    """Bring a loaded network to force balance if it is not already: FIRE, then Newton steps."""
    import equinox as eqx
    import jax.numpy as jnp

    from .energy import real_forces
    from .relax import FireSettings, force_norms, relax_jit
    from .response import newton_polish
    rms0 = float(force_norms(net, real_forces(net, net.positions, net.box))[0])
    if rms0 <= tol:
        return net, {"initial_rms_force": rms0, "pre_relaxed": False}
    res = relax_jit(net, net.box, None, FireSettings(force_tol=1e-8, max_steps=1_000_000))
    s, rms = newton_polish(net, res.positions, net.box)
    net = eqx.tree_at(lambda n: n.positions, net, jnp.mod(s, 1.0))
    return net, {"initial_rms_force": rms0, "pre_relaxed": True, "fire_steps": int(res.steps),
                 "rms_force": float(rms), "pre_relax_converged": bool(float(rms) <= tol)}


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


def cmd_plot(args) -> int:
    if os.path.splitext(args.output)[1].lower() not in (".png", ".pdf", ".svg"):
        raise UsageError(f"-o/--output must end in .png, .pdf or .svg, got {args.output!r}")
    _setup_jax()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import plot
    from .io import atomic_path
    net, _ = _read(args.network_file)
    ax = plot.network(net)
    ax.set_title(os.path.basename(args.network_file))
    with atomic_path(args.output) as tmp:
        ax.figure.savefig(tmp, dpi=150, bbox_inches="tight",
                          format=os.path.splitext(args.output)[1][1:])
    plt.close(ax.figure)
    print(json.dumps({"output": args.output}) if args.json else f"wrote {args.output}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="dnet", description="Double-network spring models in JAX.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("generate", help="generate a network and save it to HDF5")
    g.add_argument("--network", choices=["double", "single-s", "single-m"], default="double")
    g.add_argument("--n-matrix", type=_int("--n-matrix"), default=48**2,
                   help="number of matrix disks N_M (default 48**2; the paper: 320**2)")
    g.add_argument("--M", type=_float("--M"), default=3.0, help="R_s / R_m > 1 (default 3)")
    g.add_argument("--mu-s", type=_float("--mu-s"), default=1.0)
    g.add_argument("--lam-s", type=_float("--lam-s"), default=0.5)
    g.add_argument("--mu-m", type=_float("--mu-m"), default=0.2)
    g.add_argument("--lam-m", type=_float("--lam-m"), default=3.0)
    g.add_argument("--z-m", type=_float("--z-m"), default=None,
                   help="dilute the matrix to this mean coordination")
    g.add_argument("--seed", type=_int("--seed"), default=0)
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

    pl = sub.add_parser("plot", help="draw a network: sacrificial bonds red, matrix blue")
    pl.add_argument("network_file")
    pl.add_argument("-o", "--output", default="net.png")
    pl.add_argument("--json", action="store_true")
    pl.set_defaults(func=cmd_plot)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except UsageError as e:
        print(f"dnet: error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
