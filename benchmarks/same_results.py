"""Check that a change of code leaves the stretch results as they were: run ``dnet stretch``
under each preset on fixed networks and store every event and break; compare two such stores.

    git worktree add /tmp/before HEAD                                 # the code before
    python benchmarks/same_results.py run -o /tmp/ref_before --source /tmp/before
    python benchmarks/same_results.py run -o /tmp/ref_after           # after it
    python benchmarks/same_results.py compare /tmp/ref_before /tmp/ref_after

``run`` stretches the shipped 400-node double network (``dnet_jax/data``) under every preset
and a generated double network (N_M = 48^2, M = 3, mu_m = 0.2, lam_m = 3, seed 0) under
``--big-presets`` (default ``fast accurate``), one process each, so nothing is shared between
runs. ``compare`` prints, per run, whether the event and break tables are bitwise equal and
else the largest difference of each field, and exits 1 if a run differs by more than
``--tol`` (default 0: bit for bit) or breaks other bonds.
"""

import argparse
import glob
import os
import subprocess
import sys

import numpy as np

# ``dnet`` from the package at SOURCE (a checkout of the code before the change), ahead of the
# editable install of this one
RUNNER = ("import sys; src = sys.argv.pop(1); sys.path.insert(0, src); "
          "sys.meta_path[:] = [f for f in sys.meta_path if 'editable' not in repr(f).lower()]; "
          "import dnet_jax; assert dnet_jax.__file__.startswith(src), dnet_jax.__file__; "
          "from dnet_jax.cli import main; sys.exit(main())")


def dnet(args, source, **kw):
    cmd = [sys.executable, "-c", RUNNER, source] if source else [sys.executable, "-m",
                                                                 "dnet_jax.cli"]
    return subprocess.run(cmd + args, check=True, **kw)

PRESETS = ("strict", "fast", "accurate", "newton")
HERE = os.path.dirname(os.path.abspath(__file__))
SMALL = os.path.join(HERE, "..", "dnet_jax", "data", "double_400_seed11.h5")


def tables(path):
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        for group in ("events", "breaks"):
            for name, ds in f[group].items():
                if name != "wall_s":
                    out[f"{group}/{name}"] = np.asarray(ds[()])
    return out


def run(args):
    os.makedirs(args.out, exist_ok=True)
    big = os.path.join(args.out, "net48.h5")
    if not os.path.exists(big):
        dnet(["generate", "--n-matrix", "2304", "--M", "3", "--mu-m", "0.2", "--lam-m", "3",
              "--seed", "0", "-o", big], args.source)
    jobs = [("small", SMALL, p) for p in args.presets] + [("48", big, p)
                                                            for p in args.big_presets]
    for tag, net, p in jobs:
        path = os.path.join(args.out, f"{tag}_{p}.h5")
        if os.path.exists(path):
            continue
        dnet(["stretch", net, "--preset", p, "--no-plots", "-o", path], args.source,
             stdout=subprocess.DEVNULL)
        np.savez(path[:-3] + ".npz", **tables(path))
        print(path, flush=True)


def compare(args):
    bad = 0
    for a in sorted(glob.glob(os.path.join(args.a, "*.npz"))):
        b = os.path.join(args.b, os.path.basename(a))
        if not os.path.exists(b):
            print(f"{os.path.basename(a)}: missing in {args.b}")
            continue
        x, y = np.load(a), np.load(b)
        same = all(k in y and x[k].shape == y[k].shape and np.array_equal(x[k], y[k],
                                                                           equal_nan=True)
                   for k in x.files)
        if same:
            print(f"{os.path.basename(a)}: bit for bit ({x['events/eps'].size} events)")
            continue
        worst = 0.0
        lines = []
        for k in x.files:
            if k not in y or x[k].shape != y[k].shape:
                lines.append(f"  {k}: shape {x[k].shape} -> "
                             f"{y[k].shape if k in y else 'missing'}")
                worst = np.inf
                continue
            u, v = x[k].astype(float), y[k].astype(float)
            d = np.nanmax(np.abs(u - v)) if u.size else 0.0
            if d > 0:
                lines.append(f"  {k}: max |diff| {d:.3g}")
                if not k.endswith(("fire_steps", "relaxations", "solves", "factorizations",
                                   "bracket")):
                    worst = max(worst, d)
        print(f"{os.path.basename(a)}: differs, worst {worst:.3g}")
        print("\n".join(lines))
        bad += worst > args.tol
    sys.exit(1 if bad else 0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("-o", "--out", required=True)
    r.add_argument("--presets", nargs="*", default=list(PRESETS))
    r.add_argument("--big-presets", nargs="*", default=["fast", "accurate"])
    r.add_argument("--source", help="run the package in this checkout (the code before)")
    c = sub.add_parser("compare")
    c.add_argument("a")
    c.add_argument("b")
    c.add_argument("--tol", type=float, default=0.0)
    args = ap.parse_args()
    run(args) if args.cmd == "run" else compare(args)


if __name__ == "__main__":
    main()
