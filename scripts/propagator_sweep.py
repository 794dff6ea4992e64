"""The M and mu_m dependence of the stress propagator and of G_S/G_D (paper Fig. 3, Fig. 4e, f).

For each seed: the single sacrificial network and double networks at M in {2, 3, 4, 5}
(mu_m = 0.2); then mu_m in {0.001, 0.01, 0.05, 0.2, 1.0} at M = 3 on the *same* network with
the *same* origin bonds (drawn at mu_m = 0.2), so the mu_m comparison is paired; the two
smallest check the paper's limit, the single network's propagator as mu_m -> 0. The maps of
the figure are the paper's: the single network and the double network at M = 5
(``--map-M``). Each propagator is the linear one (sparse LU); each G comes from linear response
(CG). The decay along x is fitted with
a power law and compared with Eshelby's x^-2. Writes a JSON file and two figures.

    python scripts/propagator_sweep.py [--n 96] [--seeds 0 1 2] [--n-origins 200]
"""

from __future__ import annotations

import argparse
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import analysis, generate, plot, response  # noqa: E402
from dnet_jax.response import implicit  # noqa: E402
from dnet_jax.response.propagator import PropagatorSettings, propagator  # noqa: E402


def sem(v):
    """Standard error over seeds (axis 0); 0 for one seed (the tables print no spread)."""
    return np.nan_to_num(analysis.standard_error(v, axis=0))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=96)
    p.add_argument("--M", type=float, nargs="+", default=[2.0, 3.0, 4.0, 5.0])
    p.add_argument("--mu-m", type=float, nargs="+", default=[0.001, 0.01, 0.05, 0.2, 1.0])
    p.add_argument("--map-M", type=float, default=5.0,
                   help="the double network whose maps the figure draws (the paper's M = 5)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--n-origins", type=int, default=200)
    p.add_argument("-o", "--output", default="out/propagator_sweep.json")
    p.add_argument("--figures", default="docs")
    args = p.parse_args(argv)
    if args.map_M not in args.M:
        p.error(f"--map-M {args.map_M:g} must be one of --M {args.M}")
    if 3.0 not in args.M:
        p.error(f"--M must include 3 (the mu_m sweep is at M = 3), got {args.M}")
    warnings.simplefilter("ignore", RuntimeWarning)
    rows = []

    def record(case, value, seed, net, r, wall, origins_from=None):
        g = response.moduli_jit(net)
        row = {"case": case, "value": value, "seed": seed, "wall_s": wall,
               "n_origins": r["n_origins"], "x": r["x"].tolist(),
               "dsigma_sb": r["dsigma_sb_profile"].tolist(),
               "dsigma_sb_sem": r["dsigma_sb_profile_sem"].tolist(),
               "dsigma_yy": r["dsigma_yy_profile"].tolist(),
               "map_sb": r["dsigma_sb"].tolist(), "map_yy": r["dsigma_yy"].tolist(),
               "G_D": float(g.G), "G_S": float(g.G_sacrificial), "G_M": float(g.G_matrix),
               "cg_converged": bool(g.solve.converged), "paired_with": origins_from}
        h = len(r["x"]) // 2
        sb = r["dsigma_sb_profile"]
        row["at_pm1"] = float(0.5 * (sb[h - 1] + sb[h + 1]))
        rows.append(row)
        print(f"{case:>6} {value:<5g} seed {seed}: P(+-1) = {row['at_pm1']:.4f}, "
              f"G_S/G_D = {row['G_S'] / row['G_D']:.3f} ({wall:.1f} s)", flush=True)

    for seed in args.seeds:
        spec = dict(n_matrix=args.n**2, seed=seed)
        net, _ = generate.build(generate.NetworkSpec(network="single-s", M=3.0, **spec))
        t = time.perf_counter()
        r = propagator(net, PropagatorSettings(n_origins=args.n_origins, seed=seed))
        record("single", 0.0, seed, net, r, time.perf_counter() - t)
        for M in args.M:
            net, _ = generate.build(generate.NetworkSpec(network="double", M=M, mu_m=0.2, **spec))
            t = time.perf_counter()
            r = propagator(net, PropagatorSettings(n_origins=args.n_origins, seed=seed))
            record("M", M, seed, net, r, time.perf_counter() - t)
            if M == 3.0:
                origins = r["origins"]
                for mu_m in args.mu_m:
                    other = implicit.with_stiffness(net, mu_m=mu_m)
                    t = time.perf_counter()
                    r2 = propagator(other, PropagatorSettings(n_origins=args.n_origins, seed=seed),
                                    origins=origins)
                    record("mu_m", mu_m, seed, other, r2, time.perf_counter() - t, "M=3, mu_m=0.2")

    # ---- summaries over seeds
    groups = {}
    order = {"single": 0, "M": 1, "mu_m": 2}
    for row in sorted(rows, key=lambda r: (order[r["case"]], r["value"], r["seed"])):
        groups.setdefault((row["case"], row["value"]), []).append(row)
    summary = []
    print(f"\nN_M = {args.n}^2, {len(args.seeds)} seeds; P = dsigma_sb profile at y = 0")
    print("| network | P(x = +-1) | ratio to single | decay exponent p (x = 1..6) | G_S/G_D |")
    print("|---|---|---|---|---|")
    for (case, value), rs in groups.items():
        x = np.asarray(rs[0]["x"])
        prof = np.mean([r["dsigma_sb"] for r in rs], 0)
        prof_sem = sem([r["dsigma_sb"] for r in rs])
        fit = analysis.decay_exponent(x, prof, prof_sem)
        pm1 = [r["at_pm1"] for r in rs]
        ratio = [r["G_S"] / r["G_D"] for r in rs]
        ratios_to_single = [r["at_pm1"] / s["at_pm1"] for r, s in
                            zip(rs, groups[("single", 0.0)])]
        item = {"case": case, "value": value, "P_pm1": float(np.mean(pm1)),
                "P_pm1_sem": float(sem(np.asarray(pm1)[:, None])[0]),
                "ratio_to_single": float(np.mean(ratios_to_single)),
                "ratio_to_single_sem": float(sem(np.asarray(ratios_to_single)[:, None])[0]),
                "decay": fit, "G_S/G_D": float(np.mean(ratio)),
                "G_S/G_D_sem": float(sem(np.asarray(ratio)[:, None])[0]),
                "profile": prof.tolist(), "profile_sem": prof_sem.tolist()}
        summary.append(item)
        name = "single S" if case == "single" else f"{case} = {value:g}"
        print(f"| {name} | {item['P_pm1']:.4f} ± {item['P_pm1_sem']:.4f} | "
              f"{item['ratio_to_single']:.3f} ± {item['ratio_to_single_sem']:.3f} | "
              f"{fit['p']:.2f} ± {fit['p_err']:.2f} (|x| = {fit['x']}) | "
              f"{item['G_S/G_D']:.3f} ± {item['G_S/G_D_sem']:.3f} |")
    # paired mu_m differences: the same origins, so the seed-to-seed noise cancels
    base = ({r["seed"]: r["at_pm1"] for r in groups[("mu_m", 0.2)]}
            if ("mu_m", 0.2) in groups else {})
    for (case, value), rs in groups.items():
        if case == "mu_m" and value != 0.2 and base:
            d = [r["at_pm1"] - base[r["seed"]] for r in rs]
            print(f"paired P(+-1; mu_m = {value:g}) - P(+-1; 0.2) = {np.mean(d):+.4f} "
                  f"± {sem(np.asarray(d)[:, None])[0]:.4f}")
    write_json(args.output, {"N_M": args.n**2, "seeds": args.seeds, "rows": rows,
                             "summary": summary})
    figures(args, groups)


def figures(args, groups):
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(args.figures, exist_ok=True)
    fig, axes = plt.subplots(2, 3, figsize=(15, 9.5))
    single, double = groups[("single", 0.0)], groups.get(("M", args.map_M))
    x = np.asarray(single[0]["x"])
    for col, (rs, title) in enumerate(((single, "single sacrificial"),
                                       (double, f"double, M = {args.map_M:g}, mu_m = 0.2"))):
        for row, (key, lab) in enumerate((("map_yy", r"$\delta\Sigma_{yy}$ per bond"),
                                          ("map_sb", r"$\delta\sigma_{sb}$"))):
            plot.propagator_map(x, np.mean([r[key] for r in rs], 0), ax=axes[row, col],
                                label=lab + r" / $\sigma_{sb}^0$")
            axes[row, col].set_title(f"{'abcd'[2 * row + col]}) {title}")
    ax = axes[0, 2]
    for key, lab in [(("single", 0.0), "single S")] + [(("M", m), f"M = {m:g}") for m in args.M]:
        rs = groups[key]
        plot.propagator_profile(x, np.mean([r["dsigma_sb"] for r in rs], 0),
                                sem([r["dsigma_sb"] for r in rs]), ax=ax, label=lab)
    ax.set_title("e) mu_m = 0.2")
    ax = axes[1, 2]
    for key, lab in [(("single", 0.0), "single S")] + [(("mu_m", m), f"mu_m = {m:g}")
                                                       for m in args.mu_m]:
        rs = groups[key]
        plot.propagator_profile(x, np.mean([r["dsigma_sb"] for r in rs], 0),
                                sem([r["dsigma_sb"] for r in rs]), ax=ax, label=lab)
    ax.set_title("f) M = 3")
    fig.tight_layout()
    fig.savefig(os.path.join(args.figures, "propagator_fig3.png"), dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    for key, lab in [(("single", 0.0), "single S")] + [(("M", m), f"M = {m:g}") for m in args.M]:
        rs = groups[key]
        plot.propagator_decay(x, np.mean([r["dsigma_sb"] for r in rs], 0),
                              sem([r["dsigma_sb"] for r in rs]), ax=axes[0], label=lab)
    axes[0].set_title("decay along x (dashed: Eshelby x^-2)")
    for ax, case, lab in ((axes[1], "M", "M  (mu_m = 0.2)"), (axes[2], "mu_m", "mu_m  (M = 3)")):
        vals = sorted(v for c, v in groups if c == case)
        ratio = [[r["G_S"] / r["G_D"] for r in groups[(case, v)]] for v in vals]
        plot.modulus_ratio(vals, [np.mean(q) for q in ratio],
                           [sem(np.asarray(q)[:, None])[0] for q in ratio], ax=ax, xlabel=lab)
    axes[1].set_title("e) G_S / G_D against M")
    axes[2].set_title("f) G_S / G_D against mu_m")
    axes[2].set_xscale("log")
    fig.tight_layout()
    fig.savefig(os.path.join(args.figures, "propagator_decay_moduli.png"), dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
