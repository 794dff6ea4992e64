"""Which generation choice moves the matrix coordination z_m (issue 13, item 5).

The paper gives ``z_s = 5.42`` and ``z_m = 5.33`` without saying at which M. This script
generates matrix packings at ``N_M`` disks and reports ``z_m = 2 B_m / N_M``, the rattler share
and the mean coordination of pinned and free matrix nodes, for:

* the default generation (`generate.build`) at several M, and the single (unpinned) matrix;
* the matrix packing's area fraction ``phi_m`` (`NetworkSpec.phi_m`) at M = 3;
* two alternatives of the pinning that the paper's text allows, built here from the package's
  pieces (`generate.relax_packing`, `overlapping_pairs`) and not offered as options, since
  neither moves z_m (see ``docs/coordination.md``): the pinned disks' size class (that of the
  sacrificial disk, the default; all small; all large; shuffled), and ``assign``: relax an
  unpinned packing first, then move the nearest disks of each class onto the sacrificial
  nodes (an optimal assignment) and relax again.

    python scripts/coordination.py --n-matrix 4096 --seeds 0 1 2 3 -o docs/coordination

With ``--stretches A B`` it compares instead the stretch runs of two sweep directories seed by
seed (the double networks of one size; the same seeds), with each run's measured ``z_m``, and
writes ``OUT_stretch.md``:

    dnet sweep --network double --n-matrix 4096 --phi-m 1.05 --seeds 0-3 --preset fast \
        -o out/coordination/phi105
    python scripts/coordination.py --stretches out/finite_size out/coordination/phi105 \
        --n-matrix 4096 -o docs/coordination
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _stats(pairs, n_nodes, n_pin) -> dict:
    deg = np.bincount(np.asarray(pairs).ravel(), minlength=n_nodes)
    return {"z_m": 2 * len(pairs) / n_nodes, "rattlers": float(np.mean(deg < 3)),
            "z_pinned": float(deg[:n_pin].mean()) if n_pin else None,
            "z_free": float(deg[n_pin:].mean())}


def library(spec) -> dict:
    from dnet_jax import generate
    from dnet_jax.network import MATRIX

    net, report = generate.build(spec)
    matrix = np.asarray(net.kind) == MATRIX
    n_pin = report["N_S"] if spec.network == "double" else 0
    return _stats(np.asarray(net.bonds)[matrix], spec.n_matrix, n_pin)


def pinned_variant(spec, pin: str) -> dict:
    """The double network's matrix packing with the pinned disks' size class ``pin``
    (``"small"``, ``"large"``, ``"shuffled"``) or with the ``"assign"`` pinning."""
    from scipy.optimize import linear_sum_assignment

    from dnet_jax import generate as g

    k_s, k_m, _ = g._keys(spec.seed)
    n_s, n_m, side = spec.n_sacrificial, spec.n_matrix, spec.box_side
    r_s, r_m = g.disk_radius(n_s, side), g.disk_radius(n_m, side)
    sp_s = g._species(n_s)
    x_s, _ = g.relax_packing(g._random_positions(k_s, n_s, side), sp_s, r_s, side)
    sp_pin = {"small": np.zeros(n_s, np.int64), "large": np.ones(n_s, np.int64),
              "shuffled": np.random.default_rng(spec.seed).permutation(sp_s),
              "assign": sp_s}[pin]
    n_small_free = n_m // 2 - int((sp_pin == 0).sum())
    sp_m = np.concatenate([sp_pin, np.zeros(n_small_free, np.int64),
                           np.ones(n_m - n_s - n_small_free, np.int64)])
    x0 = g._random_positions(k_m, n_m, side)
    x0[:n_s] = x_s
    if pin == "assign":
        xu, _ = g.relax_packing(x0, sp_m, r_m, side)
        take = np.zeros(n_m, bool)
        order = np.empty(n_s, np.int64)
        for c in (0, 1):
            pins, cand = np.flatnonzero(sp_pin == c), np.flatnonzero(sp_m == c)
            d = x_s[pins][:, None, :] - xu[cand][None, :, :]
            d -= side * np.round(d / side)
            row, col = linear_sum_assignment((d**2).sum(-1))
            order[pins[row]] = cand[col]
        take[order] = True
        x0 = np.concatenate([x_s, xu[~take]])
        sp_m = np.concatenate([sp_pin, sp_m[~take]])
    pinned = np.arange(n_m) < n_s
    x_m, _ = g.relax_packing(x0, sp_m, r_m, side, pinned=pinned)
    pairs, _ = g.overlapping_pairs(x_m, sp_m, r_m, side)
    return _stats(pairs, n_m, n_s)


def cases(n_matrix: int, seeds) -> list[tuple[str, float, float, object]]:
    from dnet_jax.generate import NetworkSpec

    out = []
    for seed in seeds:
        for M in (2.0, 3.0, 5.0):
            spec = NetworkSpec(network="double", n_matrix=n_matrix, M=M, seed=seed)
            out.append(("default", M, 1.0, spec))
            out += [(pin, M, 1.0, spec) for pin in ("small", "large", "shuffled", "assign")]
        for phi in (1.02, 1.05):
            out.append(("default", 3.0, phi, NetworkSpec(network="double", n_matrix=n_matrix,
                                                         seed=seed, phi_m=phi)))
        out.append(("single-m", 3.0, 1.0, NetworkSpec(network="single-m", n_matrix=n_matrix,
                                                      seed=seed)))
    return out


STRETCH = ("z_m", "G", "G_S", "G_M", "eps_star", "sigma_star", "f", "first_break_strain",
           "n_cascades")


def stretches(dirs, n_matrix: int) -> list[str]:
    """Means ± standard errors over seeds of each directory's double networks of ``N_M =
    n_matrix``, and the paired differences of the second from the first."""
    import os

    from dnet_jax import analysis
    from dnet_jax.network import MATRIX
    from dnet_jax.records.run import load_run
    from dnet_jax.sweep.grid import read_table

    got = []
    for d in dirs:
        rows = {}
        for r in read_table(os.path.join(d, "summary.csv")):
            if (r["network"], r["n_matrix"], r["status"]) == ("double", n_matrix, "done"):
                kind = np.asarray(load_run(os.path.join(d, "runs", f"{r['point']}.h5"))
                                  .network.kind)
                rows[r["seed"]] = {**r, "z_m": 2 * float(np.sum(kind == MATRIX)) / n_matrix}
        got.append(rows)
    seeds = sorted(set(got[0]) & set(got[1]))

    def cell(v):
        v = np.asarray(v, float)
        return f"{v.mean():.4g} ± {float(analysis.standard_error(v)):.2g}"
    lines = [f"Double networks, N_M = {n_matrix}, seeds {seeds}: mean ± standard error.", "",
             "| sweep | " + " | ".join(STRETCH) + " |", "|---" * (1 + len(STRETCH)) + "|"]
    for d, rows in zip(dirs, got):
        lines.append(f"| {d} | " + " | ".join(cell([rows[s][c] for s in seeds])
                                            for c in STRETCH) + " |")
    lines.append("| paired difference | " + " | ".join(
        cell([got[1][s][c] - got[0][s][c] for s in seeds]) for c in STRETCH) + " |")
    return lines


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n-matrix", type=int, default=64**2)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("-o", "--out", default="docs/coordination")
    ap.add_argument("--stretches", nargs=2, metavar="SWEEP_DIR",
                    help="compare the stretch runs of two sweeps instead (OUT_stretch.md)")
    ap.add_argument("--tables-only", action="store_true",
                    help="rewrite OUT.md from the rows in OUT.json, generating nothing")
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    if args.stretches:
        lines = stretches(args.stretches, args.n_matrix)
        with open(args.out + "_stretch.md", "w") as fh:
            fh.write("\n".join(lines) + "\n")
        print("\n".join(lines))
        return
    rows = []
    if args.tables_only:
        with open(args.out + ".json") as fh:
            rows = json.load(fh)
        args.n_matrix, args.seeds = rows[0]["n_matrix"], sorted({r["seed"] for r in rows})
    for variant, M, phi, spec in ([] if args.tables_only else cases(args.n_matrix, args.seeds)):
        t = time.perf_counter()
        got = (library(spec) if variant in ("default", "single-m")
               else pinned_variant(spec, variant))
        rows.append({"variant": variant, "M": M, "phi_m": phi, "seed": spec.seed,
                     "n_matrix": spec.n_matrix, **got, "seconds": time.perf_counter() - t})
        print(json.dumps(rows[-1]), flush=True)
    keys = sorted({(r["variant"], r["M"], r["phi_m"]) for r in rows},
                  key=lambda k: (k[0] != "default", k[0], k[1], k[2]))
    lines = [f"N_M = {args.n_matrix}, seeds {args.seeds}; mean (min to max over seeds).", "",
             "| pinning | M | phi_m | z_m | z of pinned nodes | z of free nodes | rattlers |",
             "|---|---|---|---|---|---|---|"]
    for v, M, phi in keys:
        sel = [r for r in rows if (r["variant"], r["M"], r["phi_m"]) == (v, M, phi)]

        def cell(c, fmt="{:.3f}"):
            x = [r[c] for r in sel if r[c] is not None]
            return ("–" if not x else fmt.format(np.mean(x))
                    + f" ({fmt.format(min(x))} to {fmt.format(max(x))})")
        lines.append(f"| {v} | {'–' if v == 'single-m' else f'{M:g}'} | {phi:g} | {cell('z_m')} | "
                     f"{cell('z_pinned')} | {cell('z_free')} | {cell('rattlers', '{:.4f}')} |")
    def mean_z(v, M=3.0, phi=1.0):
        return float(np.mean([r["z_m"] for r in rows
                              if (r["variant"], r["M"], r["phi_m"]) == (v, M, phi)]))

    unpinned = mean_z("single-m")
    lines += ["", "Deficit against the unpinned matrix (z_unpinned - z_m) times M^2, the pinned "
              "disks' share inverted: " + ", ".join(
                  f"{(unpinned - mean_z('default', M)) * M**2:.2f} at M = {M:g}"
                  for M in (2.0, 3.0, 5.0))]
    with open(args.out + ".json", "w") as fh:
        json.dump(rows, fh, indent=1)
    with open(args.out + ".md", "w") as fh:
        fh.write("\n".join(lines) + "\n")
    print("\n".join(lines))

if __name__ == "__main__":
    main()
