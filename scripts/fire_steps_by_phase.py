"""Where an event's FIRE steps go: the step's relaxation, the crossing probes, the cascade rounds.

A run file records each event's relaxations and FIRE steps in total. This script runs events
again with a FIRE minimiser that reports every relaxation (a `jax.debug.callback` in its
``relax_warm``) and says, for each, where it was called from: the event kernel's step-and-search
loop (`scenes.advance`; its first pass is the step, the rest are probes) or the cascade's
break-and-relax loop (`breaking.rules`; its first pass relaxes the given state and is not a
round). The phases' steps add up to each event's ``fire_steps`` (checked).

Starts from a network file at eps = 0, or from a run file's newest checkpoint (the file is
only read), and runs to ``--max-strain`` or ``--events`` events:

    python scripts/fire_steps_by_phase.py out/paper_size/d320_seed0.h5 --events 60 \
        --warm-start chord -o benchmarks/results/fire_steps_by_phase_320_chord.json
    python scripts/fire_steps_by_phase.py d64.h5 --preset fast --max-strain 2.0 \
        --cascade-coarse-tol 1e-5

Prints steps per relaxation and per event for each phase; docs/paper_size.md.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

from dnet_jax.minimise.fire import FireSettings  # noqa: E402

PHASES = ("step", "probe", "round")
_LOG: list = []


def _site() -> str:
    """The caller of ``relax_warm`` at trace time: the event kernel or a cascade."""
    for frame in inspect.stack()[2:8]:
        if frame.filename.endswith("advance.py"):
            return "search"
        if frame.filename.endswith("rules.py"):
            return "cascade"
    raise RuntimeError("relax_warm called from neither the event kernel nor a cascade")


class TracedFire(FireSettings):
    """FIRE that reports each relaxation's call site and steps to the host."""

    def relax_warm(self, net, box, positions, warm):
        site, tol = _site(), self.force_tol
        r, warm = super().relax_warm(net, box, positions, warm)
        jax.debug.callback(lambda steps: _LOG.append((site, tol, int(steps))), r.steps)
        return r, warm


def _phases(log, force_tol) -> dict:
    """One event's relaxations by phase: counts and steps. A cascade pass is one relaxation,
    or (``coarse_tol``) a coarse one and, where it did not decide, its continuation at the
    full tolerance; the first pass relaxes the given state and is not a round."""
    out = {p: [0, 0] for p in PHASES}
    search = [s for site, _, s in log if site == "search"]
    assert search and any(site == "cascade" for site, _, _ in log), log
    passes = []
    for site, tol, steps in log:
        if site != "cascade":
            continue
        if tol == force_tol and passes and passes[-1][0] != force_tol:
            passes[-1] = (force_tol, passes[-1][1] + steps)   # the continuation of a coarse one
        else:
            passes.append((tol, steps))
    coarse_only = sum(1 for tol, _ in passes[1:] if tol != force_tol)
    out["step"] = [1, search[0]]
    out["probe"] = [len(search) - 1, sum(search[1:])]
    out["round"] = [len(passes) - 1, sum(steps for _, steps in passes[1:])]
    out["fresh_steps"] = passes[0][1]
    out["rounds_decided_coarse"] = coarse_only
    return out


def _start(path, protocol_override):
    """``(network, state or None, protocol)`` from a network file or a run file."""
    import h5py

    from dnet_jax.records import runfile
    from dnet_jax.records.runfile.resuming import protocol_of
    from dnet_jax.scenes import StretchProtocol, StretchState

    with h5py.File(path, "r", swmr=True) as f:
        is_run = "events" in f
    if not is_run:
        from dnet_jax.io import load_network

        net = load_network(path)
        net = net[0] if isinstance(net, tuple) else net
        return net, None, protocol_override(None)
    run = runfile.read_run(path)
    cp = run["checkpoint"]
    net = run["network"]
    state = StretchState(net.with_intact(jnp.asarray(cp["intact"])),
                         jnp.asarray(cp["positions"]), jnp.asarray(cp["eps"]),
                         jnp.zeros((), bool), jnp.asarray(cp["break_ratio"]),
                         jnp.asarray(cp["velocity"]))
    return net, state, protocol_override(protocol_of(run, StretchProtocol))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("path", help="network file (.h5) or run file (its newest checkpoint)")
    ap.add_argument("--preset", default="fast", help="for a network file (default fast)")
    ap.add_argument("--warm-start", default=None, help="override the warm start")
    ap.add_argument("--cascade-coarse-tol", type=float, default=None,
                    help="override the cascade's coarse tolerance (0: off)")
    ap.add_argument("--max-strain", type=float, default=None)
    ap.add_argument("--events", type=int, default=None, help="stop after this many events")
    ap.add_argument("-o", "--out", default=None, help="JSON summary")
    args = ap.parse_args(argv)
    from dnet_jax.scenes.stretch import advance_host, preset

    def override(protocol):
        p = preset(args.preset) if protocol is None else protocol
        changes = {}
        if args.warm_start:
            changes["warm_start"] = args.warm_start
        if args.max_strain is not None:
            changes["max_strain"] = args.max_strain
        if args.cascade_coarse_tol is not None:
            changes["cascade_coarse_tol"] = args.cascade_coarse_tol
        p = p.replace(**changes) if changes else p
        fire = p.minimiser
        if not isinstance(fire, FireSettings):
            ap.error(f"the protocol's minimiser is {fire.name!r}: this script traces FIRE")
        traced = TracedFire(**{k: getattr(fire, k) for k in fire.__dataclass_fields__})
        import equinox as eqx

        return eqx.tree_at(lambda q: q.minimiser, p, traced)

    net, state, protocol = _start(args.path, override)
    if state is None:
        from dnet_jax.scenes import initial_state

        state = initial_state(net)
    totals = {p: [0, 0] for p in PHASES}
    events, broke, decided, t0 = [], 0, 0, time.perf_counter()
    limit = args.events or 10**9
    target = protocol.stop.max_strain
    while len(events) < limit and float(state.eps) < target - 1e-12:
        _LOG.clear()
        state, event = advance_host(state, protocol)[:2]
        jax.effects_barrier()
        ph = _phases(list(_LOG), protocol.fire.force_tol)
        total = sum(ph[p][1] for p in PHASES) + ph["fresh_steps"]
        assert total == int(event.fire_steps), (total, int(event.fire_steps), _LOG)
        assert 1 + ph["probe"][0] + ph["round"][0] == int(event.relaxations), (ph, event)
        for p in PHASES:
            totals[p][0] += ph[p][0]
            totals[p][1] += ph[p][1]
        decided += ph["rounds_decided_coarse"]
        broke += int(event.broke)
        events.append({"eps": float(event.eps), "broke": bool(event.broke), **ph})
        if int(state.network.intact.sum()) == 0:
            break
    wall = time.perf_counter() - t0
    n = len(events)
    steps = sum(v[1] for v in totals.values())
    summary = {
        "path": args.path, "warm_start": protocol.stepping.warm_start,
        "cascade_coarse_tol": protocol.cascade.coarse_tol, "events": n,
        "break_events": broke, "eps": [events[0]["eps"], events[-1]["eps"]] if events else [],
        "wall_s": wall, "fire_steps": steps, "rounds_decided_coarse": decided,
        "phases": {p: {"relaxations": c, "fire_steps": s, "per_relaxation": s / max(c, 1),
                       "per_event": s / max(n, 1), "share": s / max(steps, 1)}
                   for p, (c, s) in totals.items()},
        "command": " ".join(["python", "scripts/fire_steps_by_phase.py", *sys.argv[1:]]),
    }
    for p, v in summary["phases"].items():
        print(f"{p:6s} {v['relaxations']:6d} relaxations {v['fire_steps']:9d} steps "
              f"{v['per_relaxation']:7.1f} a relaxation {v['per_event']:7.1f} an event "
              f"({100 * v['share']:.0f} %)")
    print(f"{n} events ({broke} break events), {steps / max(n, 1):.0f} FIRE steps an event, "
          f"{wall:.0f} s; {decided} rounds decided at the coarse tolerance")
    if args.out:
        with open(args.out, "w") as f:
            json.dump({**summary, "per_event": events}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
