"""The presets' speed and error at the sizes users run: 64^2 and 128^2 double networks to failure.

``run`` stretches the same double networks (M = 3, mu_m = 0.2, lam_m = 3) to failure under each
preset, one ``dnet sweep`` directory per size and preset (resumable: run it again after an
interruption and the finished points are kept), one worker process; ``table`` reads the
sweeps' ``summary.csv`` files and writes, per size, each preset's wall time (and its ratio to
``accurate`` on the same network), its break events and its failure point's error relative to
the reference: the converged run (``accurate`` with force tolerance 1e-10) where it was run,
else ``accurate``.

    taskset -c 1 python scripts/preset_table.py run --n 64 --seeds 0-2 \\
        --presets converged accurate strict fast newton -o out/presets
    taskset -c 1 python scripts/preset_table.py run --n 128 --seeds 0 \\
        --presets accurate strict fast -o out/presets
    python scripts/preset_table.py table out/presets -o benchmarks/results/preset_table.json

Each row of ``table`` is one (size, preset) with the mean and the largest error over seeds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

import numpy as np

PRESET_ARGS = {"strict": ["--preset", "strict"], "fast": ["--preset", "fast"],
               "accurate": ["--preset", "accurate"], "newton": ["--preset", "newton"],
               "converged": ["--preset", "accurate", "--force-tol", "1e-10"]}
QUANTITIES = ("eps_star", "sigma_star", "f")


def run(args):
    for name in args.presets:
        out = os.path.join(args.output, f"{args.n}_{name}")
        cmd = [sys.executable, "-m", "dnet_jax.cli", "sweep", "--network", "double",
               "--n-matrix", str(args.n ** 2), "--M", "3", "--mu-m", "0.2", "--lam-m", "3",
               "--seeds", args.seeds,
               "--workers", "0", *PRESET_ARGS[name], "-o", out]
        print(" ".join(cmd), flush=True)
        subprocess.run(cmd, check=True)


def _rows(folder):
    from dnet_jax.records.table import read_table
    path = os.path.join(folder, "summary.csv")
    return {r["seed"]: r for r in read_table(path) if r.get("status") == "done"} \
        if os.path.exists(path) else {}


def table(args):
    sizes = sorted({int(d.split("_")[0]) for d in os.listdir(args.folder)
                    if d.split("_")[0].isdigit() and d.split("_", 1)[1] in PRESET_ARGS})
    out = []
    for n in sizes:
        runs = {p: _rows(os.path.join(args.folder, f"{n}_{p}")) for p in PRESET_ARGS}
        ref_name = "converged" if runs["converged"] else "accurate"
        ref = runs[ref_name]
        for p, rows in runs.items():
            seeds = sorted(set(rows) & set(ref) & set(runs["accurate"]))
            if not seeds:
                continue
            row = {"N_M": n * n, "preset": p, "reference": ref_name, "seeds": seeds,
                   "wall_s": [rows[s]["wall_s"] for s in seeds],
                   "x_accurate": [rows[s]["wall_s"] / runs["accurate"][s]["wall_s"]
                                  for s in seeds],
                   "break_events": [rows[s]["break_events"] for s in seeds]}
            for q in QUANTITIES:
                row[q] = [rows[s][q] for s in seeds]
                err = [abs(rows[s][q] - ref[s][q]) / abs(ref[s][q]) for s in seeds]
                row[f"err_{q}"] = err
            out.append(row)
    with open(args.output, "w") as f:
        json.dump({"command": " ".join(sys.argv), "rows": out}, f, indent=1)
    print("| N_M | preset | seeds | wall s (mean) | x accurate | break events | "
          "err eps* mean / max | err Sigma* mean / max | err f mean / max |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in out:
        errs = " | ".join(f"{np.mean(r[f'err_{q}']):.1e} / {np.max(r[f'err_{q}']):.1e}"
                          for q in QUANTITIES)
        print(f"| {int(round(np.sqrt(r['N_M'])))}^2 | {r['preset']} | {len(r['seeds'])} | "
              f"{np.mean(r['wall_s']):.0f} | {np.mean(r['x_accurate']):.2f} | "
              f"{np.mean(r['break_events']):.0f} | {errs} |")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("--n", type=int, required=True, help="sqrt(N_M)")
    r.add_argument("--seeds", default="0-2")
    r.add_argument("--presets", nargs="+", choices=list(PRESET_ARGS), default=list(PRESET_ARGS))
    r.add_argument("-o", "--output", default="out/presets")
    t = sub.add_parser("table")
    t.add_argument("folder")
    t.add_argument("-o", "--output", default="benchmarks/results/preset_table.json")
    args = p.parse_args(argv)
    if args.cmd == "run":
        run(args)
    else:
        table(args)


if __name__ == "__main__":
    main()
