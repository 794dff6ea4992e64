"""Speed against accuracy of the stretch protocol's knobs, against the strict protocol.

A fixed small double network (M = 3, mu_m = 0.2, lam_m = 3) and the single sacrificial network of
the same seed are stretched to failure under the strict protocol (d_eps 1e-3, force_tol 1e-6,
root_tol 1e-8, bisection, affine warm start, quasistatic cascade) and under each variant.

Reported per variant: wall time as a ratio to the strict run measured in the same process;
relaxations and FIRE steps; the errors in eps*, Sigma*, G and f relative to the strict run; the
mean and largest cascade; and two curve errors, max |Sigma - Sigma_ref| / Sigma*_ref over the
sparser curve's strains up to the earlier failure strain, against the strict run (``curve``) and
against a converged reference (force_tol 1e-10, ``vs conv``), which shows how far the strict
protocol itself is from the exact quasistatic path.

    python scripts/bench_protocol.py [--n 24] [--seed 0] [--networks double single-s]
        [--variants strict "preset fast" ...] [--max-strain 3] [--no-converged]
        [-o out/bench_protocol.json]

Prefix with ``taskset -c 0`` to measure on one core.
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from _bench import machine, write_json  # noqa: E402
from dnet_jax import analysis, generate  # noqa: E402
from dnet_jax.scenes import stretch  # noqa: E402
from dnet_jax.scenes.stretch import PRESETS, advance_jit, initial_state, preset  # noqa: E402

CONVERGED = {"force_tol": 1e-10, "root_method": "secant", "warm_start": "extrapolate"}
# (each of its events is a strict-grid equilibrium: no max_skip, so its curve is fully sampled)
VARIANTS = {  # name -> (protocol overrides, dtype)
    "strict": ({}, "float64"),
    "converged (force_tol=1e-10)": (CONVERGED, "float64"),
    "d_eps=2e-3": ({"d_eps": 2e-3}, "float64"),
    "d_eps=5e-3": ({"d_eps": 5e-3}, "float64"),
    "force_tol=1e-5": ({"force_tol": 1e-5}, "float64"),
    "force_tol=1e-7": ({"force_tol": 1e-7}, "float64"),
    "force_tol=1e-8": ({"force_tol": 1e-8}, "float64"),
    "root_tol=1e-6": ({"root_tol": 1e-6}, "float64"),
    "root_method=secant": ({"root_method": "secant"}, "float64"),
    "warm_start=extrapolate": ({"warm_start": "extrapolate"}, "float64"),
    "max_skip=50": ({"max_skip": 50}, "float64"),
    "secant+extrapolate": ({"root_method": "secant", "warm_start": "extrapolate"}, "float64"),
    "cascade=all": ({"cascade": "all"}, "float64"),
    "cascade=overdamped": ({"cascade": "overdamped"}, "float64"),
    "float32 (force/root_tol=1e-5)": ({"force_tol": 1e-5, "root_tol": 1e-5}, "float32"),
    "fire_alpha=0.2": ({"fire_alpha": 0.2}, "float64"),
    **{f"preset {k}": (v, "float64") for k, v in PRESETS.items() if k != "strict"},
    "preset fast, fire_alpha=0.2": ({**PRESETS["fast"], "fire_alpha": 0.2}, "float64"),
    "preset accurate, fire_alpha=0.2": ({**PRESETS["accurate"], "fire_alpha": 0.2}, "float64"),
}


def run(net, proto):
    jax.block_until_ready(advance_jit(initial_state(net), proto))  # compile outside the timing
    t = time.perf_counter()
    _, events = stretch(net, proto)
    wall = time.perf_counter() - t
    c = analysis.curves(events)
    return wall, analysis.failure(events, net), c["eps"], c["sigma"][:, 0], events


def curve_error(ref, eps, sig, fail):
    """max |Sigma(eps) - Sigma_ref(eps)| / Sigma*_ref up to the earlier failure strain
    (`analysis.curve_error`)."""
    r_eps, r_sig, r_fail = ref
    return analysis.curve_error(r_eps, r_sig, eps, sig,
                                eps_max=min(fail["eps_star"], r_fail["eps_star"]),
                                scale=r_fail["sigma_star"])


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=24)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-strain", type=float, default=3.0)
    p.add_argument("--networks", nargs="+", default=["double", "single-s"])
    p.add_argument("--variants", nargs="+", default=list(VARIANTS),
                   help="names from VARIANTS (strict always runs first, as the baseline)")
    p.add_argument("--no-converged", action="store_true",
                   help="skip the converged reference run (no 'vs conv' column)")
    p.add_argument("-o", "--output", default="out/bench_protocol.json")
    args = p.parse_args(argv)
    names = ["strict"] + [v for v in args.variants if v != "strict"]
    if "converged (force_tol=1e-10)" not in names and not args.no_converged:
        names.insert(1, "converged (force_tol=1e-10)")
    rows = []
    for network in args.networks:
        net, _ = generate.build(generate.NetworkSpec(network=network, n_matrix=args.n**2, M=3.0,
                                                     mu_m=0.2, lam_m=3.0, seed=args.seed))
        ref = conv = None
        for name in names:
            kw, dtype = VARIANTS[name]
            proto = preset("strict", max_strain=args.max_strain, **kw)
            wall, fail, eps, sig, events = run(net.astype(jnp.dtype(dtype)), proto)
            sizes = np.asarray(fail["cascade_sizes"])
            row = {"network": network, "variant": name, "wall_s": wall, "events": len(events),
                   "break_events": fail["n_cascades"],
                   "relaxations": int(sum(int(e.relaxations) for e in events)),
                   "fire_steps": int(sum(int(e.fire_steps) for e in events)),
                   "converged": all(bool(e.converged) for e in events),
                   "mean_cascade": float(sizes.mean()) if sizes.size else 0.0,
                   "max_cascade": int(sizes.max()) if sizes.size else 0,
                   **{k: fail[k] for k in ("eps_star", "sigma_star", "G", "f")}}
            if ref is None:
                ref = (eps, sig, fail, wall)
            if name.startswith("converged"):
                conv = (eps, sig, fail)
            row["time_ratio"] = wall / ref[3]
            for k in ("eps_star", "sigma_star", "G", "f"):
                row[f"err_{k}"] = (abs(fail[k] - ref[2][k]) / abs(ref[2][k])
                                   if ref[2][k] else abs(fail[k]))
            row["err_curve"] = curve_error(ref[:3], eps, sig, fail)
            row["err_curve_conv"] = curve_error(conv, eps, sig, fail) if conv else float("nan")
            rows.append(row)
            print(json.dumps(row), flush=True)
    write_json(args.output, {"N_M": args.n**2, "seed": args.seed, "max_strain": args.max_strain,
                             "rows": rows})
    print(f"\nN_M = {args.n}^2, seed {args.seed}; {machine()}")
    print("| network | variant | time s | x strict | relax. | FIRE steps | eps* | err eps* | "
          "err Sigma* | err G | err f | cascades mean/max | curve | vs conv |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['network']} | {r['variant']} | {r['wall_s']:.1f} | {r['time_ratio']:.2f} | "
              f"{r['relaxations']} | {r['fire_steps']:.2e} | {r['eps_star']:.4f} | "
              f"{r['err_eps_star']:.1e} | {r['err_sigma_star']:.1e} | {r['err_G']:.1e} | "
              f"{r['err_f']:.1e} | {r['mean_cascade']:.2f}/{r['max_cascade']} | "
              f"{r['err_curve']:.1e} | {r['err_curve_conv']:.1e} |")


if __name__ == "__main__":
    main()
