"""Fig. 2 from sweep directories: stress-strain curves at full and reduced matrix connectivity.

Reads the ``summary.csv`` and run files of one or more ``dnet sweep`` directories, keeps the
points at ``--M``, ``--mu-m``, ``--lam-m`` (`analysis.select`), and draws one row of
`plot.fig2` per matrix connectivity found (undiluted, then each ``z_m``): single sacrificial
and single matrix networks on the left, the double network and its parts on the right, for
``--seed``. Writes a Markdown table of eps*, Sigma* and G (mean and standard error over seeds)
with the measured coordination ``z_m`` of each network kind.

    python scripts/fig2_curves.py out/fig4 out/fig2cd --M 3 --mu-m 0.2 --lam-m 3 -o docs/fig2
        # writes docs/fig2.png and docs/fig2.md
"""

from __future__ import annotations

import argparse
import os

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dirs", nargs="+")
    ap.add_argument("--M", type=float, default=3.0)
    ap.add_argument("--mu-m", type=float, default=0.2)
    ap.add_argument("--lam-m", type=float, default=3.0)
    ap.add_argument("--seed", type=int, default=0, help="the seed whose curves are drawn")
    ap.add_argument("-o", "--output", required=True, help="path stem of the .png and .md")
    args = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnet_jax import analysis, plot, sweep
    from dnet_jax.network import coordination
    from dnet_jax.records.run import load_run

    rows = []
    for d in args.sweep_dirs:
        rows += [{**r, "path": os.path.join(d, "runs", f"{r['point']}.h5")}
                 for r in sweep.read_table(os.path.join(d, "summary.csv"))]
    rows = [r for r in analysis.select(rows, M=args.M, mu_m=args.mu_m, lam_m=args.lam_m)
            if r["status"] == "done"]
    singles = [r for r in rows if r["network"] == "single-s"]
    levels = sorted({r["z_m"] for r in rows if r["network"] != "single-s"},
                    key=lambda z: (z is not None, z))
    if not singles or not levels:
        ap.error("the sweeps hold no single-s and no matrix networks at these parameters")

    def at_seed(group, network):
        match = [r for r in group if r["network"] == network and r["seed"] == args.seed]
        if not match:
            ap.error(f"no {network} run at seed {args.seed}")
        return load_run(match[0]["path"])

    fig, axes = plt.subplots(len(levels), 2, figsize=(10, 3.8 * len(levels)),
                             constrained_layout=True, squeeze=False)
    lines = ["| network | z_m (target) | z_m (measured) | seeds | eps* | Sigma* | G |",
             "|---|---|---|---|---|---|---|"]
    for row_axes, z in zip(axes, levels):
        group = [r for r in rows if r["network"] == "single-s" or r["z_m"] == z]
        runs = {n: at_seed(group, n) for n in ("single-s", "single-m", "double")}
        label = "undiluted" if z is None else f"z_m = {z:g}"
        plot.fig2(runs["single-s"], runs["single-m"], runs["double"], axes=row_axes,
                  title=f"{label}, seed {args.seed}")
        for network in ("single-s", "single-m", "double"):
            if network == "single-s" and z is not levels[0]:
                continue  # the same runs in every row
            mine = [r for r in group if r["network"] == network]
            z_meas = np.mean([coordination(load_run(r["path"]).network).get("z_m", np.nan)
                              for r in mine])
            cells = []
            for y in ("eps_star", "sigma_star", "G"):
                vals = np.array([r[y] for r in mine], float)  # one value per seed
                cells.append(f"{vals.mean():.4g} ± {analysis.standard_error(vals):.2g}")
            target = "–" if network == "single-s" else ("none" if z is None else f"{z:g}")
            measured = "–" if network == "single-s" else f"{z_meas:.3f}"
            lines.append(f"| {network} | {target} | {measured} | {len(mine)} | "
                         + " | ".join(cells) + " |")
    fig.savefig(args.output + ".png", dpi=120)
    plt.close(fig)
    lines += ["", f"M = {args.M:g}, mu_m = {args.mu_m:g}, lam_m = {args.lam_m:g}; ± is the "
              "standard error over seeds; stresses in units of mu_s."]
    with open(args.output + ".md", "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
