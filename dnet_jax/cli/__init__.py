"""The ``dnet`` command line: generate, info, modulus, convert, stretch, cycle, sweep, propagator,
plot.

Each subcommand parses and checks its arguments, builds a spec, calls the library and writes
its output atomically. Bad arguments give a one-line error naming the parameter and the allowed
range, exit status 2 and no output file. ``--json`` prints one JSON object on stdout and nothing
else there (progress and warnings go to stderr).

The package: ``common`` (errors, parsers, output checks), ``networks`` (the subcommands on
single files: generate, info, modulus, convert, plot, propagator), ``runs`` (stretch, sweep),
``scenes`` (cycle) and, here, the argument parser and ``main``.
"""

from __future__ import annotations

import argparse
import os
import sys

from ..topology import NETWORK_TYPES
from .common import PRESET_NAMES, UsageError, _check_output, _float, _int, _Parser
from .networks import cmd_convert, cmd_generate, cmd_info, cmd_modulus, cmd_plot, cmd_propagator
from .runs import cmd_stretch, cmd_sweep
from .scenes import cmd_cycle

__all__ = ["main", "build_parser", "UsageError", "PRESET_NAMES"]

JSON_HELP = "print exactly one JSON object on stdout"


def _generation_options(p, default_n):
    p.add_argument("--network", choices=NETWORK_TYPES, default="double",
                   help="the double network, or its sacrificial or matrix network alone: "
                        "single-m an unpinned matrix packing, double-m the double network's "
                        "own matrix bonds (default double)")
    p.add_argument("--n-matrix", type=_int("--n-matrix"), default=default_n,
                   help=f"number of matrix disks N_M (default {default_n}; the paper: 320**2)")
    p.add_argument("--M", type=_float("--M"), default=3.0, help="R_s / R_m > 1 (default 3)")
    p.add_argument("--mu-s", type=_float("--mu-s"), default=1.0,
                   help="sacrificial bond stiffness, the unit of stress (default 1)")
    p.add_argument("--lam-s", type=_float("--lam-s"), default=0.5,
                   help="sacrificial bond strain threshold (default 0.5)")
    p.add_argument("--mu-m", type=_float("--mu-m"), default=0.2,
                   help="matrix bond stiffness, in units of mu_s (default 0.2)")
    p.add_argument("--lam-m", type=_float("--lam-m"), default=3.0,
                   help="matrix bond strain threshold (default 3)")
    p.add_argument("--z-m", type=_float("--z-m"), default=None,
                   help="dilute the matrix to this mean coordination")
    p.add_argument("--phi-m", type=_float("--phi-m"), default=1.0,
                   help="area fraction of the matrix packing, in [0.9, 1.5] (default 1.0, "
                        "the paper's; 1.05 raises z_m at M = 3 from 5.14 to 5.35)")
    p.add_argument("--seed", type=_int("--seed"), default=0,
                   help="seed of the packings and the dilution (default 0)")
    p.add_argument("--aspect", type=_float("--aspect"), default=1.0,
                   help="the box's width over its height L_x / L_y, in [1/16, 16] (default 1, "
                        "the paper's square; 4 for a strip); the area stays N_S")


def _protocol_options(st, max_strain: bool = True):
    """The protocol options of ``dnet stretch`` (and ``dnet sweep``; ``dnet cycle`` without
    ``--max-strain``, which its strains set)."""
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
    st.add_argument("--warm-start", choices=["affine", "extrapolate", "chord"], default=None,
                    help="start of each relaxation (strict: affine; chord: after a break, "
                         "along the chord from the event's start to the crossing, before the "
                         "cascade)")
    st.add_argument("--max-skip", type=_int("--max-skip"), default=None,
                    help="largest number of strain steps one relaxation may jump while no bond "
                         "is predicted to cross (strict: 1)")
    st.add_argument("--fire-alpha", type=_float("--fire-alpha"), default=None,
                    help="FIRE's initial velocity mixing alpha_start (default 0.1; 0.2 took "
                         "20-37%% fewer FIRE steps to failure; docs/stretch_speed.md)")
    if max_strain:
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
    st.add_argument("--cascade-coarse-tol", type=_float("--cascade-coarse-tol"), default=None,
                    help="quasistatic FIRE cascades: relax each round to this rms force first "
                         "and break from there where the next bond is clear by the margin "
                         "(default 0: off)")
    st.add_argument("--cascade-coarse-margin", type=_float("--cascade-coarse-margin"),
                    default=None, help="the margin in strain / lam (default 0.01)")
    st.add_argument("--overdamped-scheme", choices=["heun", "rkc"], default=None,
                    help="overdamped cascade: the integrator (default rkc, Runge-Kutta-Chebyshev: "
                         "2.8x to 6x faster than heun, explicit Euler-Heun, with the same "
                         "failure point; heun was the default before dnet_jax 0.2.0)")
    st.add_argument("--overdamped-atol", type=_float("--overdamped-atol"), default=None,
                    help="overdamped cascade: the integrator's error tolerance per step "
                         "(default 0: the scheme's own, heun 1e-3, rkc 1e-5)")
    st.add_argument("--minimiser", choices=["fire", "newton"], default=None,
                    help="relaxation engine (strict: fire; newton: sparse Cholesky-"
                         "preconditioned Newton, float64 CPU)")
    st.add_argument("--cascade-minimiser", choices=["same", "fire"], default=None,
                    help="relaxation engine of the cascades (default same; fire: Newton "
                         "steps and locates, FIRE relaxes the cascades)")
    st.add_argument("--cascade-factor-limit", type=int, default=None, metavar="N",
                    help="Newton: the most factorisations one cascade makes before FIRE "
                         "relaxes the rest of it, bounding its memory (default 64; 0: none)")
    st.add_argument("--locate", choices=["multiple", "every"], default=None,
                    help="which crossings are located to --root-tol (strict: multiple, the "
                         "paper's wording; every: each first crossing, as the authors' code)")
    st.add_argument("--factor", choices=["exact", "equilibrium", "tensile"], default=None,
                    help="Newton: which tangent is factorised (default exact; equilibrium: "
                         "exact at equilibria only; tensile: its tensile part always)")


def _fire_options(p):
    """Where the FIRE steps of ``dnet stretch`` and ``dnet cycle`` run."""
    p.add_argument("--fire-step", choices=["auto", "xla", "compiled"], default=None,
                    help="where FIRE steps run: compiled (the same steps as jax-md's FIRE as "
                         "one C++ loop, CPU and float64: 1.6x faster per step at N_M = 128^2, "
                         "2.4x at 320^2; docs/paper_size.md), xla (jax-md's FIRE: GPUs, "
                         "float32) or auto (the default: compiled where it can run). A "
                         "resumed run keeps its own unless this is given")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                    help="threads of the compiled FIRE step (1 to 64; default 1)")


def build_parser() -> argparse.ArgumentParser:
    """The ``dnet`` argument parser: one subcommand per job (generate, info, modulus,
    convert, stretch, cycle, sweep, propagator, plot).

    Examples:
        >>> parser = build_parser()
        >>> parser.prog, len(parser._subparsers._group_actions[0].choices)
        ('dnet', 9)
        >>> parser.parse_args(["stretch", "--preset", "fast"]).preset
        'fast'
    """
    p = _Parser(prog="dnet", description="Double-network spring models in JAX.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    g = sub.add_parser("generate", help="generate a network and save it to HDF5")
    _generation_options(g, default_n=48**2)
    g.add_argument("-o", "--output", default="net.h5",
                   help="the network file to write, .h5 (default net.h5; dnet convert makes "
                        ".bin and .data); an existing one is refused unless --overwrite")
    g.add_argument("--overwrite", action="store_true", help="replace an existing file at -o")
    g.add_argument("--json", action="store_true", help=JSON_HELP)
    g.set_defaults(func=cmd_generate)

    i = sub.add_parser("info", help="nodes, bonds, coordination, rattlers, box of a network "
                       "file; where a run file or a sweep directory stands")
    i.add_argument("network_file", help="a network file, a run file (also one being written) "
                   "or a sweep directory")
    i.add_argument("--json", action="store_true", help=JSON_HELP)
    i.set_defaults(func=cmd_info)

    m = sub.add_parser("modulus", help="linear-response moduli at zero strain")
    m.add_argument("network_file")
    m.add_argument("--cg-rtol", type=_float("--cg-rtol"), default=1e-10)
    m.add_argument("--pre-relax-tol", type=_float("--pre-relax-tol"), default=1e-10,
                   help="relax with FIRE first if the rms force exceeds this")
    m.add_argument("--json", action="store_true", help=JSON_HELP)
    m.set_defaults(func=cmd_modulus)

    c = sub.add_parser("convert", help="convert between .h5, .bin (BinV2) and .data (LAMMPS)")
    c.add_argument("input")
    c.add_argument("output", help="the file to write (.h5, .bin or .data); an existing one is "
                   "refused unless --overwrite")
    c.add_argument("--overwrite", action="store_true", help="replace an existing file at output")
    c.add_argument("--json", action="store_true", help=JSON_HELP)
    c.set_defaults(func=cmd_convert)

    st = sub.add_parser("stretch", help="quasistatic stretch to failure (the main job)")
    st.add_argument("network_file", nargs="?", default=None,
                    help="a network (.h5 or .bin); default: generate one from the options")
    _generation_options(st, default_n=32**2)
    _protocol_options(st)
    st.add_argument("--dtype", choices=["float64", "float32"], default="float64",
                    help="precision of the run (default float64; float32 needs a force_tol "
                         "and root_tol of about 1e-5)")
    st.add_argument("--snapshot-strain", type=_float("--snapshot-strain"), action="append",
                    metavar="EPS", help="also keep a snapshot at this strain (repeatable)")
    _fire_options(st)
    st.add_argument("--rate", type=_float("--rate"), default=None,
                    help="stretch at this finite strain rate (strain per tau = zeta l0 / "
                         "mu_s): overdamped nodes, bonds breaking the moment they cross; "
                         "events every --d-eps of strain (docs/rate.md)")
    st.add_argument("--rate-atol", type=_float("--rate-atol"), default=None,
                    help="--rate: the integrator's local error tolerance, in (0, 0.1) "
                         "(default 1e-5, real length units)")
    st.add_argument("--resume", default=None, metavar="RUN.h5",
                    help="continue a killed or unfinished run file")
    st.add_argument("--no-plots", action="store_true",
                    help="write no figures beside the run file")
    st.add_argument("-o", "--output", default="run.h5",
                    help="the run file to write (default run.h5); an existing one is refused "
                         "unless --overwrite")
    st.add_argument("--overwrite", action="store_true",
                    help="replace an existing run file at -o")
    st.add_argument("--json", action="store_true", help=JSON_HELP)
    st.set_defaults(func=cmd_stretch)

    cy = sub.add_parser("cycle", help="cyclic loading: load to each strain, unload to zero "
                        "stress, reload (Mullins softening, hysteresis)")
    cy.add_argument("network_file", nargs="?", default=None, help="a network (.h5 or .bin)")
    cy.add_argument("--strains", type=_float("--strains"), nargs="+", default=None,
                    metavar="EPS", help="the maximum strain of each cycle, increasing")
    cy.add_argument("--min-strain", type=_float("--min-strain"), default=None,
                    help="unloading looks for zero stress down to this strain, in (-0.5, 0) "
                         "(default -0.2)")
    cy.add_argument("--snap-tol", type=_float("--snap-tol"), default=None,
                    help="the summary counts a strain step as an elastic snap-through where "
                         "its branch stores less than its work by more than this fraction of "
                         "it, in (0, 1) (default 2e-3, chosen for the default d_eps = 1e-3; "
                         "give 1e-2 with --d-eps 5e-3); also with --resume")
    _protocol_options(cy, max_strain=False)
    _fire_options(cy)
    cy.add_argument("--no-virgin", action="store_true",
                    help="run no virgin curve (the monotonic stretch that judges whether a "
                         "reload rejoins it; written beside -o as <name>_virgin.h5)")
    cy.add_argument("--resume", default=None, metavar="RUN.h5",
                    help="continue a killed or unfinished cyclic run file")
    cy.add_argument("--no-plots", action="store_true", help="write no figure beside the run file")
    cy.add_argument("-o", "--output", default="cycle.h5",
                    help="the run file to write (default cycle.h5); an existing one is refused "
                         "unless --overwrite")
    cy.add_argument("--overwrite", action="store_true", help="replace an existing run file at -o")
    cy.add_argument("--json", action="store_true", help=JSON_HELP)
    cy.set_defaults(func=cmd_cycle, dtype="float64", max_strain=None)

    sw = sub.add_parser("sweep", help="stretch a grid of networks to failure, one run file "
                                      "per point, and tabulate them")
    sw.add_argument("sweep_file", nargs="?", default=None,
                    help="a TOML file with [grid], [network], seeds and [protocol]")
    for axis, conv in (("network", str), ("n_matrix", _int("--n-matrix")), ("M", _float("--M")),
                       ("mu_s", _float("--mu-s")), ("lam_s", _float("--lam-s")),
                       ("mu_m", _float("--mu-m")), ("lam_m", _float("--lam-m")),
                       ("z_m", _float("--z-m")), ("phi_m", _float("--phi-m"))):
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
    sw.add_argument("--json", action="store_true", help=JSON_HELP)
    sw.set_defaults(func=cmd_sweep)

    pr = sub.add_parser("propagator", help="stress propagator of one broken sacrificial bond")
    pr.add_argument("network_file")
    pr.add_argument("-o", "--output", default="prop.h5",
                    help="the result file (default prop.h5); an existing one is refused unless "
                         "--overwrite")
    pr.add_argument("--overwrite", action="store_true", help="replace an existing file at -o")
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
    pr.add_argument("--json", action="store_true", help=JSON_HELP)
    pr.set_defaults(func=cmd_propagator)

    pl = sub.add_parser("plot", help="draw a network, or a run's curves and snapshots")
    pl.add_argument("network_file")
    pl.add_argument("-o", "--output", default="net.png",
                    help="the figure (.png, .pdf or .svg; default net.png); an existing one is "
                         "refused unless --overwrite")
    pl.add_argument("--overwrite", action="store_true", help="replace an existing figure at -o")
    pl.add_argument("--json", action="store_true", help=JSON_HELP)
    pl.set_defaults(func=cmd_plot)
    return p


def main(argv=None) -> int:
    """Run the ``dnet`` command line on ``argv`` (default: ``sys.argv[1:]``); returns the exit
    status: 0, or 2 for bad input (reported in one line on standard error).

    Examples:
        >>> main(["generate", "--n-matrix", "-1"])
        2
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if getattr(args, "output", None) and args.func is not cmd_sweep:
            _check_output(args.output)  # (a sweep's output is a directory it creates)
            if (os.path.exists(args.output) and not args.overwrite
                    and not getattr(args, "resume", None)):
                again = (f", or --resume {args.output} to continue it"
                         if args.func in (cmd_stretch, cmd_cycle) else "")
                raise UsageError(f"{args.output} exists; give --overwrite to replace it{again}")
        return args.func(args)
    except UsageError as e:
        print(f"dnet: error: {e}", file=sys.stderr)
        return 2


def call(argv) -> tuple[int, object]:
    """Run ``dnet`` on ``argv`` in this process, as from Python (a notebook, a test): returns
    ``(exit status, output)``: on success what the command printed on standard output, parsed
    from JSON when ``argv`` has ``--json``; on failure the error line it printed on standard
    error (progress bars and warnings there are dropped).

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import io, toy
        >>> path = os.path.join(tempfile.mkdtemp(), "ring.h5")
        >>> io.save_network(path, toy.ring())

        >>> status, out = call(["info", path, "--json"])
        >>> status, out["nodes"], out["bonds"]
        (0, 3, 3)
        >>> call(["info", path + ".missing"])
        (2, 'dnet: error: ...ring.h5.missing: no such file')
    """
    import contextlib
    import io
    import json

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        status = main(list(argv))
    if status != 0:
        lines = [line for line in err.getvalue().replace("\r", "\n").splitlines()
                 if line.strip()]
        return status, lines[-1] if lines else ""
    text = out.getvalue()
    return status, json.loads(text) if "--json" in argv and text else text


if __name__ == "__main__":
    sys.exit(main())
