"""What a vmapped batch of stretch runs costs and gains against separate runs (same process).

B copies of one double network with different matrix stiffnesses mu_m are stretched (a) one
after the other with `scenes.stretch` and (b) together with `scenes.stretch_batch` (one vmapped
event per call for every member). Inside a vmapped `lax.while_loop` every member iterates until
the slowest member's relaxation has converged, and each batched call advances every member by
one event, so the batch pays B x (the slowest member's FIRE steps) per call.

    python scripts/bench_batch.py [--n 24] [--mu-m 0.1 0.2 0.4] [--max-strain 1.0] [--preset fast]
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from _bench import machine, write_json  # noqa: E402
from dnet_jax import generate  # noqa: E402
from dnet_jax.network import MATRIX  # noqa: E402
from dnet_jax.scenes import stretch, stretch_batch  # noqa: E402
from dnet_jax.scenes.stretch import advance_batch, advance_jit, initial_state, preset  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=24)
    p.add_argument("--mu-m", type=float, nargs="+", default=[0.1, 0.2, 0.4])
    p.add_argument("--max-strain", type=float, default=1.0)
    p.add_argument("--preset", default="fast")
    p.add_argument("-o", "--output", default="out/bench_batch.json")
    args = p.parse_args(argv)
    net, _ = generate.build(generate.NetworkSpec(n_matrix=args.n**2, M=3.0, seed=0))
    proto = preset(args.preset, max_strain=args.max_strain)
    make = lambda m: net.with_params(mu=jnp.where(net.kind == MATRIX, m, net.mu))
    mus = jnp.asarray(args.mu_m)
    batch = jax.vmap(make)(mus)
    jax.block_until_ready(advance_jit(initial_state(net), proto))
    jax.block_until_ready(advance_batch(jax.vmap(initial_state)(batch), proto))
    t = time.perf_counter()
    sep = [stretch(make(m), proto)[1] for m in mus]
    t_sep = time.perf_counter() - t
    t = time.perf_counter()
    _, hist = stretch_batch(batch, proto)
    t_batch = time.perf_counter() - t
    calls = max(len(h) for h in hist)
    out = {"N_M": args.n**2, "mu_m": args.mu_m, "max_strain": args.max_strain,
           "separate_s": t_sep, "batch_s": t_batch, "ratio": t_batch / t_sep,
           "events": [len(h) for h in sep], "batched_calls": calls,
           "fire_steps_separate": sum(int(e.fire_steps) for h in sep for e in h)}
    write_json(args.output, out)
    print(out)
    print(f"{machine()}\nB = {len(args.mu_m)}: separate {t_sep:.1f} s, batch {t_batch:.1f} s "
          f"(x{t_batch / t_sep:.2f}); {calls} batched calls for events {out['events']}")


if __name__ == "__main__":
    main()
