"""Benchmark: FIRE relaxation after a 1e-3 strain step, per step and per bond.

For double networks (M = 3, mu_m = 0.2) at N_M = 32^2, 64^2, 128^2, in float64 and float32:
generation time, compile time (separate), FIRE steps to rms force < 1e-6 (float64; float32 is
given its own reachable tolerance, reported), wall time per relaxation (best of --repeat), time
per step per bond, and the ratio of one FIRE step to one force evaluation measured in the same
run (the baseline: a FIRE step cannot be cheaper than the force it needs), and one FIRE step
with the analytic forces FIRE uses against one with ``jax.grad``'s (what it used before).

    python scripts/bench_relax.py [--sizes 32 64 128] [--repeat 5] [--rows float64:1e-6 ...]
                                  [-o out/bench_relax.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from _bench import best_of, write_json  # noqa: E402
from dnet_jax import energy, generate  # noqa: E402
from dnet_jax.minimise import fire as relax  # noqa: E402



def bench_one(net, dtype, tol, repeat, eps=1e-3):
    net = net.astype(dtype)
    box = energy.strained_box(net.box, jnp.asarray(eps, dtype))
    # float32 cannot always reach 1e-6: cap its steps so the unconverged case stays cheap
    max_steps = 100_000 if jnp.dtype(dtype) == jnp.float64 else 20_000
    settings = relax.FireSettings(force_tol=tol, max_steps=max_steps)
    f = jax.jit(lambda n, b: relax.relax(n, b, settings=settings))
    t = time.perf_counter()
    compiled = f.lower(net, box).compile()
    compile_s = time.perf_counter() - t
    wall, r = best_of(lambda: compiled(net, box), repeat)
    force = jax.jit(lambda n, s, b: energy.spring_forces(n, s, b)[0]).lower(
        net, net.positions, box).compile()
    f_wall, _ = best_of(lambda: force(net, net.positions, box), max(repeat, 20))
    steps = int(r.steps)
    b = int(net.n_bonds)
    grad_step, analytic_step = (fire_step_s(net, box, k, repeat) for k in ("grad", "analytic"))
    return {
        "dtype": jnp.dtype(dtype).name, "force_tol": tol, "steps": steps,
        "converged": bool(r.converged), "rms_force": float(r.rms_force),
        "compile_s": compile_s, "relax_s": wall, "ns_per_step_per_bond": wall / steps / b * 1e9,
        "force_eval_s": f_wall, "step_over_force_eval": (wall / steps) / f_wall,
        "fire_step_grad_s": grad_step, "fire_step_analytic_s": analytic_step,
        "grad_over_analytic": grad_step / analytic_step,
    }


def fire_step_s(net, box, kind, repeat, steps=400):
    """One FIRE step (jax-md's, 400 of them in a fori_loop, best of ``repeat``) with the forces
    FIRE uses (``"analytic"``: `energy.spring_forces`) or autodiff's (``"grad"``:
    `energy.real_forces`, what FIRE used before): the baseline of the analytic forces."""
    from dnet_jax._jax_md import space

    if kind == "grad":
        def force(s):
            return jnp.where(net.node_valid[:, None], energy.real_forces(net, s, box), 0.0)
    else:
        def force(s):
            return energy.spring_forces(net, s, box)[0]
    _, shift = space.periodic_general(box, fractional_coordinates=True, wrapped=True)
    init, apply, _ = relax.fire_minimizer(force, shift, relax.FireSettings())
    run = jax.jit(lambda s: jax.lax.fori_loop(0, steps, lambda i, st: apply(st),
                                              init(s, mass=1.0)).position)
    jax.block_until_ready(run(net.positions))
    wall, _ = best_of(lambda: run(net.positions), repeat)
    return wall / steps


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[32, 64, 128])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--rows", nargs="+", default=["float64:1e-6", "float32:1e-6", "float32:1e-5"],
                   help="dtype:force_tol pairs to run (default: all three)")
    p.add_argument("-o", "--output", default="out/bench_relax.json")
    args = p.parse_args(argv)
    rows = []
    for n in args.sizes:
        t = time.perf_counter()
        net, rep = generate.build(generate.NetworkSpec(n_matrix=n * n, M=3.0, mu_m=0.2,
                                                       seed=args.seed))
        gen_s = time.perf_counter() - t
        for spec in args.rows:
            name, tol = spec.split(":")
            dtype, tol = jnp.dtype(name).type, float(tol)
            row = {"N_M": n * n, "bonds": int(net.n_bonds), "nodes": int(net.n_nodes),
                   "generation_s": gen_s}
            row.update(bench_one(net, dtype, tol, args.repeat))
            rows.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    write_json(args.output, {"rows": rows})
    print(f"{'N_M':>6} {'bonds':>6} {'dtype':>8} {'tol':>6} {'steps':>5} {'conv':>5} "
          f"{'gen s':>6} {'compile s':>9} {'relax ms':>9} {'ns/step/bond':>12} {'step/force':>10} "
          f"{'step ms grad':>12} {'step ms analytic':>16} {'ratio':>6}")
    for r in rows:
        print(f"{r['N_M']:>6} {r['bonds']:>6} {r['dtype']:>8} {r['force_tol']:>6.0e} "
              f"{r['steps']:>5} {str(r['converged']):>5} {r['generation_s']:>6.1f} "
              f"{r['compile_s']:>9.2f} {r['relax_s'] * 1e3:>9.2f} "
              f"{r['ns_per_step_per_bond']:>12.1f} {r['step_over_force_eval']:>10.2f} "
              f"{r['fire_step_grad_s'] * 1e3:>12.3f} {r['fire_step_analytic_s'] * 1e3:>16.3f} "
              f"{r['grad_over_analytic']:>6.2f}")


if __name__ == "__main__":
    main()
