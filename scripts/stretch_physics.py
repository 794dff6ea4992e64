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

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import numpy as np  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import analysis, generate, plot  # noqa: E402
from dnet_jax.records import run  # noqa: E402
from dnet_jax.records import runfile  # noqa: E402
from dnet_jax.analysis.summary import summarise  # noqa: E402
from dnet_jax.loading import strained_box  # noqa: E402
from dnet_jax.network import SACRIFICIAL  # noqa: E402
from dnet_jax.scenes.stretch import preset  # noqa: E402

NETWORKS = ("single-s", "single-m", "double")


def one_run(network, n, seed, protocol, out):
    """One network kind and seed stretched to failure (an existing finished run file is
    reused): `analysis.summarise`'s row, plus where the sacrificial breaks lie."""
    path = os.path.join(out, f"{network}_s{seed}.h5")
    spec = generate.NetworkSpec(network=network, n_matrix=n * n, M=3.0, mu_m=0.2, lam_m=3.0,
                                seed=seed)
    if runfile.run_status(path) != "done":
        net, _ = generate.build(spec)
        runfile.stretch_to_file(net, protocol, path, spec=spec)
    r = run.load_run(path)
    row = {**summarise(r), "network": network, "seed": seed, "path": path}
    net = r.network
    kind, active = np.asarray(net.kind), np.asarray(net.active)
    for name in ("peak", "end"):
        broken_s = active & ~r.snapshots[name]["intact"] & (kind == SACRIFICIAL)
        # where in the material (zero-strain positions: a broken-off piece relaxes and moves)
        row[f"localisation_{name}"] = analysis.localisation(net, net.positions, broken_s)
        row[f"n_broken_s_{name}"] = int(broken_s.sum())
    return row, r


def figures(runs, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2), sharey=False)
    for ax, network in zip(axes, NETWORKS):
        run = runs[network]
        plot.stress_strain(run.events["eps"], run.events["stress"][:, :, 1, 1], ax=ax)
        ax.set_title(network)
    fig.tight_layout()
    fig.savefig(os.path.join(out, "stress_strain.png"), dpi=110)
    plt.close(fig)
    fig, axes = plt.subplots(1, 4, figsize=(16, 6), gridspec_kw={"width_ratios": [1, 1, 1, 0.5]})
    panels = [("single-s", "end", False), ("single-s", "end", True), ("double", "peak", True),
              ("double", "peak", False)]
    for ax, (network, name, damage) in zip(axes, panels):
        run = runs[network]
        snap = run.snapshots[name]
        net = run.network.with_intact(snap["intact"])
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
            row, record = one_run(network, args.n, seed, protocol, args.out)
            first.setdefault(network, record)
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
            v = np.array([np.nan if r[k] is None else r[k] for r in sel], float)
            v = v[np.isfinite(v)]
            cells.append(f"{v.mean():.3f} ± {np.nan_to_num(analysis.standard_error(v)):.3f}"
                         if v.size else "–")
        perc = "/".join(str([r[f"percolates_sacrificial_{n}"] for r in sel])
                        for n in ("peak", "end"))
        print(f"| {network} | " + " | ".join(cells) + f" | {perc} |")


if __name__ == "__main__":
    main()
