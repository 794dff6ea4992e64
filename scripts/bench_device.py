"""Device check: the FIRE path on whatever JAX backend runs it (a GPU where one is lent), in
one short run that a device session can afford.

For each network file (``--nets``):

1. one FIRE step with the analytic forces FIRE uses and with autodiff's (`bench_relax.fire_step_s`),
   in float64 and float32;
2. vmapped FIRE throughput: ``B`` copies of the network, each from its own random kick, relaxed
   together for 400 steps (``jax.vmap``), as member-steps per second against ``B = 1``, for
   each ``B`` of ``--batch`` (what `stretch_batch` and ``dnet sweep --batch`` buy);

and, with ``--stretch NET --budget S``, a stretch of that network (preset ``fast``,
``fire_alpha = 0.2``, the 320^2 run's protocol on the CPU, `out/fs320/run.sh`) for ``S``
seconds of wall time: compile time, events, break events, bonds broken, strain reached and
seconds per break event, to set against the CPU's (docs/engine.md). Writes one JSON with
the backend, the device and the peak device memory.

    python scripts/bench_device.py --nets net128.h5 net320.h5 --batch 1 4 16 \\
        --stretch net320.h5 --budget 240 -o out/device/bench_device.json
    # on a device: scripts/device_check.sh (carries the networks and the wheels it needs)
"""

from __future__ import annotations

import argparse
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from _bench import best_of, write_json  # noqa: E402
from bench_forces import _network  # noqa: E402
from bench_relax import fire_step_s  # noqa: E402
from dnet_jax import energy  # noqa: E402
from dnet_jax.minimise import fire as relax  # noqa: E402


def batch_throughput(net, sizes, steps: int = 400, repeat: int = 3) -> list[dict]:
    """Member-steps per second of ``B`` vmapped FIRE relaxations of ``net`` (each from its own
    random kick of 1e-3 box fractions' worth), 400 steps each, for each ``B`` in ``sizes``."""
    from dnet_jax._jax_md import space

    box = energy.strained_box(net.box, jnp.asarray(1e-3, net.positions.dtype))
    _, shift = space.periodic_general(box, fractional_coordinates=True, wrapped=True)
    init, apply, _ = relax.fire_minimizer(lambda s: energy.spring_forces(net, s, box)[0], shift,
                                          relax.FireSettings())
    one = lambda s: jax.lax.fori_loop(0, steps, lambda i, st: apply(st),
                                      init(s, mass=1.0)).position
    run = jax.jit(jax.vmap(one))
    rows = []
    for b in sizes:
        kick = 1e-3 * jax.random.normal(jax.random.PRNGKey(b), (b,) + net.positions.shape)
        s = net.positions[None] + kick / jnp.sqrt(net.box[0, 0])
        t = time.perf_counter()
        jax.block_until_ready(run(s))
        compile_s = time.perf_counter() - t
        wall, _ = best_of(lambda: run(s), repeat)
        rows.append({"batch": b, "compile_s": compile_s, "wall_s": wall,
                     "member_steps_per_s": b * steps / wall})
    base = rows[0]["member_steps_per_s"]
    for r in rows:
        r["throughput_x_first"] = r["member_steps_per_s"] / base
    return rows


class _Budget(Exception):
    pass


def stretch_for(net, budget_s: float) -> dict:
    """Stretch ``net`` (preset fast, fire_alpha 0.2) for ``budget_s`` seconds of wall time."""
    from dnet_jax.scenes import preset, stretch

    protocol = preset("fast", fire_alpha=0.2)
    seen = {"events": 0, "breaks": 0, "eps": 0.0, "sigma": 0.0, "first_s": None,
            "broken": 0}
    t0 = time.perf_counter()

    def watch(state, event, wall):
        if seen["first_s"] is None:
            seen["first_s"] = time.perf_counter() - t0  # compilation and the first event
        seen["events"] += 1
        seen["breaks"] += int(bool(event.broke))
        seen["broken"] += int(np.sum(np.asarray(event.n_broken)))
        seen["eps"], seen["sigma"] = float(event.eps), float(np.asarray(event.stress)[0, 1, 1])
        if time.perf_counter() - t0 > budget_s:
            raise _Budget

    done = False
    try:
        stretch(net, protocol, callback=watch)
        done = True
    except _Budget:
        pass
    wall = time.perf_counter() - t0
    run_s = wall - (seen["first_s"] or 0.0)
    return {**seen, "finished": done, "wall_s": wall, "protocol": "preset fast, fire_alpha 0.2",
            "s_per_break_event": run_s / max(seen["breaks"] - 1, 1)}


def device_facts() -> dict:
    d = jax.devices()[0]
    out = {"backend": jax.default_backend(), "device": str(d.device_kind), "jax": jax.__version__}
    stats = getattr(d, "memory_stats", lambda: None)()
    if stats:
        out["peak_bytes_in_use"] = int(stats.get("peak_bytes_in_use", 0))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--nets", nargs="+", required=True, help="network or run files")
    ap.add_argument("--batch", type=int, nargs="+", default=[1, 4, 16])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--stretch", default=None, help="a network file to stretch for --budget s")
    ap.add_argument("--budget", type=float, default=240.0)
    ap.add_argument("-o", "--out", default="out/bench_device.json")
    args = ap.parse_args(argv)
    print(device_facts(), flush=True)
    rows = []
    for path in args.nets:
        net = _network(None, path)
        label = {"file": path, "nodes": int(net.n_nodes), "bonds": int(net.n_bonds)}
        for dtype in (jnp.float64, jnp.float32):
            n = net.astype(dtype)
            box = energy.strained_box(n.box, jnp.asarray(1e-3, dtype))
            row = {**label, "dtype": jnp.dtype(dtype).name,
                   "fire_step_analytic_s": fire_step_s(n, box, "analytic", args.repeat),
                   "fire_step_grad_s": fire_step_s(n, box, "grad", args.repeat)}
            rows.append(row)
            print(row, flush=True)
        for r in batch_throughput(net, args.batch, repeat=args.repeat):
            rows.append({**label, "dtype": "float64", **r})
            print(rows[-1], flush=True)
        write_json(args.out, {"command": " ".join(sys.argv), "device": device_facts(),
                              "rows": rows})
    result = {"command": " ".join(sys.argv), "device": device_facts(), "rows": rows}
    if args.stretch:
        result["stretch"] = {"file": args.stretch, **stretch_for(_network(None, args.stretch),
                                                                  args.budget)}
        print(result["stretch"], flush=True)
    result["device"] = device_facts()
    write_json(args.out, result)


if __name__ == "__main__":
    main()
