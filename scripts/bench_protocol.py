"""Speed against accuracy of the stretch protocol's knobs, against the strict protocol.

A fixed small double network (M = 3, mu_m = 0.2, lam_m = 3) and the single sacrificial network of
the same seed are stretched to failure under the strict protocol (d_eps 1e-3, force_tol 1e-6,
root_tol 1e-8, quasistatic cascade) and under each variant. Reported per variant: wall time as a
ratio to the strict run measured in the same process, and the errors in eps*, Sigma*, G, f and
in the stress-strain curve (max |Sigma - Sigma_strict| / Sigma*_strict on the strict strains up to
the earlier of the two failure strains).

    python scripts/bench_protocol.py [--n 24] [--seed 0] [-o out/bench_protocol.json]
"""

from __future__ import annotations

import argparse
import json
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import analysis, generate  # noqa: E402
from dnet_jax.scenes import StretchProtocol, stretch  # noqa: E402
from dnet_jax.scenes.stretch import advance_jit, initial_state  # noqa: E402

VARIANTS = {
    "strict": {},
    "d_eps=2e-3": {"d_eps": 2e-3},
    "d_eps=5e-3": {"d_eps": 5e-3},
    "force_tol=1e-5": {"force_tol": 1e-5},
    "force_tol=1e-7": {"force_tol": 1e-7},
    "root_tol=1e-6": {"root_tol": 1e-6},
    "cascade=all": {"cascade": "all"},
    "cascade=overdamped": {"cascade": "overdamped"},
}


def run(net, proto):
    jax.block_until_ready(advance_jit(initial_state(net), proto))  # compile outside the timing
    t = time.perf_counter()
    _, events = stretch(net, proto)
    wall = time.perf_counter() - t
    kind = np.asarray(net.kind)
    n0 = [int((np.asarray(net.active) & (kind == k)).sum()) for k in (0, 1)]
    c = analysis.curves(events)
    return wall, analysis.failure(events, n0), c["eps"], c["sigma"][:, 0], events


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=24)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-strain", type=float, default=3.0)
    p.add_argument("-o", "--output", default="out/bench_protocol.json")
    args = p.parse_args(argv)
    rows = []
    for network in ("double", "single-s"):
        net, _ = generate.build(generate.NetworkSpec(network=network, n_matrix=args.n**2, M=3.0,
                                                     mu_m=0.2, lam_m=3.0, seed=args.seed))
        ref = None
        for name, kw in VARIANTS.items():
            proto = StretchProtocol(max_strain=args.max_strain, **kw)
            wall, fail, eps, sig, events = run(net, proto)
            row = {"network": network, "variant": name, "wall_s": wall,
                   "relaxations": int(sum(int(e.relaxations) for e in events)),
                   "fire_steps": int(sum(int(e.fire_steps) for e in events)),
                   **{k: fail[k] for k in ("eps_star", "sigma_star", "G", "f")}}
            if ref is None:
                ref = (wall, fail, eps, sig)
            r_wall, r_fail, r_eps, r_sig = ref
            row["time_ratio"] = wall / r_wall
            for k in ("eps_star", "sigma_star", "G", "f"):
                row[f"err_{k}"] = (abs(fail[k] - r_fail[k]) / abs(r_fail[k])
                                   if r_fail[k] else abs(fail[k]))
            upto = min(fail["eps_star"], r_fail["eps_star"])
            sel = r_eps <= upto
            row["err_curve"] = float(np.max(np.abs(np.interp(r_eps[sel], eps, sig) - r_sig[sel]))
                                     / r_fail["sigma_star"]) if sel.any() else float("nan")
            rows.append(row)
            print(json.dumps(row), flush=True)
    write_json(args.output, {"N_M": args.n**2, "seed": args.seed, "rows": rows})
    print(f"\n{'network':>8} {'variant':>20} {'time s':>7} {'x strict':>8} {'eps*':>7} "
          f"{'err eps*':>8} {'err S*':>8} {'err G':>8} {'err f':>8} {'err curve':>9}")
    for r in rows:
        print(f"{r['network']:>8} {r['variant']:>20} {r['wall_s']:>7.1f} {r['time_ratio']:>8.2f} "
              f"{r['eps_star']:>7.4f} {r['err_eps_star']:>8.1e} {r['err_sigma_star']:>8.1e} "
              f"{r['err_G']:>8.1e} {r['err_f']:>8.1e} {r['err_curve']:>9.1e}")


if __name__ == "__main__":
    main()
