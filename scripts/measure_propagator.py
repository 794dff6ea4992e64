"""Stress-propagator profiles at y = 0 for the single sacrificial network and double networks
of several M (mu_m = 0.2), over seeds (paper Fig. 3e): the values at x = +-1 and their ratios.

    python scripts/measure_propagator.py [--n 96] [--M 3 5] [--seeds 0 1 2] [--n-origins 200]
"""

from __future__ import annotations

import argparse
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import generate  # noqa: E402
from dnet_jax.response.propagator import PropagatorSettings, propagator  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=96)
    p.add_argument("--M", type=float, nargs="+", default=[3.0, 5.0])
    p.add_argument("--mu-m", type=float, default=0.2)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--n-origins", type=int, default=200)
    p.add_argument("-o", "--output", default="out/propagator.json")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)
    cases = [("single-s", 3.0)] + [("double", m) for m in args.M]
    rows = []
    for network, M in cases:
        for seed in args.seeds:
            net, _ = generate.build(generate.NetworkSpec(network=network, n_matrix=args.n**2, M=M,
                                                         mu_m=args.mu_m, seed=seed))
            t = time.perf_counter()
            r = propagator(net, PropagatorSettings(n_origins=args.n_origins, seed=seed))
            wall = time.perf_counter() - t
            h = len(r["x"]) // 2
            sb = r["dsigma_sb_profile"]
            row = {"network": network, "M": M, "seed": seed, "wall_s": wall,
                   "n_origins": r["n_origins"], "x": r["x"].tolist(), "dsigma_sb": sb.tolist(),
                   "dsigma_sb_sem": r["dsigma_sb_profile_sem"].tolist(),
                   "dsigma_yy": r["dsigma_yy_profile"].tolist(),
                   "at_pm1": float(0.5 * (sb[h - 1] + sb[h + 1]))}
            rows.append(row)
            print(f"{network:>8} M={M:g} seed {seed}: dsigma_sb(x=-1, 0, +1) = "
                  f"{sb[h - 1]:.4f} {sb[h]:.4f} {sb[h + 1]:.4f}  ({r['n_origins']} origins, "
                  f"{wall:.1f} s)", flush=True)
    write_json(args.output, {"N_M": args.n**2, "mu_m": args.mu_m, "rows": rows})
    ref = np.mean([r["at_pm1"] for r in rows if r["network"] == "single-s"])
    print(f"\nN_M = {args.n}^2, mean over seeds of dsigma_sb at x = +-1 (and ratio to single S):")
    for network, M in cases:
        v = np.array([r["at_pm1"] for r in rows if r["network"] == network and r["M"] == M])
        name = network if network == "single-s" else f"double M={M:g}"
        sem = v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0
        print(f"| {name} | {v.mean():.4f} ± {sem:.4f}"
              f" | {v.mean() / ref:.3f} |")


if __name__ == "__main__":
    main()
