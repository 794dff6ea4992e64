"""The overdamped cascade rule with and without the hand-off to the minimiser: time and error.

Stretches one double network (M = 3, mu_m = 0.2, lam_m = 3; or a network file) to
``--max-strain`` with ``cascade="overdamped"`` under a preset (default ``accurate``), once per
``--handoff`` value (0: the dynamics integrated to the end), ``--scheme`` (the integrator,
``overdamped_scheme``) and ``--atol`` (its tolerance, ``overdamped_atol``; 0: the scheme's
own). The reference is the first
value, or the first row of an earlier output given by ``--reference``. ``handoff`` is a
traced protocol field, so every value runs on one compiled event; the compilation is done
before the clock starts. Reported per value: wall time and its ratio to the reference, force
evaluations, break events, eps*, Sigma*, f and their differences from the reference, and how
many leading break events agree with it in strain to 1e-6.

    python scripts/bench_overdamped.py [--size 24] [--seed 0] [--max-strain 1.8]
        [--handoff 0 1e-2 1e-3 1e-4] [--margin 0] [--scheme heun rkc] [--atol 0 1e-4 1e-6]
        [--preset accurate]
        [--minimiser fire]
        [--net-file net.h5] [--reference earlier.json] [-o out/bench_overdamped.json]

Prefix with ``taskset -c 0`` to measure on one core.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=24)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-strain", type=float, default=1.8)
    ap.add_argument("--handoff", type=float, nargs="+", default=[0.0, 1e-2, 1e-3, 1e-4])
    ap.add_argument("--margin", type=float, default=0.0,
                    help="handoff_margin of every variant with handoff > 0")
    ap.add_argument("--scheme", nargs="+", default=["heun"], choices=["heun", "rkc"],
                    help="overdamped_scheme of the variants (each with every --handoff)")
    ap.add_argument("--atol", type=float, nargs="+", default=[0.0],
                    help="overdamped_atol of the variants (0: the scheme's own; traced: no "
                         "recompilation)")
    ap.add_argument("--preset", default="accurate")
    ap.add_argument("--minimiser", default="fire", choices=["fire", "newton"])
    ap.add_argument("--net-file", default=None)
    ap.add_argument("--reference", default=None, metavar="JSON",
                    help="take the reference (handoff 0) row from an earlier output of this "
                         "script on the same network instead of running it")
    ap.add_argument("-o", "--output", default="out/bench_overdamped.json")
    args = ap.parse_args()

    import jax

    jax.config.update("jax_enable_x64", True)

    import dnet_jax as dn
    from dnet_jax.scenes.stretch import advance_host, initial_state, preset, stretch

    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _bench import write_json

    if args.net_file:
        net, _ = dn.io.load_network(args.net_file)
    else:
        net, _ = dn.generate.build(dn.NetworkSpec(
            network="double", n_matrix=args.size**2, M=3.0, mu_m=0.2, lam_m=3.0, seed=args.seed))
    base = preset(args.preset, cascade="overdamped", minimiser=args.minimiser,
                  max_strain=args.max_strain)
    compile_s = {}
    for scheme in args.scheme:  # a static field: one compiled event per scheme, made first
        t = time.perf_counter()
        jax.block_until_ready(advance_host(initial_state(net),
                                           base.replace(overdamped_scheme=scheme)))
        compile_s[scheme] = time.perf_counter() - t
    rows = []
    if args.reference:
        with open(args.reference) as f:
            rows.append(dict(json.load(f)["results"][0], reference_from=args.reference))
    for scheme, h, atol in [(sc, h, a) for sc in args.scheme for h in args.handoff
                            for a in args.atol]:
        protocol = base.replace(handoff=h, handoff_margin=args.margin if h > 0 else 0.0,
                                overdamped_scheme=scheme, overdamped_atol=atol)
        t = time.perf_counter()
        _, events = stretch(net, protocol)
        wall = time.perf_counter() - t
        out = dn.analysis.failure(events, net)
        rows.append({
            "scheme": scheme, "handoff": h, "handoff_margin": protocol.handoff_margin,
            "atol": atol,
            "wall_s": wall,
            "events": len(events),
            "break_events": sum(bool(e.broke) for e in events),
            "force_evaluations": int(sum(int(e.fire_steps) for e in events)),
            "unconverged": sum(not bool(e.converged) for e in events),
            "eps_star": out["eps_star"], "sigma_star": out["sigma_star"], "f": out["f"],
            "break_strains": [float(e.eps) for e in events if bool(e.broke)],
        })
        ref = rows[0]
        r = rows[-1]
        r["speedup"] = ref["wall_s"] / wall
        for k in ("eps_star", "sigma_star", "f"):
            r[f"d_{k}"] = abs(r[k] - ref[k]) / max(abs(ref[k]), 1e-300)
        k = 0
        a, b = r["break_strains"], ref["break_strains"]
        while k < min(len(a), len(b)) and abs(a[k] - b[k]) < 1e-6:
            k += 1
        r["same_first_breaks"] = k
        print(f"{scheme}, handoff {h:g}, atol {atol:g}: {wall:.1f} s ({r['speedup']:.2f}x), "
              f"{r['force_evaluations']} force evaluations, {r['break_events']} break events, "
              f"eps* {r['eps_star']:.8f} "
              f"Sigma* {r['sigma_star']:.8f} f {r['f']:.6f}, d eps* {r['d_eps_star']:.1e} "
              f"d Sigma* {r['d_sigma_star']:.1e}, same first breaks {k}/{len(b)}", flush=True)
    print("\n| scheme | atol | handoff | wall s | x reference | force evaluations | break events "
          "| eps* | Sigma* | f | d eps* | d Sigma* | d f | same first breaks |")
    for r in rows:
        print(f"| {r.get('scheme', 'heun')} | {r.get('atol', 0.0):g} | {r['handoff']:g} | "
              f"{r['wall_s']:.1f} | "
              f"{r['speedup']:.2f} | "
              f"{r['force_evaluations']} | {r['break_events']} | {r['eps_star']:.6f} | "
              f"{r['sigma_star']:.5f} | {r['f']:.4f} | {r['d_eps_star']:.1e} | "
              f"{r['d_sigma_star']:.1e} | {r['d_f']:.1e} | {r['same_first_breaks']}/"
              f"{len(rows[0]['break_strains'])} |")
    write_json(args.output, {"args": vars(args), "compile_s": compile_s,
                             "protocol": dn.io.spec_dict(base), "results": rows})


if __name__ == "__main__":
    main()
