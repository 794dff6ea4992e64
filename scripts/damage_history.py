"""The damage history of stretch runs on a strain grid: the fraction of sacrificial bonds broken
(``f``) and the load-bearing modulus of the intact sacrificial bonds alone, over its intact
value (`rigidity.load_bearing`, `damage.intact_after`), at the last event at or below each
strain (NaN past the strain a run has reached). Runs of different sizes (or cascade rules)
compared so: whether the damage accumulates the same way. Reads finished and running run
files alike (a running one up to its last checkpoint).

    python scripts/damage_history.py out/fs320/double/runs/b3666b63dd58.h5 \\
        out/finite_size/runs/*.h5 --network double --n-matrix 16384 102400 \\
        --strains 0.35 0.4 0.45 0.5 0.55 0.6 0.65 -o out/damage_history.json
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np


def history(path: str, strains, network: str, sizes=None) -> dict | None:
    """``f`` and ``G_S alone / G_S alone at the start`` at each of ``strains`` for one run
    (None unless it is of ``network`` and, if given, one of ``sizes``)."""
    from dnet_jax.analysis import damage
    from dnet_jax.analysis.rigidity import load_bearing
    from dnet_jax.records.run import load_run

    run = load_run(path)
    net, spec = run.network, run.spec
    if spec.get("network") != network or (sizes and spec.get("n_matrix") not in sizes):
        return None
    eps = np.asarray(run.events["eps"])
    # f over the events, as `analysis.failure` counts it: intact sacrificial bonds recorded
    # after each event over those at the start
    curve_f = 1.0 - np.asarray(run.events["n_intact"])[:, 0] / run.n_intact0[0]
    g0 = load_bearing(net, None)
    f, g = [], []
    for e in strains:
        if e > eps[-1]:              # not reached (yet): nothing to say
            f.append(float("nan"))
            g.append(float("nan"))
            continue
        before = np.flatnonzero(eps <= e)
        if before.size:
            f.append(float(curve_f[before[-1]]))
            intact = damage.intact_after(run, int(before[-1]))
        else:
            f.append(0.0)
            intact = np.asarray(net.intact, bool)
        g.append(float(load_bearing(net, intact) / g0) if g0 > 0 else float("nan"))
    return {"file": path, "network": spec.get("network"), "n_matrix": spec.get("n_matrix"),
            "seed": spec.get("seed"), "cascade": run.protocol.get("cascade", "quasistatic"),
            "eps_reached": float(eps[-1]), "f": f, "load_bearing_ratio": g,
            "curve_eps": eps.tolist(), "curve_f": curve_f.tolist()}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--network", default="double")
    ap.add_argument("--n-matrix", type=int, nargs="+", default=None)
    ap.add_argument("--strains", type=float, nargs="+", required=True)
    ap.add_argument("-o", "--out", default="out/damage_history.json")
    ap.add_argument("--plot", default=None, metavar="PNG",
                    help="also draw every run's f(eps) over its events, a colour per size "
                         "and rule (`plot.damage_curves`)")
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    rows = [r for r in (history(p, args.strains, args.network, args.n_matrix)
                        for p in args.runs) if r is not None]
    rows.sort(key=lambda r: (-r["n_matrix"], r["cascade"], r["seed"]))
    head = ", ".join(f"{e:g}" for e in args.strains)
    print(f"| N_M | seed | cascade | eps reached | f at eps = {head} | G_S alone / at the start, "
          "same strains |\n|---|---|---|---|---|---|")
    for r in rows:
        size = f"{int(round(math.sqrt(r['n_matrix'])))}^2"
        print(f"| {size} | {r['seed']} | {r['cascade']} | {r['eps_reached']:.3f} | "
              + " ".join(f"{x:.3f}" for x in r["f"]) + " | "
              + " ".join(f"{x:.3f}" for x in r["load_bearing_ratio"]) + " |")
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from dnet_jax import plot

        curves = {}
        for r in sorted(rows, key=lambda r: (r["n_matrix"], r["cascade"])):
            label = f"{int(round(math.sqrt(r['n_matrix'])))}^2" + (
                "" if r["cascade"] == "quasistatic" else f", {r['cascade']}")
            curves.setdefault(label, []).append((r["curve_eps"], r["curve_f"]))
        fig, ax = plt.subplots(figsize=(6, 4.5))
        plot.damage_curves(curves, ax=ax)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=110)
    with open(args.out, "w") as fh:
        json.dump({"strains": args.strains,
                   "rows": [{k: v for k, v in r.items() if not k.startswith("curve_")}
                            for r in rows]}, fh, indent=1)


if __name__ == "__main__":
    main()
