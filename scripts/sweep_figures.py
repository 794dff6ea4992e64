"""Fig. 4 from a sweep directory: the figure and a table of means over seeds.

Reads ``SWEEP_DIR/summary.csv`` (``dnet sweep``), draws ``eps*``, ``Sigma*`` and ``G_S / G_D``
against ``--x`` (one curve per ``--hue`` value, single networks as references:
`plot.failure_panels`) and writes a Markdown table of the means and standard errors over seeds
of every (network, x, hue) point, with the number of seeds and of failed points.

    python scripts/sweep_figures.py out/fig4 --x M --hue lam_m --where mu_m=0.2 -o docs/fig4_M
        # writes docs/fig4_M.png and docs/fig4_M.md
    python scripts/sweep_figures.py out/fig4 --x mu_m --hue lam_m --where M=3 -o docs/fig4_mu

``--where KEY=VALUE`` keeps the rows at that parameter value (`analysis.select`: the single
networks stay in where they do not use the parameter).
"""

from __future__ import annotations

import argparse
import os

import numpy as np


def table(rows, x, hue):
    from dnet_jax import analysis

    lines = [f"| network | {x} | {hue} | seeds | eps* | Sigma* | f | G_S / G_D |",
             "|---|---|---|---|---|---|---|---|"]
    rows = analysis.with_modulus_share(rows)
    for network in ("double", "single-s", "single-m"):
        cols = {y: analysis.seed_means(rows, x, y, hue, network=network)
                for y in ("eps_star", "sigma_star", "f", "G_S/G_D")}
        for k, g in enumerate(cols["eps_star"]):
            for j, xv in enumerate(g["x"]):
                cells = []
                for y in ("eps_star", "sigma_star", "f", "G_S/G_D"):
                    match = [h for h in cols[y] if h["hue"] == g["hue"] and xv in h["x"]]
                    if not match:
                        cells.append("–")
                        continue
                    i = int(np.flatnonzero(match[0]["x"] == xv)[0])
                    m, s = match[0]["mean"][i], match[0]["sem"][i]
                    cells.append(f"{m:.4g} ± {s:.2g}" if np.isfinite(s) else f"{m:.4g}")
                unused = analysis.UNUSED_PARAMETERS.get(network, ())
                xs, hs = ("–" if x in unused else f"{xv:g}"), \
                    ("–" if hue in unused else f"{g['hue']:g}")
                lines.append(f"| {network} | {xs} | {hs} | {g['n'][j]} | "
                             + " | ".join(cells) + " |")
    failed = sum(r.get("status") == "failed" for r in rows)
    lines.append("")
    lines.append(f"{len(rows)} points in the table, {failed} failed; ± is the standard error "
                 "over seeds.")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dir")
    ap.add_argument("--x", default="M")
    ap.add_argument("--hue", default="lam_m")
    ap.add_argument("--where", nargs="*", default=[], metavar="KEY=VALUE",
                    help="keep the rows with these parameter values (e.g. mu_m=0.2)")
    ap.add_argument("-o", "--output", required=True, help="path stem of the .png and .md")
    args = ap.parse_args()
    where = {}
    for item in args.where:
        key, sep, value = item.partition("=")
        if not sep or not key:
            ap.error(f"--where takes KEY=VALUE, got {item!r}")
        try:
            where[key] = float(value)
        except ValueError:
            where[key] = value
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnet_jax import analysis, plot, sweep

    rows = analysis.select(sweep.read_table(os.path.join(args.sweep_dir, "summary.csv")),
                           **where)
    if not rows:
        ap.error(f"no rows of {args.sweep_dir}/summary.csv match --where {' '.join(args.where)}")
    axes = plot.failure_panels(rows, x=args.x, hue=args.hue)
    axes[0].figure.savefig(args.output + ".png", dpi=120)
    plt.close("all")
    with open(args.output + ".md", "w") as f:
        f.write(table(rows, args.x, args.hue))
    print(open(args.output + ".md").read())


if __name__ == "__main__":
    main()
