"""Speed against accuracy for the knobs of the core engine: force tolerance, dtype, CG tolerance.

One double network (M = 3, mu_m = 0.2, N_M = n**2). Reference: FIRE to rms force 1e-10 in
float64 at strain eps (stress) and the linear-response modulus at CG rtol 1e-12. Each setting is
timed (best of --repeat, compile excluded) and its error against the reference reported, with
the time as a ratio to the strict setting measured in the same run (force_tol 1e-6, float64;
CG rtol 1e-10).

    python scripts/bench_accuracy.py [--n 64] [--eps 0.01] [-o out/bench_accuracy.json]
"""

from __future__ import annotations

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from _bench import best_of, write_json  # noqa: E402
from dnet_jax import energy, generate, response  # noqa: E402
from dnet_jax.minimise import fire as relax  # noqa: E402



def fire_row(net, eps, dtype, tol, repeat, ref):
    n = net.astype(dtype)
    box = energy.strained_box(n.box, jnp.asarray(eps, dtype))
    st = relax.FireSettings(force_tol=tol, max_steps=200_000 if dtype == jnp.float64 else 20_000)
    f = jax.jit(lambda a, b: relax.relax(a, b, settings=st)).lower(n, box).compile()
    wall, r = best_of(lambda: f(n, box), repeat)
    sig = jnp.asarray(energy.stress_yy(n, r.positions, box), jnp.float64)
    return {"knob": "FIRE", "dtype": jnp.dtype(dtype).name, "tol": tol, "steps": int(r.steps),
            "converged": bool(r.converged), "time_s": wall,
            "rel_err_sigma_yy": float(abs(sig[0] / ref[0] - 1)),
            "rel_err_sigma_yy_sacrificial": float(abs(sig[1] / ref[1] - 1)),
            "rel_err_sigma_yy_matrix": float(abs(sig[2] / ref[2] - 1))}


def cg_row(net, rtol, repeat, g_ref):
    st = response.CGSettings(rtol=rtol)
    f = jax.jit(lambda a: response.moduli(a, settings=st)).lower(net).compile()
    wall, m = best_of(lambda: f(net), repeat)
    return {"knob": "CG", "dtype": "float64", "tol": rtol, "steps": int(m.solve.iterations),
            "converged": bool(m.solve.converged), "time_s": wall,
            "rel_err_G": float(abs(m.G / g_ref - 1))}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=64)
    p.add_argument("--eps", type=float, default=0.01)
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("-o", "--output", default="out/bench_accuracy.json")
    args = p.parse_args(argv)
    net, _ = generate.build(generate.NetworkSpec(n_matrix=args.n**2, M=3.0, mu_m=0.2, seed=0))
    box = energy.strained_box(net.box, args.eps)
    ref_r = relax.relax_jit(net, box, None, relax.FireSettings(force_tol=1e-10, max_steps=10**6))
    assert bool(ref_r.converged)
    ref = energy.stress_yy(net, ref_r.positions, box)
    g_ref = response.moduli(net, settings=response.CGSettings(rtol=1e-12)).G
    rows = [fire_row(net, args.eps, jnp.float64, t, args.repeat, ref)
            for t in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8)]
    rows += [fire_row(net, args.eps, jnp.float32, t, args.repeat, ref) for t in (1e-5, 1e-6)]
    rows += [cg_row(net, t, args.repeat, g_ref) for t in (1e-4, 1e-6, 1e-8, 1e-10)]
    strict = {"FIRE": next(r for r in rows if r["knob"] == "FIRE" and r["tol"] == 1e-6
                           and r["dtype"] == "float64")["time_s"],
              "CG": next(r for r in rows if r["knob"] == "CG" and r["tol"] == 1e-10)["time_s"]}
    for r in rows:
        r["time_ratio_to_strict"] = r["time_s"] / strict[r["knob"]]
    write_json(args.output, {"N_M": args.n**2, "eps": args.eps, "rows": rows})
    print(f"N_M = {args.n}^2, eps = {args.eps}; FIRE errors vs force_tol 1e-10 float64, "
          f"CG errors vs rtol 1e-12")
    print(f"{'knob':>4} {'dtype':>7} {'tol':>6} {'steps':>6} {'conv':>5} {'time ms':>8} "
          f"{'x strict':>8} {'rel err':>9}")
    for r in rows:
        err = r.get("rel_err_sigma_yy", r.get("rel_err_G"))
        print(f"{r['knob']:>4} {r['dtype']:>7} {r['tol']:>6.0e} {r['steps']:>6} "
              f"{str(r['converged']):>5} {r['time_s'] * 1e3:>8.2f} "
              f"{r['time_ratio_to_strict']:>8.2f} {err:>9.2e}")


if __name__ == "__main__":
    main()
