"""Finite-size study from a sweep directory: failure and damage against 1 / L, fitted and
extrapolated to the paper's N_M = 320^2 and to infinite size.

Reads ``SWEEP_DIR/summary.csv`` and every run file of the sweep (``dnet sweep`` over
``--network double single-s single-m`` and ``--n-matrix``), adds the damage columns of each
run (`damage.damage_summary`: when the intact sacrificial bonds alone stop bearing load, the
cascades, the microcracks and the largest rigid cluster at the peak) and ``eps*_D / eps*_M``
(double over single matrix of the same seed and size; ``eps_ratio_own`` over the double
network's own matrix, ``double-m``, from the sweeps ``--own-matrix`` names), and writes
``OUT.json`` (every row), ``OUT.md`` (means and standard errors over seeds per network and
size, and the fits ``a + b / L`` with ``L = sqrt(N_M)`` through every size, with the
leave-one-size-out jackknife in their errors: `analysis.extrapolate`, a rule fixed before
looking at the data), ``OUT.png`` (`plot.finite_size`
panels) and ``OUT_cascades.png`` (the distribution of cascade sizes before the peak,
`plot.cascade_ccdf`).

    dnet sweep --network double single-s single-m --n-matrix 1024 2304 4096 9216 16384 \\
        --seeds 0-3 --preset fast -o out/finite_size
    python scripts/finite_size.py out/finite_size -o docs/finite_size

Several sweep directories are read as one table (larger sizes run apart, say). ``--fit-up-to
N`` fits only the sizes ``N_M <= N`` (an out-of-sample test of larger ones; by default, and
in the docs, every size is fitted). A quantity measured at fewer than three sizes gets no fit.
The largest rigid cluster at the peak is left out (NaN) where the sacrificial bonds touch
more than ``--max-rigid-nodes`` nodes (the dense QR's hours at 320^2). ``--rows OLD.json``
adds the rows of an earlier ``OUT.json`` whose run files are gone (every column is in the
row); a point read again from a sweep directory replaces its old row, and the cascade
figure, which needs the run files, is drawn from the sweep directories alone:

    python scripts/finite_size.py --rows docs/finite_size.json --own-matrix out/fs_own \
        -o docs/finite_size
"""

from __future__ import annotations

import argparse
import json
import math
import os

import numpy as np

COLUMNS = ("G", "G_M_pinned", "eps_star", "sigma_star", "f", "eps_ratio", "rigidity_lost_eps",
           "eps_ratio_own", "max_cascade_before_peak", "max_cascade", "mean_cascade",
           "max_extent_before_peak",
           "cracks_peak", "largest_crack_peak", "largest_rigid_peak")
FIT = ("G", "eps_star", "sigma_star", "f", "eps_ratio", "eps_ratio_own", "rigidity_lost_eps")
COUNTS = ("percolates_sacrificial_peak", "rigid_peak")


def with_damage(sweep_dirs: list[str], max_rigid_nodes: int) -> tuple[list[dict], dict]:
    """`damage.sweep_damage` (the rows with their damage columns, ``G_M_pinned``, ``inv_L``,
    and the pre-peak cascade sizes) with ``eps_ratio``: ``eps*_D / eps*_M`` of each double
    network over the single matrix network of the same seed and size."""
    from dnet_jax.analysis.damage import sweep_damage

    out, sizes = [], {}
    for d in sweep_dirs:
        rows, more = sweep_damage(d, max_rigid_nodes=max_rigid_nodes)
        out += rows
        for k, v in more.items():
            sizes.setdefault(k, []).extend(v)
    return paired_ratio(out, "single-m", "eps_ratio"), sizes


def paired_ratio(rows: list[dict], reference: str, column: str) -> list[dict]:
    """``rows`` with ``column``: each double network's ``eps*`` over that of the ``reference``
    network of the same size and seed (None where either is missing); new dicts, the input
    unchanged."""
    ref = {(r["n_matrix"], r["seed"]): r.get("eps_star") for r in rows
           if r["network"] == reference}
    out = []
    for r in rows:
        m, e = ref.get((r["n_matrix"], r["seed"])), r.get("eps_star")
        if r["network"] != "double":
            value = None
        elif m and e is not None:
            value = e / m
        else:  # no reference run here: an earlier row's value stays
            value = r.get(column)
        out.append({**r, column: value})
    return out


def with_own_matrix(rows: list[dict], sweep_dirs: list[str]) -> list[dict]:
    """``rows`` and the ``double-m`` runs of ``sweep_dirs`` (each double network's own matrix
    bonds alone, `generate.NetworkSpec`; read from their ``summary.csv``, no damage columns),
    with ``eps_ratio_own``: ``eps*_D / eps*_M`` over the double network's own matrix of the
    same seed and size."""
    from dnet_jax.records.table import read_table

    own = [{**r, "inv_L": 1 / math.sqrt(r["n_matrix"])} for d in sweep_dirs
           for r in read_table(os.path.join(d, "summary.csv"))
           if r["network"] == "double-m" and r["status"] == "done"]
    return paired_ratio([r for r in rows if r["network"] != "double-m"] + own, "double-m",
                        "eps_ratio_own")


def merged(old_json: str, rows: list[dict]) -> list[dict]:
    """The rows of ``old_json`` (an earlier ``OUT.json``) that ``rows`` does not hold again
    (same network, size and seed), then ``rows``."""
    with open(old_json) as fh:
        old = json.load(fh)["rows"]
    key = lambda r: (r["network"], r["n_matrix"], r["seed"])  # noqa: E731
    new = {key(r) for r in rows}
    return [r for r in old if key(r) not in new] + rows


def summary(rows: list[dict], fit_up_to: int | None = None) -> tuple[list[str], dict]:
    from dnet_jax import analysis

    lines = ["| network | N_M | seeds | " + " | ".join(COLUMNS) + " | "
             + " | ".join(COUNTS) + " |", "|---" * (3 + len(COLUMNS) + len(COUNTS)) + "|"]
    fits = {}
    fitted = [r for r in rows if fit_up_to is None or r["n_matrix"] <= fit_up_to]
    for network in ("double", "single-s", "single-m", "double-m"):
        sizes = sorted({r["n_matrix"] for r in rows if r["network"] == network})
        for n in sizes:
            sel = [r for r in rows if r["network"] == network and r["n_matrix"] == n]
            cells = []
            for c in COLUMNS:
                v = np.array([float(r[c]) for r in sel if r.get(c) is not None
                              and np.isfinite(float(r[c]))])
                cells.append("–" if v.size == 0 else
                             f"{v.mean():.4g} ± {float(analysis.standard_error(v)):.2g}")
            for c in COUNTS:
                v = [r[c] for r in sel if r.get(c) is not None]
                cells.append("–" if not v else f"{sum(bool(x) for x in v)}/{len(v)}")
            lines.append(f"| {network} | {int(round(math.sqrt(n)))}^2 | {len(sel)} | "
                         + " | ".join(cells) + " |")
        for c in FIT:
            g = analysis.seed_means(fitted, "inv_L", c, network=network)
            if not g or len(g[0]["x"]) < 2:
                continue
            g = g[0]
            if len(g["x"]) >= 3:  # every size, leave-one-size-out errors (analysis.extrapolate)
                fits[(network, c)] = analysis.extrapolate(g["x"], g["mean"], g["sem"],
                                                          at=[1 / 320.0, 0.0])
    return lines, fits


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dirs", nargs="*", metavar="sweep_dir")
    ap.add_argument("--own-matrix", nargs="+", default=[], metavar="DIR",
                    help="sweeps of double-m networks (eps*_D over the double network's own "
                         "matrix: eps_ratio_own)")
    ap.add_argument("--fit-up-to", type=int, default=None, metavar="N_M",
                    help="fit only the sizes N_M <= this (default: all)")
    ap.add_argument("--max-rigid-nodes", type=int, default=None,
                    help="largest rigid cluster only below this many nodes (dense QR; "
                         "default rigidity.MAX_DENSE_NODES)")
    ap.add_argument("--rows", default=None, metavar="OLD.json",
                    help="add the rows of an earlier OUT.json (their run files need not exist)")
    ap.add_argument("-o", "--out", default="docs/finite_size")
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnet_jax import plot
    from dnet_jax.analysis.rigidity import MAX_DENSE_NODES

    rows, sizes = with_damage(args.sweep_dirs, args.max_rigid_nodes or MAX_DENSE_NODES)
    if args.rows:
        rows = merged(args.rows, rows)
    if args.own_matrix:
        rows = with_own_matrix(rows, args.own_matrix)
    lines, fits = summary(rows, args.fit_up_to)
    fit_lines = ["Fits `a + b / L` through every size; errors: the larger of the formal error "
                 "and the jackknife over the fits leaving one size out (`analysis.extrapolate`)."
                 "", "",
                 "| network | quantity | at N_M = 320^2 | leave-one-size-out range | "
                 "at infinite size | chi2/dof |", "|---|---|---|---|---|---|"]
    for (network, c), f in fits.items():
        x320, inf = f["at"]
        fit_lines.append(f"| {network} | {c} | {x320['value']:.4g} ± {x320['error']:.2g} | "
                         f"{min(x320['loo']):.4g} to {max(x320['loo']):.4g} | "
                         f"{inf['value']:.4g} ± {inf['error']:.2g} | {f['chi2_dof']:.2g} |")
    with open(args.out + ".md", "w") as fh:
        fh.write("\n".join(lines + [""] + fit_lines) + "\n")
    with open(args.out + ".json", "w") as fh:
        json.dump({"rows": rows, "fits": {f"{k[0]}:{k[1]}": v for k, v in fits.items()}}, fh,
                  indent=1, default=float)
    panels = ("eps_star", "sigma_star", "f", "eps_ratio_own", "rigidity_lost_eps",
              "max_cascade_before_peak")
    fig, axes = plt.subplots(2, 3, figsize=(15, 9))
    for ax, c in zip(axes.ravel(), panels):
        f = fits.get(("double", c))  # the star's error bar: leave-one-size-out included
        plot.finite_size(rows, c, f and {**f, "a_err": f["at"][1]["error"]}, ax=ax)
    fig.tight_layout()
    fig.savefig(args.out + ".png", dpi=110)
    if not args.rows:               # the old rows' cascade sizes are in their run files only
        fig, ax = plt.subplots(figsize=(6, 5))
        plot.cascade_ccdf({f"{net} {int(round(math.sqrt(n)))}^2": v
                           for (net, n), v in sorted(sizes.items()) if net != "single-m"}, ax=ax)
        ax.set_title("bonds broken per event before the peak (pooled over seeds)")
        fig.tight_layout()
        fig.savefig(args.out + "_cascades.png", dpi=110)
    print("\n".join(lines + [""] + fit_lines))


if __name__ == "__main__":
    main()
