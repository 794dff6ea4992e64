"""Rigid clusters of the intact sacrificial network on the way to failure (issue 13, item 2):
the largest rigid cluster, whether a rigid cluster wraps the box along y, whether the bonds
bear load along y, and their states of self-stress.

For every finished run of SWEEP_DIR with sacrificial bonds (of ``--network``): the state
after the last event at or below each fraction ``--fractions`` of its ``eps*``, at the peak
(its snapshot), and just before and just after the event at which the sacrificial bonds alone
stop bearing load (`damage.rigidity_lost`). At each: `rigid_clusters.rigid_clusters` and
`rigidity.load_bearing` of the intact sacrificial bonds alone, in the zero-strain geometry
with the box fixed, and the mean coordination ``z`` of the intact sacrificial bonds. Means and
standard errors over seeds per (network, N_M), as ``OUT.md``;
every row in ``OUT.json``; the largest cluster against ``eps / eps*`` as ``OUT.png``.

    dnet sweep --network double single-s single-m --n-matrix 1024 2304 4096 9216 16384 \\
        --seeds 0-3 --preset fast -o out/finite_size
    python scripts/rigidity.py out/finite_size -o docs/rigidity

``--rows A.json B.json`` builds the table and the figure from the rows of earlier runs of
this script (e.g. sizes analysed in separate processes) instead of analysing run files.
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np


def states(run, eps_star: float, fractions) -> dict:
    """``tag -> (event, eps)``: the last event at or below each fraction of ``eps_star``, the
    peak, and the events just before and at the loss of load-bearing (``lost-``, ``lost``)."""
    from dnet_jax.analysis.damage import rigidity_lost

    eps = np.asarray(run.events["eps"])
    out = {}
    for frac in fractions:
        k = int(np.searchsorted(eps, frac * eps_star, side="right")) - 1
        out[f"{frac:g}"] = (k, frac * eps_star)
    out["peak"] = (int(run.snapshots["peak"]["event"]), eps_star)
    lost = rigidity_lost(run)
    if lost["event"] is not None:
        out["lost-"] = (int(lost["event"]) - 1, float(eps[lost["event"] - 1]))
        out["lost"] = (int(lost["event"]), lost["eps"])
    return out


def rigidity_columns(run, eps_star: float, fractions) -> dict:
    """The rigidity of the intact sacrificial bonds at each of :func:`states`."""
    from dnet_jax.analysis.damage import intact_after
    from dnet_jax.network import SACRIFICIAL
    from dnet_jax.analysis.rigid_clusters import rigid_clusters
    from dnet_jax.analysis.rigidity import load_bearing

    net = run.network
    n_s = int(np.sum(np.asarray(net.kind) == SACRIFICIAL))
    nodes = int(np.sum(np.asarray(net.in_sacrificial)))
    out = {}
    for tag, (event, eps) in states(run, eps_star, fractions).items():
        intact = intact_after(run, event)
        rc = rigid_clusters(net, intact)
        s_intact = int(np.sum(intact & (np.asarray(net.kind) == SACRIFICIAL)))
        out.update({f"eps_{tag}": eps, f"f_{tag}": 1.0 - s_intact / n_s,
                    f"z_{tag}": 2.0 * s_intact / nodes,
                    f"largest_{tag}": rc.largest / n_s, f"spans_{tag}": rc.spans_y,
                    f"bears_{tag}": load_bearing(net, intact) > 0,
                    f"self_stress_{tag}": rc.n_self_stress / n_s,
                    f"clusters_{tag}": int(rc.sizes.size), f"margin_{tag}": rc.margin})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dir", nargs="?")
    ap.add_argument("--rows", nargs="+", default=None, help="OUT.json files of earlier runs")
    ap.add_argument("--network", nargs="+", default=["double", "single-s"])
    ap.add_argument("--n-matrix", type=int, nargs="+", default=None)
    ap.add_argument("--fractions", type=float, nargs="+",
                    default=[0.0, 0.3, 0.45, 0.5, 0.55, 0.6, 0.7, 0.85])
    ap.add_argument("-o", "--out", default="docs/rigidity")
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnet_jax import analysis, plot
    from dnet_jax.records.run import load_run
    from dnet_jax.sweep.grid import read_table

    if (args.sweep_dir is None) == (args.rows is None):
        ap.error("give exactly one of SWEEP_DIR and --rows")
    if args.rows:
        rows = [r for path in args.rows for r in json.load(open(path))]
    else:
        where = {"network": args.network}
        if args.n_matrix:
            where["n_matrix"] = args.n_matrix
        rows = [r for r in read_table(os.path.join(args.sweep_dir, "summary.csv"))
                if r["status"] == "done" and all(r[k] in v for k, v in where.items())]
    for r in [] if args.rows else rows:
        t = time.perf_counter()
        run = load_run(os.path.join(args.sweep_dir, "runs", f"{r['point']}.h5"))
        r.update(rigidity_columns(run, r["eps_star"], args.fractions))
        r["analysis_s"] = time.perf_counter() - t
        print(r["network"], r["n_matrix"], r["seed"], f"{r['analysis_s']:.1f} s", flush=True)
    if args.rows:      # every state any of the files has, in the order of the default
        have = {k[len("largest_"):] for r in rows for k in r if k.startswith("largest_")}
        args.fractions = sorted(float(t) for t in have if t not in ("peak", "lost-", "lost"))
    tags = [f"{f:g}" for f in args.fractions] + ["peak", "lost-", "lost"]
    lines = ["| network | N_M | state | seeds | eps | f | z | largest rigid cluster | spans y | "
             "bears load | self-stresses per S bond | clusters |", "|---" * 12 + "|"]
    groups = {}
    for key in sorted({(r["network"], r["n_matrix"]) for r in rows}):
        sel = [r for r in rows if (r["network"], r["n_matrix"]) == key]
        curve = []
        for t in tags:
            have = [r for r in sel if f"largest_{t}" in r]
            if not have:
                continue

            def cell(c, fmt=".3g"):
                v = np.array([float(r[c]) for r in have])
                return f"{v.mean():{fmt}} ± {float(analysis.standard_error(v)):.2g}"

            counts = [f"{sum(bool(r[f'{c}_{t}']) for r in have)}/{len(have)}"
                      for c in ("spans", "bears")]
            lines.append(f"| {key[0]} | {int(np.sqrt(key[1]))}^2 | {t} | {len(have)} | "
                         f"{cell(f'eps_{t}')} | {cell(f'f_{t}')} | {cell(f'z_{t}', '.4g')} | "
                         f"{cell(f'largest_{t}')} | "
                         f"{counts[0]} | {counts[1]} | {cell(f'self_stress_{t}')} | "
                         f"{cell(f'clusters_{t}', '.4g')} |")
            if t not in ("lost-", "lost"):
                x = [float(r[f"eps_{t}"]) / float(r["eps_star"]) for r in have]
                v = np.array([float(r[f"largest_{t}"]) for r in have])
                curve.append((np.mean(x), v.mean(), float(analysis.standard_error(v))))
        if key[0] == "double" and curve:
            groups[f"double {int(np.sqrt(key[1]))}^2"] = tuple(np.array(c) for c in zip(*curve))
    fig, ax = plt.subplots(figsize=(5.5, 4))
    plot.rigid_fraction(groups, ax=ax)
    ax.set_xlabel(r"$\epsilon / \epsilon^*$")
    fig.tight_layout()
    fig.savefig(args.out + ".png", dpi=120)
    with open(args.out + ".md", "w") as fh:
        fh.write("States: the last event at or below that fraction of eps*; 'peak': eps*; "
                 "'lost-' / 'lost': just before / after the sacrificial bonds alone stop "
                 "bearing load. Shares are of the network's sacrificial bonds.\n\n"
                 + "\n".join(lines) + "\n")
    with open(args.out + ".json", "w") as fh:
        json.dump(rows, fh, indent=1, default=float)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
