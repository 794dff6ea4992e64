"""Sparse direct solvers for the tangent stiffness: factorisation and solve times.

For each size N_M the double network (M = 3, mu_m = 0.2, lam_m = 3, the seed) is relaxed at
eps = 0.3; its exact tangent plus the Newton engine's shift is factorised and solved by CHOLMOD
through sparsax (supernodal and simplicial), KLU through sparsax, and scipy's SuperLU (``splu``,
symmetric mode, which is what a ``jax.pure_callback`` baseline would call). Each time is the best
of 3 with new values (no cached factor), after a first call that pays the symbolic analysis and
compilation. Also reported: CG iterations of one Newton step preconditioned by the exact tangent
and by its tensile part.

    python scripts/bench_solvers.py [--sizes 48 64] [--seed 0] [-o out/bench_solvers.json]

Prefix with ``taskset -c 0`` for one core. Networks are cached in ``out/bench_nets``.
"""

from __future__ import annotations

import argparse
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import scipy.sparse.linalg as spl  # noqa: E402
import sparsax  # noqa: E402

from _bench import write_json  # noqa: E402
import dnet_jax as dn  # noqa: E402
from dnet_jax import energy  # noqa: E402
from dnet_jax.minimise import newton  # noqa: E402
from dnet_jax.linalg import tangent  # noqa: E402


def best(fn, make, repeat=3):
    fn(make(0))
    times = []
    for k in range(1, repeat + 1):
        arg = make(k)
        t = time.perf_counter()
        jax.block_until_ready(fn(arg))
        times.append(time.perf_counter() - t)
    return min(times)


def measure(net):
    box = energy.strained_box(net.box, 0.3)
    s = dn.relax.relax_jit(net, box, None, dn.FireSettings(force_tol=1e-9,
                                                           max_steps=10**6)).positions
    rows, cols = tangent.coo_pattern(net)
    nd = 2 * net.n_nodes
    diag = tangent.diagonal(net, s, box)
    vals = tangent.tangent_values(net, s, box, shift=1e-8 * jnp.mean(diag))
    b = jnp.asarray(np.random.default_rng(0).normal(size=nd))
    scaled = lambda k: vals * (1 + 1e-6 * k)
    out = {"n_nodes": net.n_nodes, "n_bonds": net.n_bonds, "dof": nd}
    for mode in ("supernodal", "simplicial"):
        sparsax.set_options(supernodal=mode)
        # arrays are passed as arguments: closed over, XLA would constant-fold them (minutes
        # at 256^2)
        fac = jax.jit(lambda r, c, v: sparsax.factor(r, c, v, nd))
        sol = jax.jit(lambda t, x: sparsax.solve_factor(t, x))
        fs = jax.jit(lambda r, c, v, b: sparsax.solve_factor(sparsax.factor(r, c, v, nd), b))
        out[f"cholmod_{mode}_factor_solve_ms"] = 1e3 * best(lambda v: fs(rows, cols, v, b),
                                                            scaled)
        tok = fac(rows, cols, vals)
        out[f"cholmod_{mode}_solve_ms"] = 1e3 * best(lambda x: sol(tok, x), lambda k: b + k)
    sparsax.set_options(supernodal="auto")
    full_r, full_c = jnp.concatenate([rows, cols]), jnp.concatenate([cols, rows])
    full = lambda k: jnp.concatenate([scaled(k), jnp.where(rows != cols, scaled(k), 0.0)])
    klu = jax.jit(lambda r, c, v, b: sparsax.lu_solve_factor(sparsax.lu_factor(r, c, v, nd), b))
    out["klu_factor_solve_ms"] = 1e3 * best(lambda v: klu(full_r, full_c, v, b), full)
    a = lambda k: tangent.to_scipy(rows, cols, scaled(k), nd)
    mats = [a(k) for k in range(4)]
    lu = lambda m: spl.splu(m, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                            options=dict(SymmetricMode=True))
    out["splu_factor_ms"] = 1e3 * best(lambda m: lu(m), lambda k: mats[k])
    f = lu(mats[0])
    bn = np.asarray(b)
    out["splu_solve_ms"] = 1e3 * best(lambda x: f.solve(x), lambda k: bn + k)
    out["splu_nnz_LU"] = int(f.L.nnz + f.U.nnz)
    # CG iterations of one Newton step (from the equilibrium at 0.3 to 0.301)
    box1 = energy.strained_box(net.box, 0.301)
    for name, c in (("exact", 1.0), ("tensile", 0.0)):
        st = newton.NewtonSettings(force_tol=1e-10, compression=c)
        r = jax.jit(lambda n, b1, s, b0: newton.relax_warm(n, b1, s, st.prepare(n, s, b0),
                                                          st)[0])(net, box1, s, box)
        out[f"newton_solves_{name}_factor"] = int(r.solves)
        out[f"newton_iterations_{name}_factor"] = int(r.steps)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[48, 64])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("-o", "--output", default="out/bench_solvers.json")
    args = ap.parse_args()
    rows = {}
    for n in args.sizes:
        path = f"out/bench_nets/double_{n}_{args.seed}.h5"
        if os.path.exists(path):
            net, _ = dn.io.load_network(path)
        else:
            net, _ = dn.generate.build(dn.NetworkSpec(n_matrix=n * n, M=3.0, mu_m=0.2,
                                                      lam_m=3.0, seed=args.seed))
            os.makedirs("out/bench_nets", exist_ok=True)
            dn.io.save_network(path, net)
        rows[str(n)] = r = measure(net)
        print(f"N_M={n}^2 ({r['dof']} dof): CHOLMOD supernodal factor+solve "
              f"{r['cholmod_supernodal_factor_solve_ms']:.1f} ms, solve "
              f"{r['cholmod_supernodal_solve_ms']:.2f} ms; simplicial "
              f"{r['cholmod_simplicial_factor_solve_ms']:.1f} / "
              f"{r['cholmod_simplicial_solve_ms']:.2f} ms; KLU {r['klu_factor_solve_ms']:.1f} ms;"
              f" splu factor {r['splu_factor_ms']:.1f} ms, solve {r['splu_solve_ms']:.2f} ms; "
              f"Newton step solves exact/tensile factor {r['newton_solves_exact_factor']}/"
              f"{r['newton_solves_tensile_factor']}", flush=True)
    write_json(args.output, {"args": vars(args), "results": rows})


if __name__ == "__main__":
    main()
