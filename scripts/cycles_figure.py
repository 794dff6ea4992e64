"""Cyclic tests of a double network and its two single networks, side by side (docs/cycles.md).

Each network file is cycled by ``dnet cycle`` (resumed where its run file is already there),
its JSON summary kept in ``--out/<name>.json``; the loops over each virgin curve are drawn in
one row of panels, and the per-cycle table is printed as Markdown.

    python scripts/cycles_figure.py --out out/cycles --preset fast \\
        --run double out/cycles/d48_double.h5 0.6 1.0 1.4 \\
        --run single-s out/cycles/d48_single-s.h5 0.15 0.25 0.35 \\
        --run double-m out/cycles/d48_double-m.h5 0.6 1.0 1.4 \\
        --figure docs/cycles.png --json docs/cycles.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
DNET = os.path.join(os.path.dirname(sys.executable), "dnet")


def run_one(name, net, strains, out, preset):
    path = os.path.join(out, f"cycle_{name}.h5")
    argv = ([DNET, "cycle", "--resume", path] if os.path.exists(path) else
            [DNET, "cycle", net, "--strains", *strains, "--preset", preset, "-o", path])
    res = subprocess.run(argv + ["--no-plots", "--json"], capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(f"{' '.join(argv)}: {res.stderr.strip().splitlines()[-1]}")
    summary = json.loads(res.stdout)
    summary["command"] = " ".join(["dnet"] + argv[1:] + ["--no-plots", "--json"])
    with open(os.path.join(out, f"{name}.json"), "w") as f:
        json.dump(summary, f, indent=1)
    return summary


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", nargs="+", action="append", required=True,
                    metavar=("NAME NET", "STRAIN"), help="a name, a network file, its strains")
    ap.add_argument("--out", required=True)
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--figure", default=None)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    results = {}
    for name, net, *strains in args.run:
        results[name] = run_one(name, net, strains, args.out, args.preset)
    print("| network | cycle | max strain | work | breaks | snap-throughs | energy left | "
          "residual strain | modulus at zero / virgin | bonds broken (S, M) | rejoins at |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, res in results.items():
        for c in res["cycles"]:
            ratio = (c["modulus_at_zero"] / c["virgin_modulus"]
                     if c["modulus_at_zero"] is not None else float("nan"))
            strain = c["residual_strain"]
            print(f"| {name} | {c['cycle'] + 1} | {c['max_strain']:.3f} | {c['work']:.4g} | "
                  f"{c['dissipated']:.4g} | {c['snaps']:.3g} ({c['n_snaps']}) | "
                  f"{c['residual_energy']:.3g} | "
                  f"{'-' if strain is None else f'{strain:.4f}'} | {ratio:.3f} | "
                  f"{c['broken_by_kind'][0]}, {c['broken_by_kind'][1]} | "
                  f"{'-' if c['rejoins'] is None else c['rejoin_strain'] or 'no'} |")
        print(f"| {name} | stop: {res['stop_reason']} | | | | | | | | | |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": " ".join(sys.argv), "runs": results}, f, indent=1)
    if args.figure:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from dnet_jax import plot
        from dnet_jax.records.runfile import read_run

        fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 4))
        for ax, (name, res) in zip(list(getattr(axes, "flat", [axes])), results.items()):
            plot.cycle_run(read_run(res["output"]), read_run(res["virgin"]), ax=ax, title=name)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=120)


if __name__ == "__main__":
    main()
