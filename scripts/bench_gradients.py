"""Implicit gradients: error against central finite differences and cost as a multiple of the
forward computation, for the three quantities of issue 4.

* G_D (linear response, one CG) w.r.t. mu_m, and w.r.t. the whole per-bond mu vector;
* the propagator amplitude A at x = +-1 (a batched CG over origins) w.r.t. mu_m;
* Sigma_yy at eps = 0.3 with a fixed mask (FIRE from the relaxed state at eps = 0.29, then
  Newton; gradient by custom_root + CG) w.r.t. (mu_m, mu_s, eps).

Times are best of 3, jitted and warm; the ratio is (value and gradient) / value. Each
quantity is measured once per ``--preconditioner`` of its CG solves (``jacobi``: block
Jacobi, the default; ``cholmod``: a sparse Cholesky factor of the Hessian,
``response.preconditioner``), in the same process.

    python scripts/bench_gradients.py [--n 48] [--preconditioner jacobi cholmod]
"""

from __future__ import annotations

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from _bench import best_of, machine, write_json  # noqa: E402
from dnet_jax import energy, generate, response  # noqa: E402
from dnet_jax.response import implicit  # noqa: E402
from dnet_jax.minimise import fire as relax  # noqa: E402
from dnet_jax.design import surrogate  # noqa: E402
from dnet_jax.response.propagator import PropagatorSettings  # noqa: E402


def check(name, f, x0, steps, rows):
    """Time f and its gradient at x0; compare each gradient component with central FD."""
    val = jax.jit(f)
    vg = jax.jit(jax.value_and_grad(f))
    t_f, _ = best_of(lambda: val(x0), 3)
    t_g, (_, g) = best_of(lambda: vg(x0), 3)
    g = np.atleast_1d(np.asarray(g))
    errs = []
    for i, h in enumerate(steps):
        e = np.zeros_like(np.atleast_1d(np.asarray(x0, float)))
        e[i] = h
        e = e.reshape(np.shape(x0))
        fd = (float(val(x0 + e)) - float(val(x0 - e))) / (2 * h)
        errs.append(abs(g[i] - fd) / abs(fd))
    row = {"quantity": name, "forward_s": t_f, "value_and_grad_s": t_g, "ratio": t_g / t_f,
           "max_rel_err_vs_fd": float(max(errs)), "rel_errs": [float(x) for x in errs]}
    rows.append(row)
    print(f"{name:44s} forward {t_f * 1e3:8.1f} ms, value+grad {t_g * 1e3:8.1f} ms, "
          f"ratio {row['ratio']:.2f}, max rel err vs FD {row['max_rel_err_vs_fd']:.1e}", flush=True)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=48)
    p.add_argument("--preconditioner", nargs="+", default=["jacobi", "cholmod"],
                   choices=list(response.PRECONDITIONERS))
    p.add_argument("-o", "--output", default="out/bench_gradients.json")
    args = p.parse_args(argv)
    net, _ = generate.build(generate.NetworkSpec(network="double", n_matrix=args.n**2, M=3.0,
                                                 mu_m=0.2, seed=0))
    rows = []
    print(f"N_M = {args.n}^2, {net.n_nodes} nodes, {net.n_bonds} bonds; {machine()['processor']}")

    setup = surrogate.neighbour_setup(net, PropagatorSettings(n_origins=200, half_width=1))
    start = relax.relax_jit(net, energy.strained_box(net.box, 0.29), None,
                            relax.FireSettings(force_tol=1e-10, max_steps=10**6)).positions
    for pre in args.preconditioner:
        cg = response.CGSettings(preconditioner=pre)
        eq = implicit.EquilibriumSettings(cg=response.CGSettings(rtol=1e-10, preconditioner=pre))
        print(f"-- preconditioner {pre}")
        check(f"G_D w.r.t. mu_m [{pre}]",
              lambda m: response.moduli(implicit.with_stiffness(net, mu_m=m), settings=cg).G,
              jnp.asarray(0.2), [2e-6], rows)
        # reverse mode: the gradient w.r.t. every bond's mu costs the same as w.r.t. one number
        mu0 = net.mu
        direction = jnp.asarray(np.random.default_rng(0).normal(size=net.n_bonds))
        f_mu = lambda mu: response.moduli(net.with_params(mu=mu), settings=cg).G  # noqa: E731
        t_f, _ = best_of(lambda: jax.jit(f_mu)(mu0), 3)
        vg = jax.jit(jax.value_and_grad(f_mu))
        t_g, (_, g) = best_of(lambda: vg(mu0), 3)
        h = 1e-6
        fd = (float(jax.jit(f_mu)(mu0 + h * direction))
              - float(jax.jit(f_mu)(mu0 - h * direction))) / (2 * h)
        err = abs(float(jnp.vdot(g, direction)) - fd) / abs(fd)
        rows.append({"quantity": f"G_D w.r.t. every bond's mu (random direction) [{pre}]",
                     "forward_s": t_f, "value_and_grad_s": t_g, "ratio": t_g / t_f,
                     "max_rel_err_vs_fd": err})
        print(f"{'G_D w.r.t. all ' + str(net.n_bonds) + ' bond mu':44s} forward "
              f"{t_f * 1e3:8.1f} ms, value+grad {t_g * 1e3:8.1f} ms, ratio {t_g / t_f:.2f}, "
              f"rel err (directional) {err:.1e}")
        check(f"A(x = +-1), {len(setup.origins)} origins, w.r.t. mu_m [{pre}]",
              lambda m: surrogate.neighbour_amplitude(implicit.with_stiffness(net, mu_m=m),
                                                      setup, cg)[0],
              jnp.asarray(0.2), [2e-6], rows)

        def sigma(theta):
            n = implicit.with_stiffness(net, mu_m=theta[0], mu_s=theta[1])
            return implicit.relaxed_stress(n, theta[2], start, eq)[0][0]

        theta = jnp.array([0.2, 1.0, 0.3])
        check(f"Sigma_yy(eps = 0.3) w.r.t. (mu_m, mu_s, eps) [{pre}]", sigma, theta,
              [2e-6, 1e-5, 3e-6], rows)
    write_json(args.output, {"N_M": args.n**2, "rows": rows})


if __name__ == "__main__":
    main()
