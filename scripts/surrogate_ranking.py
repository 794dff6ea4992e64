"""How well the differentiable toughness surrogate ranks real failure strains.

For each M and seed a double network is generated once; mu_m is then varied on that same
network, with the same origin bonds for the surrogate (paired). Each point gets the surrogate
A (propagator at x = +-1, linear response) and a real stretch to failure (preset fast) for
eps* and Sigma*. Prints Spearman rank correlations of -A with eps* (all points, and within
fixed M / fixed mu_m), writes JSON and a scatter plot.

    python scripts/surrogate_ranking.py [--n 32] [--M 2 3 4] [--mu-m 0.05 0.1 0.2 0.5 1.0]
                                        [--seeds 0 1] [--preset fast]
"""

from __future__ import annotations

import argparse
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
from scipy.stats import spearmanr  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import analysis, design, generate  # noqa: E402
from dnet_jax.response import implicit  # noqa: E402
from dnet_jax.design import surrogate  # noqa: E402
from dnet_jax.response.propagator import PropagatorSettings  # noqa: E402
from dnet_jax.scenes.stretch import preset, stretch  # noqa: E402


def failure_of(net, protocol):
    """eps*, Sigma* and f of a real stretch to failure of ``net``."""
    _, events = stretch(net, protocol)
    return analysis.failure(events, net)


def rho(a, b):
    r = spearmanr(a, b)
    return float(r.statistic), float(r.pvalue)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=32)
    p.add_argument("--M", type=float, nargs="+", default=[2.0, 3.0, 4.0])
    p.add_argument("--mu-m", type=float, nargs="+", default=[0.05, 0.1, 0.2, 0.5, 1.0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--preset", default="fast")
    p.add_argument("--stop-fraction", type=float, default=0.5,
                   help="stop once the stress is below this fraction of its peak: eps* is then "
                        "found, and a stiff matrix's post-failure remnant, where FIRE converges "
                        "slowly, is not run")
    p.add_argument("--n-origins", type=int, default=200)
    p.add_argument("-o", "--output", default="out/surrogate_ranking.json")
    p.add_argument("--figure", default="docs/surrogate_ranking.png")
    p.add_argument("--replot", action="store_true", help="only redraw the figure from --output")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)
    if args.replot:
        import json

        with open(args.output) as f:
            saved = json.load(f)
        args.M = sorted({r["M"] for r in saved["rows"]})
        args.mu_m = sorted({r["mu_m"] for r in saved["rows"]})
        return figure(saved["rows"], args, saved)
    protocol = preset(args.preset, stop_fraction=args.stop_fraction)
    objectives = jax.jit(design.objectives)
    rows = []
    for M in args.M:
        for seed in args.seeds:
            base, _ = generate.build(generate.NetworkSpec(network="double", n_matrix=args.n**2,
                                                          M=M, mu_m=0.2, seed=seed))
            setup = surrogate.neighbour_setup(base, PropagatorSettings(n_origins=args.n_origins,
                                                                      half_width=1, seed=seed))
            for mu_m in args.mu_m:
                net = implicit.with_stiffness(base, mu_m=mu_m)
                ob = objectives(net, setup)
                t = time.perf_counter()
                fail = failure_of(net, protocol)
                row = {"M": M, "mu_m": mu_m, "seed": seed, "A": float(ob.amplitude),
                       "share": float(ob.share), "G_D": float(ob.G_D),
                       "eps_star": fail["eps_star"], "sigma_star": fail["sigma_star"],
                       "f": fail["f"], "stretch_s": time.perf_counter() - t}
                rows.append(row)
                print(f"M={M:g} mu_m={mu_m:<5g} seed {seed}: A = {row['A']:.4f}, "
                      f"G_S/G_D = {row['share']:.3f}, eps* = {row['eps_star']:.3f}, "
                      f"Sigma* = {row['sigma_star']:.3f} ({row['stretch_s']:.1f} s)", flush=True)

    A = np.array([r["A"] for r in rows])
    eps = np.array([r["eps_star"] for r in rows])
    sig = np.array([r["sigma_star"] for r in rows])
    share = np.array([r["share"] for r in rows])
    out = {"all_points": {"n": len(rows), "rho(-A, eps*)": rho(-A, eps),
                          "rho(-A, Sigma*)": rho(-A, sig),
                          "rho(-share, eps*)": rho(-share, eps)}}
    within_M = [rho(-A[[r["M"] == M for r in rows]], eps[[r["M"] == M for r in rows]])[0]
                for M in args.M]
    within_mu = [rho(-A[[r["mu_m"] == m for r in rows]], eps[[r["mu_m"] == m for r in rows]])[0]
                 for m in args.mu_m]
    out["within_fixed_M"] = dict(zip(map(str, args.M), within_M))
    out["within_fixed_mu_m"] = dict(zip(map(str, args.mu_m), within_mu))
    print(f"\nN_M = {args.n}^2, preset {args.preset}, {len(rows)} runs")
    print(f"Spearman rho(-A, eps*) = {out['all_points']['rho(-A, eps*)'][0]:.3f} "
          f"(p = {out['all_points']['rho(-A, eps*)'][1]:.1e}); "
          f"rho(-A, Sigma*) = {out['all_points']['rho(-A, Sigma*)'][0]:.3f}; "
          f"for comparison rho(-G_S/G_D, eps*) = {out['all_points']['rho(-share, eps*)'][0]:.3f}")
    print("within fixed M (mu_m varies):",
          {k: round(v, 3) for k, v in out["within_fixed_M"].items()})
    print("within fixed mu_m (M varies):",
          {k: round(v, 3) for k, v in out["within_fixed_mu_m"].items()})
    write_json(args.output, {"N_M": args.n**2, "preset": args.preset, "rows": rows, **out})
    figure(rows, args, out)


def figure(rows, args, out):
    import os

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    A = np.array([r["A"] for r in rows])
    eps = np.array([r["eps_star"] for r in rows])
    os.makedirs(os.path.dirname(os.path.abspath(args.figure)), exist_ok=True)
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    for M, marker in zip(args.M, "osD^v"):
        sel = np.array([r["M"] == M for r in rows])
        sc = ax.scatter(A[sel], eps[sel], c=np.log10([r["mu_m"] for r in np.array(rows)[sel]]),
                        marker=marker, cmap="viridis", vmin=np.log10(min(args.mu_m)),
                        vmax=np.log10(max(args.mu_m)), label=f"M = {M:g}")
    fig.colorbar(sc, ax=ax, label=r"$\log_{10} \mu_m$")
    ax.set_xlabel("surrogate A (propagator at x = ±1)")
    ax.set_ylabel(r"measured failure strain $\epsilon^*$")
    ax.set_title(f"Spearman rho(-A, eps*) = {out['all_points']['rho(-A, eps*)'][0]:.2f}")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(args.figure, dpi=110)


if __name__ == "__main__":
    main()
