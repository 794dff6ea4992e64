"""Coordination numbers and moduli of generated double networks, over seeds.

For each M and seed: generate a double network (mu_m = 0.2 by default), measure z_s, z_m and
rattlers, and the linear-response moduli G_D, its shares G_S and G_M, their ratios and each
network alone. Prints a table and writes JSON.

    python scripts/measure_networks.py [--n 96] [--M 3 5] [--seeds 0 1 2] [-o out/networks.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from dnet_jax import generate, network, response  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=96, help="N_M = n**2")
    p.add_argument("--M", type=float, nargs="+", default=[3.0, 5.0])
    p.add_argument("--mu-m", type=float, default=0.2)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("-o", "--output", default="out/networks.json")
    args = p.parse_args(argv)
    rows = []
    for M in args.M:
        for seed in args.seeds:
            t = time.perf_counter()
            net, rep = generate.build(generate.NetworkSpec(
                n_matrix=args.n**2, M=M, mu_m=args.mu_m, seed=seed))
            gen_s = time.perf_counter() - t
            t = time.perf_counter()
            mod = response.modulus_report(net)
            row = {"M": M, "seed": seed, "N_M": args.n**2, "M_effective": rep["M_effective"],
                   "generation_s": gen_s, "modulus_s": time.perf_counter() - t}
            row.update(network.coordination(net))
            row.update({k: v for k, v in mod.items()})
            rows.append(row)
            print(json.dumps(row), flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.output)), exist_ok=True)
    with open(args.output, "w") as f:
        json.dump(rows, f, indent=1)
    keys = ["z_s", "z_m", "rattlers_s", "rattlers_m", "G_D", "G_S", "G_M", "G_D/G_S", "G_D/G_M",
            "G_S_alone", "G_M_alone"]
    print(f"\nN_M = {args.n}^2, mu_m = {args.mu_m}: mean +- std over seeds {args.seeds}")
    for M in args.M:
        sel = [r for r in rows if r["M"] == M]
        print(f"M = {M}: " + ", ".join(
            f"{k} = {np.mean([r[k] for r in sel]):.4g} +- {np.std([r[k] for r in sel]):.2g}"
            for k in keys))


if __name__ == "__main__":
    main()
