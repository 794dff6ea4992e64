"""The paper's central experiment over seeds: single sacrificial, single matrix and double networks
stretched to failure (M = 3, mu_m = 0.2, lam_m = 3; paper Figs. 1, 2 and the top of Fig. 4).

For each network kind and seed: G (initial slope), eps*, Sigma*, the 10 % drop strain, f (the
broken sacrificial fraction at eps*), whether the intact sacrificial network percolates along y
at eps* and at the end, and how localised the sacrificial breaks are along y
(`analysis.localisation`: ~1 for a crack across the stretch, ~1/sqrt(n) for diffuse damage).
Run files go to ``<out>/<network>_s<seed>.h5`` (an existing complete file is reused); the
summary to ``<out>/physics.json``; the figures to ``<out>/*.png``.

    python scripts/stretch_physics.py [--n 48] [--seeds 0 1 2] [--preset fast] [--out out/physics]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import analysis, generate, plot, runfile  # noqa: E402
from dnet_jax.energy import strained_box  # noqa: E402
from dnet_jax.network import SACRIFICIAL  # noqa: E402
from dnet_jax.scenes.stretch import preset  # noqa: E402

NETWORKS = ("single-s", "single-m", "double")


def one_run(network, n, seed, protocol, out):
    path = os.path.join(out, f"{network}_s{seed}.h5")
    spec = generate.NetworkSpec(network=network, n_matrix=n * n, M=3.0, mu_m=0.2, lam_m=3.0,
                                seed=seed)
    wall = float("nan")
    if not (os.path.exists(path) and "end" in runfile.read_run(path)["snapshots"]):
        net, _ = generate.build(spec)
        t = time.perf_counter()
        runfile.stretch_to_file(net, protocol, path, spec=spec)
        wall = time.perf_counter() - t
    run = runfile.read_run(path)
    net = run["network"]
    kind = np.asarray(net.kind)
    n0 = [int((np.asarray(net.active) & (kind == k)).sum()) for k in (0, 1)]
    ev = runfile.events_of(run)
    out_row = {k: v for k, v in analysis.failure(ev, net).items() if not k.startswith("cascade_")}
    out_row.update(network=network, seed=seed, wall_s=wall, path=path,
                   relaxations=int(run["events"]["relaxations"].sum()),
                   fire_steps=int(run["events"]["fire_steps"].sum()),
                   events=int(run["events"]["eps"].size),
                   breaks=int(run["events"]["broke"].sum()))
    for name in ("peak", "end"):
        snap = run["snapshots"][name]
        intact = snap["intact"]
        out_row[f"percolates_{name}"] = (analysis.percolates(
            net.with_intact(intact), snap["positions"], kind=SACRIFICIAL) if n0[0] else None)
        broken_s = np.asarray(net.active) & ~intact & (kind == SACRIFICIAL)
        # where in the material (zero-strain positions: a broken-off piece relaxes and moves)
        out_row[f"localisation_{name}"] = analysis.localisation(net, net.positions, broken_s)
        out_row[f"n_broken_s_{name}"] = int(broken_s.sum())
    return out_row, run


def figures(runs, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), sharey=False)
    for ax, network in zip(axes, NETWORKS):
        run = runs[network]
        plot.stress_strain(run["events"]["eps"], run["events"]["stress"][:, :, 1, 1], ax=ax)
        ax.set_title(network)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "stress_strain.png"), dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 4, figsize=(16, 6), gridspec_kw={"width_ratios": [1, 1, 1, 0.5]})
    panels = [("single-s", "end", False), ("single-s", "end", True), ("double", "peak", True),
              ("double", "peak", False)]
    for ax, (network, name, damage) in zip(axes, panels):
        run = runs[network]
        snap = run["snapshots"][name]
        net = run["network"].with_intact(snap["intact"])
        if damage:  # the sacrificial network at zero strain: intact red, broken grey
            sac = eqx.tree_at(lambda n: n.bond_valid, net,
                              net.bond_valid & (net.kind == SACRIFICIAL))
            plot.network(sac, ax=ax, show_broken=True)
            ax.set_title(f"{network}: sacrificial bonds broken\nat {name} "
                         f"(eps = {snap['eps']:.3f}), zero-strain positions", fontsize=9)
        else:
            plot.network(net, snap["positions"], strained_box(net.box, snap["eps"]), ax=ax)
            ax.set_title(f"{network}, {name}: eps = {snap['eps']:.3f}", fontsize=9)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "snapshots.png"), dpi=110)
    plt.close(fig)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=48)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--preset", default="fast")
    p.add_argument("--max-strain", type=float, default=3.0)
    p.add_argument("--networks", nargs="+", default=list(NETWORKS))
    p.add_argument("--out", default="out/physics")
    args = p.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    protocol = preset(args.preset, max_strain=args.max_strain)
    rows, first = [], {}
    for network in args.networks:
        for seed in args.seeds:
            row, run = one_run(network, args.n, seed, protocol, args.out)
            first.setdefault(network, run)
            rows.append(row)
            print(json.dumps(row), flush=True)
    write_json(os.path.join(args.out, "physics.json"),
               {"N_M": args.n**2, "preset": args.preset, "rows": rows})
    if all(k in first for k in NETWORKS):
        figures(first, args.out)
    keys = ("G", "eps_star", "sigma_star", "eps_drop10", "f", "localisation_end")
    print(f"\nN_M = {args.n}^2, seeds {args.seeds}, preset {args.preset}: mean ± standard error")
    print("| network | " + " | ".join(keys) + " | percolates at eps* / end |")
    print("|---|" + "---|" * (len(keys) + 1))
    for network in args.networks:
        sel = [r for r in rows if r["network"] == network]
        cells = []
        for k in keys:
            v = np.array([r[k] for r in sel], float)
            cells.append(f"{np.nanmean(v):.3f} ± {np.nanstd(v) / np.sqrt(max(len(v) - 1, 1)):.3f}")
        perc = "/".join(str([r[f"percolates_{n}"] for r in sel]) for n in ("peak", "end"))
        print(f"| {network} | " + " | ".join(cells) + f" | {perc} |")


if __name__ == "__main__":
    main()
