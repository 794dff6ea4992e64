"""The paper's Fig. 5: stress-strain curves of one double network stretched at finite rates, and
their approach to the quasistatic limit (docs/rate.md).

Each rate is a ``dnet stretch NET --rate R`` run (resumed where its run file is there), the
quasistatic references ``dnet stretch NET`` (the strict protocol) and ``--cascade overdamped``
(the same with the dynamic cascade rule, the rate's limit); the failure points go to a JSON
file and a Markdown table, the curves to one figure.

    python scripts/rate_figure.py NET.h5 --out out/rate --rates 0.1 0.03 0.01 0.003 0.001 \\
        --max-strain 2.5 --figure docs/rate.png --json docs/rate.json
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

DNET = os.path.join(os.path.dirname(sys.executable), "dnet")


def run(name, argv, out):
    path = os.path.join(out, f"{name}.h5")
    cmd = ([DNET, "stretch", "--resume", path] if os.path.exists(path)
           else [DNET, "stretch", *argv, "-o", path])
    res = subprocess.run(cmd + ["--no-plots", "--json"], capture_output=True, text=True)
    if res.returncode:
        raise SystemExit(f"{' '.join(cmd)}: {res.stderr.strip().splitlines()[-1]}")
    summary = json.loads(res.stdout)
    summary["command"] = " ".join(["dnet", *cmd[1:], "--no-plots", "--json"])
    return summary


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("network")
    ap.add_argument("--out", required=True)
    ap.add_argument("--rates", type=float, nargs="+", required=True)
    ap.add_argument("--max-strain", default="2.5")
    ap.add_argument("--figure")
    ap.add_argument("--json")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    ends = ["--max-strain", args.max_strain]
    runs = {"quasistatic": run("quasistatic", [args.network, *ends], args.out),
            "quasistatic, overdamped cascades": run(
                "quasistatic_overdamped", [args.network, "--cascade", "overdamped", *ends],
                args.out)}
    for r in args.rates:
        runs[f"rate {r:g}"] = run(f"rate_{r:g}", [args.network, "--rate", str(r), *ends],
                                  args.out)
    ref = runs["quasistatic"]
    print("| run | eps* | Sigma* | eps* / quasistatic | Sigma* / quasistatic | f | "
          "wall s (events) |")
    print("|---|---|---|---|---|---|---|")
    for name, s in runs.items():
        print(f"| {name} | {s['eps_star']:.4f} | {s['sigma_star']:.4f} | "
              f"{s['eps_star'] / ref['eps_star']:.4f} | "
              f"{s['sigma_star'] / ref['sigma_star']:.4f} | {s['f']:.4f} | "
              f"{s['wall_s']:.0f} |")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"command": " ".join(sys.argv), "runs": runs}, f, indent=1)
    if args.figure:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        import numpy as np

        from dnet_jax.records.runfile import read_run

        fig, ax = plt.subplots(figsize=(6, 4.5))
        colors = plt.get_cmap("plasma")(np.linspace(0.0, 0.85, len(args.rates)))
        for (name, s), c in zip(list(runs.items())[2:], colors):
            ev = read_run(s["output"])["events"]
            ax.plot(ev["eps"], ev["stress"][:, 0, 1, 1], color=c, lw=1.2, label=name)
        for name, style in (("quasistatic", "k-"), ("quasistatic, overdamped cascades", "k--")):
            ev = read_run(runs[name]["output"])["events"]
            ax.plot(ev["eps"], ev["stress"][:, 0, 1, 1], style, lw=1.0, label=name)
        ax.set_xlabel("strain eps")
        ax.set_ylabel("stress Sigma_yy (mu_s / length)")
        ax.legend(frameon=False, fontsize=8)
        fig.tight_layout()
        fig.savefig(args.figure, dpi=120)


if __name__ == "__main__":
    main()
