"""The Newton engine against FIRE: stretch to failure, wall time, sparse work, memory, accuracy.

For each size N_M a double network (M = 3, mu_m = 0.2, lam_m = 3, the given seed; or a network
file) is stretched to ``--max-strain`` under each variant. Each variant runs in its own process
(so its peak memory is its own); compilation is excluded: the process first runs one event of
every protocol it will use (the Newton variants also the safer-factor retries) and then times
the whole stretch. Reported per variant: wall time and its ratio to the first variant measured
in the same run, events and break events, relaxations, minimiser steps, sparse solves and
factorisations per break event, events recomputed with a safer factor, peak resident memory,
eps*, Sigma*, f, and their differences from the reference variant (``--reference``, default the
second one, FIRE with every crossing located).

    python scripts/bench_engine.py [--sizes 48 64] [--seed 0] [--max-strain 1.8]
        [--network double|single-s] [--net-file net.h5] [--variants NAME ...]
        [-o out/bench_engine.json]

Prefix with ``taskset -c 0`` to measure on one core. Networks are cached in ``out/bench_nets``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time

VARIANTS = {  # name -> (preset, overrides)
    "fire accurate, locate=multiple": ("accurate", {"locate": "multiple"}),
    "fire accurate (locate=every)": ("accurate", {}),
    "fire accurate, force_tol=1e-10": ("accurate", {"force_tol": 1e-10}),
    "newton, every step": ("newton", {"max_skip": 1}),
    "newton (preset)": ("newton", {}),
    "newton, max_skip=10": ("newton", {"max_skip": 10}),
    "newton, new factor every event": ("newton", {"_renew_every": 1}),
    "newton, carried factor (renew_cg=5)": ("newton", {"renew_cg": 5}),
    "newton, renew_cg=10": ("newton", {"renew_cg": 10}),
    "newton, renew_cg=30": ("newton", {"renew_cg": 30}),
    "newton, no Woodbury (low_rank=0)": ("newton", {"low_rank": 0, "renew_cg": 0}),
    "newton, low_rank=32": ("newton", {"low_rank": 32}),
    "newton, forcing=0.9": ("newton", {"forcing": 0.9}),
    "newton, forcing=0.5": ("newton", {"forcing": 0.5}),
    "newton, supernodal CHOLMOD": ("newton", {"cholmod": "supernodal"}),
    "newton, simplicial CHOLMOD": ("newton", {"cholmod": "simplicial"}),
    "newton, FIRE cascades": ("newton", {"cascade_minimiser": "fire"}),
    "fire strict": ("strict", {}),
    "newton strict tolerances": ("strict", {"minimiser": "newton"}),
}
DEFAULT = ["fire accurate, locate=multiple", "fire accurate (locate=every)",
           "newton, every step", "newton (preset)"]


def network_path(args, n):
    if args.net_file:
        return args.net_file
    os.makedirs("out/bench_nets", exist_ok=True)
    return f"out/bench_nets/{args.network}_{n}_{args.seed}.h5"


def one(args):
    """Run one variant on one network (child process); print one JSON line."""
    import equinox as eqx
    import jax

    jax.config.update("jax_enable_x64", True)
    import numpy as np

    import dnet_jax as dn
    from dnet_jax.scenes.stretch import advance_host, initial_state, preset, stretch

    net, _ = dn.io.load_network(args.one_net)
    name, overrides = VARIANTS[args.one]
    overrides = dict(overrides)
    renew_every = overrides.pop("_renew_every", 20)
    protocol = preset(name, max_strain=args.max_strain, **overrides)
    state0 = initial_state(net)
    t = time.perf_counter()
    # compile the event of every minimiser an event may retry with (Newton: safer factors)
    safer = protocol.minimiser.safer() if hasattr(protocol.minimiser, "safer") else []
    warm = [protocol] + [eqx.tree_at(lambda q: q.minimiser, protocol, m) for m in safer[1:]]
    if hasattr(protocol.minimiser, "cholmod"):
        from dnet_jax.minimise.newton import use_cholmod

        use_cholmod(protocol.minimiser.cholmod, n_nodes=net.n_nodes)
    for p in warm:
        jax.block_until_ready(advance_host(state0, p))
    compile_s = time.perf_counter() - t
    t, c = time.perf_counter(), time.process_time()
    _, events = stretch(net, protocol, renew_every=renew_every)
    wall, cpu = time.perf_counter() - t, time.process_time() - c
    out = dn.analysis.failure(events, net)
    tot = lambda k: int(sum(int(getattr(e, k)) for e in events))
    breaks = max(1, sum(bool(e.broke) for e in events))
    sig = np.array([float(e.stress[0, 1, 1]) for e in events])
    eps = np.array([float(e.eps) for e in events])
    print(json.dumps({
        "variant": args.one, "protocol": dn.io.spec_dict(protocol), "wall_s": wall, "cpu_s": cpu,
        "compile_s": compile_s, "events": len(events), "break_events": breaks,
        "relaxations": tot("relaxations"), "steps": tot("fire_steps"), "solves": tot("solves"),
        "factorizations": tot("factorizations"), "psd_retry": tot("psd_retry"),
        "unconverged": sum(not bool(e.converged) for e in events),
        "relaxations_per_break": tot("relaxations") / breaks,
        "solves_per_break": tot("solves") / breaks,
        "factorizations_per_break": tot("factorizations") / breaks,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "eps_star": out["eps_star"], "sigma_star": out["sigma_star"], "f": out["f"],
        "G": out["G"], "n_bonds": net.n_bonds,
        "break_strains": [float(e.eps) for e in events if bool(e.broke)],
        "curve": {"eps": eps.tolist(), "sigma": sig.tolist()},
    }))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[48, 64])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-strain", type=float, default=1.8)
    ap.add_argument("--network", default="double", choices=["double", "single-s"])
    ap.add_argument("--net-file", default=None)
    ap.add_argument("--variants", nargs="+", default=DEFAULT, choices=list(VARIANTS))
    ap.add_argument("--reference", default=None, help="variant the errors are measured against")
    ap.add_argument("-o", "--output", default="out/bench_engine.json")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--one-net", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        return one(args)
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _bench import write_json

    ref_name = args.reference or args.variants[min(1, len(args.variants) - 1)]
    results = {}
    for n in args.sizes:
        path = network_path(args, n)
        if not os.path.exists(path):
            import jax

            jax.config.update("jax_enable_x64", True)
            import dnet_jax as dn

            t = time.perf_counter()
            net, report = dn.generate.build(dn.NetworkSpec(
                network=args.network, n_matrix=n * n, M=3.0, mu_m=0.2, lam_m=3.0,
                seed=args.seed))
            dn.io.save_network(path, net)
            print(f"generated {path} in {time.perf_counter() - t:.1f} s", flush=True)
        rows = []
        for v in args.variants:
            cmd = [sys.executable, os.path.abspath(__file__), "--one", v, "--one-net", path,
                   "--max-strain", str(args.max_strain)]
            proc = subprocess.run(cmd, capture_output=True, text=True)
            if proc.returncode != 0:
                print(proc.stderr[-3000:], file=sys.stderr)
                raise SystemExit(f"variant {v!r} failed at N_M = {n}^2")
            rows.append(json.loads(proc.stdout.strip().splitlines()[-1]))
            r = rows[-1]
            print(f"N_M={n}^2 {v}: {r['wall_s']:.1f} s (cpu {r['cpu_s']:.1f} s), "
                  f"{r['break_events']} break events, "
                  f"{r['relaxations_per_break']:.1f} relax/break, {r['solves_per_break']:.1f} "
                  f"solves/break, {r['factorizations_per_break']:.2f} factors/break, "
                  f"eps* {r['eps_star']:.8f} Sigma* {r['sigma_star']:.8f} f {r['f']:.6f}, "
                  f"{r['peak_rss_mb']:.0f} MB", flush=True)
        base = rows[0]["wall_s"]
        ref = next((r for r in rows if r["variant"] == ref_name), rows[0])
        for r in rows:
            r["time_ratio"] = r["wall_s"] / base
            r["speedup_vs_first"] = base / r["wall_s"]
            for k in ("eps_star", "sigma_star", "f"):
                r[f"d_{k}"] = abs(r[k] - ref[k]) / max(abs(ref[k]), 1e-300)
            same = r["break_strains"][:len(ref["break_strains"])]
            k = 0
            while (k < min(len(same), len(ref["break_strains"]))
                   and abs(same[k] - ref["break_strains"][k]) < 1e-6):
                k += 1
            r["breaks_agreeing_with_reference"] = k
        results[str(n)] = rows
        print("\n| N_M | variant | wall s | x first | relax/break | solves/break | "
              "factors/break | psd retries | MB | eps* | Sigma* | f | d eps* | d Sigma* | "
              "same first breaks |")
        for r in rows:
            print(f"| {n}^2 | {r['variant']} | {r['wall_s']:.1f} | {r['speedup_vs_first']:.2f} | "
                  f"{r['relaxations_per_break']:.1f} | {r['solves_per_break']:.1f} | "
                  f"{r['factorizations_per_break']:.2f} | {r['psd_retry']} | "
                  f"{r['peak_rss_mb']:.0f} | {r['eps_star']:.6f} | {r['sigma_star']:.5f} | "
                  f"{r['f']:.4f} | {r['d_eps_star']:.1e} | {r['d_sigma_star']:.1e} | "
                  f"{r['breaks_agreeing_with_reference']}/{len(ref['break_strains'])} |",
                  flush=True)
    write_json(args.output, {"args": vars(args), "reference": ref_name, "results": results})


if __name__ == "__main__":
    main()
