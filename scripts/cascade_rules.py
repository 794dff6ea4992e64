"""Cascade rules compared on the same networks: quasistatic (most strained bond first), `all`
(every bond over threshold at once) and overdamped (the authors' rule, `dr/dt = F` while bonds
break), from sweep directories that differ only in the protocol's ``cascade``.

Each SWEEP_DIR is a ``dnet sweep`` output (its manifest names its cascade rule); points of one
network kind, size and seed in two directories are the same network (generation is bitwise
deterministic), so the rules are compared seed by seed: the table gives, per rule, network and
size, the means and standard errors over seeds of the failure point and of the cascades
(`damage.sweep_damage`), and the paired difference from the quasistatic rule. Writes
``OUT.md``, ``OUT.json`` (every row) and ``OUT.png`` (the distribution of pre-peak cascade
sizes per rule, `plot.cascade_ccdf`).

    for rule in quasistatic overdamped all; do
        dnet sweep --network single-s --n-matrix 4096 16384 --seeds 0-3 --preset fast \\
            --cascade $rule -o out/rules/single_$rule
    done
    dnet sweep --network double --n-matrix 2304 4096 --seeds 0-3 --preset fast \\
        --cascade overdamped -o out/rules/double_overdamped          # and --cascade all
    python scripts/cascade_rules.py out/rules/single_* out/rules/double_* out/finite_size \\
        --n-matrix 2304 4096 16384 -o docs/cascade_rules
"""

from __future__ import annotations

import argparse
import json
import math
import os

import numpy as np

COLUMNS = ("eps_star", "sigma_star", "f", "first_break_strain", "n_cascades",
           "max_cascade_before_peak", "mean_cascade", "max_cascade", "max_extent_before_peak",
           "cracks_peak", "largest_crack_peak", "rigidity_lost_eps")
PAIRED = ("eps_star", "sigma_star", "f", "max_cascade_before_peak")
RULES = ("quasistatic", "all", "overdamped")


def collect(dirs: list[str], where: dict | None = None) -> tuple[list[dict], dict]:
    """Rows of every directory (those ``where`` selects, `damage.sweep_damage`), tagged with
    its ``rule`` (first directory wins for a point that two hold), and the pooled pre-peak
    cascade sizes by ``(rule, network, n_matrix)``."""
    from dnet_jax.analysis.damage import sweep_damage

    rows, sizes, seen = [], {}, set()
    for d in dirs:
        with open(os.path.join(d, "manifest.json")) as fh:
            rule = json.load(fh)["protocol"]["cascade"]
        got, pooled = sweep_damage(d, where)
        for r in got:
            key = (rule, r["network"], r["n_matrix"], r["seed"])
            if r["network"] == "single-m" or key in seen:
                continue
            seen.add(key)
            rows.append({**r, "rule": rule, "sweep": d})
        for (net, n), v in pooled.items():
            if net != "single-m" and (rule, net, n) not in sizes:
                sizes[(rule, net, n)] = v
    return rows, sizes


def _cell(v) -> str:
    from dnet_jax import analysis

    v = np.asarray([float(x) for x in v if x is not None and np.isfinite(float(x))])
    return "–" if v.size == 0 else f"{v.mean():.4g} ± {float(analysis.standard_error(v)):.2g}"


def tables(rows: list[dict]) -> list[str]:
    groups = sorted({(r["network"], r["n_matrix"]) for r in rows})
    lines = ["| network | N_M | rule | seeds | " + " | ".join(COLUMNS) + " |",
             "|---" * (4 + len(COLUMNS)) + "|"]
    paired = ["| network | N_M | rule | seeds paired | "
              + " | ".join(f"d {c}" for c in PAIRED) + " |", "|---" * (4 + len(PAIRED)) + "|"]
    for net, n in groups:
        ref = {r["seed"]: r for r in rows if (r["network"], r["n_matrix"], r["rule"])
               == (net, n, "quasistatic")}
        for rule in RULES:
            sel = [r for r in rows if (r["network"], r["n_matrix"], r["rule"]) == (net, n, rule)]
            if not sel:
                continue
            size = f"{int(round(math.sqrt(n)))}^2"
            lines.append(f"| {net} | {size} | {rule} | {len(sel)} | "
                         + " | ".join(_cell(r.get(c) for r in sel) for c in COLUMNS) + " |")
            both = [r for r in sel if r["seed"] in ref]
            if rule != "quasistatic" and both:
                paired.append(f"| {net} | {size} | {rule} | {len(both)} | " + " | ".join(
                    _cell(float(r[c]) - float(ref[r["seed"]][c]) for r in both)
                    for c in PAIRED) + " |")
    return lines + ["", "Paired differences from the quasistatic rule (same network and seed):",
                    ""] + paired


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dirs", nargs="+")
    ap.add_argument("--network", nargs="+", default=["double", "single-s"])
    ap.add_argument("--n-matrix", type=int, nargs="+", default=None,
                    help="only these sizes (default: every size the directories hold)")
    ap.add_argument("-o", "--out", default="docs/cascade_rules")
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dnet_jax import plot

    where = {"network": args.network, **({"n_matrix": args.n_matrix} if args.n_matrix else {})}
    rows, sizes = collect(args.sweep_dirs, where)
    lines = tables(rows)
    with open(args.out + ".md", "w") as fh:
        fh.write("\n".join(lines) + "\n")
    with open(args.out + ".json", "w") as fh:
        json.dump({"rows": rows}, fh, indent=1, default=float)
    groups = sorted({(net, n) for _, net, n in sizes    # (panels with two rules or more)
                     if sum((rule, net, n) in sizes for rule in RULES) > 1})
    fig, axes = plt.subplots(1, len(groups), figsize=(5 * len(groups), 4.5), squeeze=False)
    for ax, (net, n) in zip(axes[0], groups):
        plot.cascade_ccdf({rule: sizes[(rule, net, n)] for rule in RULES
                           if (rule, net, n) in sizes}, ax=ax)
        ax.set_title(f"{net} {int(round(math.sqrt(n)))}^2: bonds per event before the peak")
    fig.tight_layout()
    fig.savefig(args.out + ".png", dpi=110)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
