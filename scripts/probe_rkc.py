"""Probe: the overdamped flow dr/dt = F after one break, Heun against Runge-Kutta-Chebyshev.

A network (NET) is relaxed at strain EPS (FIRE, rms force 1e-10), its most strained bond is
removed, and the flow is integrated without further breaks by the overdamped rule's two
schemes, each with its error control: Heun (the time step capped at ``0.5 / max_i sum_b k_b``)
and RKC (`dnet_jax.minimise.rkc`, the stages its stability needs). Reported: force evaluations to
rms
force 1e-4 at several tolerances, and the largest difference in load ratio ``strain / lam``
from a Heun run at tolerance 1e-6, at the Heun run's end time and at 20 times along the flow.
The measurement behind the RKC tolerance (1e-5) in ``docs/engine.md``.

    python scripts/probe_rkc.py NET EPS      # e.g. a 48^2 network at 0.40, a 128^2 one at 0.36
"""

from __future__ import annotations

import sys

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from dnet_jax.minimise import rkc  # noqa: E402
from dnet_jax.breaking.rules import most_strained  # noqa: E402
from dnet_jax.energy import bond_strains, spring_forces  # noqa: E402
from dnet_jax.loading import strained_box  # noqa: E402
from dnet_jax.io.hdf5 import load_network  # noqa: E402
from dnet_jax.minimise.fire import FireSettings, relax  # noqa: E402


def flows(net, s0, box, stop=1e-4):
    """``(heun, rkc)``: jitted ``(t_end, atol) -> (positions, t, force evaluations)``."""
    inv_t = jnp.linalg.inv(box).T
    k_node = (jax.ops.segment_sum(net.mu / net.l0 * net.active, net.bonds[:, 0], net.n_nodes)
              + jax.ops.segment_sum(net.mu / net.l0 * net.active, net.bonds[:, 1], net.n_nodes))
    cap = 0.5 / jnp.max(k_node)
    force = lambda s: spring_forces(net, s, box)[0]
    rms = lambda f: jnp.sqrt(jnp.sum(f**2) / net.n_nodes)

    def integrate(step, t_end, atol):
        def cond(c):
            s, f, h, t, ev = c
            return (t < t_end) & (rms(f) >= stop)

        def body(c):
            s, f, h, t, ev = c
            s_new, f_new, err, cost, h = step(s, f, jnp.minimum(h, t_end - t))
            ok = err <= atol
            grow = jnp.clip(0.8 * jnp.sqrt(atol / jnp.maximum(err, 1e-300)), 0.1, 5.0)
            return (jnp.where(ok, s_new, s), jnp.where(ok, f_new, f), h * grow,
                    t + jnp.where(ok, h, 0.0), ev + cost)

        init = (s0, force(s0), jnp.asarray(1e-4), jnp.asarray(0.0), jnp.asarray(1))
        s, _, _, t, ev = jax.lax.while_loop(cond, body, init)
        return s, t, ev

    def heun_step(s, f1, h):
        h = jnp.minimum(h, cap)
        f2 = force(s + (h * f1) @ inv_t)
        s_new = s + (0.5 * h * (f1 + f2)) @ inv_t
        return s_new, force(s_new), jnp.max(jnp.abs(0.5 * h * (f2 - f1))), 2, h

    def rkc_step(s, f1, h):
        stages = rkc.rkc_stages(h, 2.0 / cap)
        s_new = rkc.rkc_step(force, s, f1, h, stages, lambda v: v @ inv_t)
        f_new = force(s_new)
        err = jnp.max(jnp.abs(0.8 * (s - s_new) @ box.T + 0.4 * h * (f1 + f_new)))
        return s_new, f_new, err, stages, h

    make = lambda step: jax.jit(lambda t_end, atol: integrate(step, t_end, atol))
    return make(heun_step), make(rkc_step)


def main():
    net, _ = load_network(sys.argv[1])
    box = strained_box(net.box, float(sys.argv[2]))
    s0 = relax(net, box, settings=FireSettings(force_tol=1e-10)).positions
    i, _, ratio = most_strained(net, s0, box)
    net = net.with_intact(net.intact.at[i].set(False))
    print(f"the most strained bond, at strain / lam = {float(ratio):.4f}, removed")
    heun, rkc_flow = flows(net, s0, box)
    inf = jnp.asarray(np.inf)
    for name, flow, atol in (("heun", heun, 1e-3), ("rkc", rkc_flow, 1e-3), ("rkc", rkc_flow, 1e-4),
                             ("rkc", rkc_flow, 1e-5), ("rkc", rkc_flow, 1e-6)):
        _, t, ev = flow(inf, jnp.asarray(atol))
        print(f"{name} atol {atol:g}: to rms force 1e-4 at t = {float(t):.4g} in {int(ev)} "
              f"force evaluations")
    t_end = heun(inf, jnp.asarray(1e-3))[1]
    q = lambda s: jnp.where(net.active, bond_strains(net, s, box) / net.lam, 0.0)
    worst = {("heun", 1e-3): 0.0, ("rkc", 1e-5): 0.0, ("rkc", 1e-6): 0.0}
    for t in np.linspace(0.0, float(t_end), 21)[1:]:
        ref = q(heun(jnp.asarray(t), jnp.asarray(1e-6))[0])
        for (name, atol) in worst:
            flow = heun if name == "heun" else rkc_flow
            d = float(jnp.max(jnp.abs(q(flow(jnp.asarray(t), jnp.asarray(atol))[0]) - ref)))
            worst[(name, atol)] = max(worst[(name, atol)], d)
    for (name, atol), d in worst.items():
        print(f"{name} atol {atol:g}: largest |d strain/lam| from Heun at 1e-6 over 20 times "
              f"to t = {float(t_end):.4g}: {d:.2e}")


if __name__ == "__main__":
    main()
