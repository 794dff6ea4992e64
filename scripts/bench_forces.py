"""Benchmark: four ways to sum the spring forces on the nodes, against the library's.

One force evaluation (the bond vectors, the tensions and their sum on the nodes) is most of a
FIRE step. The library (`energy.spring_forces`) gathers the two end positions of each bond and
sums each bond's pull on its two nodes by two unsorted segment sums (XLA's scatter-add). The
alternatives, each jitted with the network as an argument (as in a relaxation):

* ``sorted``: the same sums over bonds pre-sorted by each end (``indices_are_sorted``);
* ``gather``: no scatter: a node-by-slot incidence table (``(n, max degree)``, padded with a
  zero row) gathers each node's bond pulls and sums them along the slot axis;
* ``soa``: x and y as separate ``(b,)`` arrays (structure of arrays) with the 2x2 box written
  out, so that no array has a minor axis of length 2.

Reports the time of one evaluation (best of ``--repeat`` runs of ``--calls`` calls), its ratio
to the library's measured in the same run, and the largest difference from the library's
forces. Measured on the 2-core EPYC: ``docs/stretch_speed.md``.

``--fire-steps`` measures instead what a FIRE step costs, in ns per bond, against one compiled
force pass over the same arrays (`dnet_jax.native.spring_forces`, the floor): the package's
force pass (`energy.spring_forces`, XLA), jax-md's FIRE step (``FireSettings(step="xla")``)
and the compiled FIRE step (``step="compiled"``), on the network as generated ("file" order)
and renumbered along a Morton curve (`network.spatially_ordered`), with ``--threads`` threads
in the compiled kernels. Steps are timed over a capped relaxation (``--fire-calls`` steps) from
the affine state at eps = 0.3; docs/paper_size.md, "The compiled FIRE step".

    python scripts/bench_forces.py [--sizes 48 128] [--net-file A.h5 B.h5 ...] [--calls 100]
                                   [-o docs/bench_forces.json]
    taskset -c 0 python scripts/bench_forces.py --fire-steps --net-file A.h5 ... --threads 1
    python scripts/bench_forces.py --fire-steps --net-file A.h5 ... --threads 1 2
"""

from __future__ import annotations

import argparse
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import energy  # noqa: E402
from dnet_jax.network import reference_separations  # noqa: E402


def _pulls(net, d):
    l = jnp.sqrt(jnp.sum(d * d, axis=-1))
    k = jnp.where(net.active, net.mu / net.l0, 0.0)
    return (k * (l - net.l0) / jnp.where(l > 0, l, 1.0))[:, None] * d


def variants(net):
    """``name -> f(net, positions, box, extra) -> (n, 2) forces`` and each one's ``extra``."""
    bonds = np.asarray(net.bonds)
    n = net.positions.shape[0]
    order0, order1 = np.argsort(bonds[:, 0], kind="stable"), np.argsort(bonds[:, 1], kind="stable")
    sorted_extra = tuple(jnp.asarray(a) for a in (order0, bonds[order0, 0], order1,
                                                  bonds[order1, 1]))
    b = bonds.shape[0]
    degree = np.bincount(bonds.ravel(), minlength=n)
    slot, sign = np.full((n, degree.max()), b, np.int32), np.zeros((n, degree.max()))
    ends = np.concatenate([bonds[:, 0], bonds[:, 1]])
    rows = np.concatenate([np.arange(b), np.arange(b)])
    signs = np.concatenate([np.ones(b), -np.ones(b)])
    order = np.argsort(ends, kind="stable")
    start = np.concatenate([[0], np.cumsum(degree)[:-1]])
    position = np.arange(2 * b) - start[ends[order]]
    slot[ends[order], position], sign[ends[order], position] = rows[order], signs[order]
    gather_extra = (jnp.asarray(slot), jnp.asarray(sign))

    def library(net, s, box, extra):
        return energy.spring_forces(net, s, box)[0]

    def sorted_sums(net, s, box, extra):
        p0, i0, p1, i1 = extra
        pull = _pulls(net, energy.bond_vectors(net, s, box))
        f = (jax.ops.segment_sum(pull[p0], i0, n, indices_are_sorted=True)
             - jax.ops.segment_sum(pull[p1], i1, n, indices_are_sorted=True))
        return jnp.where(net.node_valid[:, None], f, 0.0)

    def gather(net, s, box, extra):
        slot, sign = extra
        pull = _pulls(net, energy.bond_vectors(net, s, box))
        padded = jnp.concatenate([pull, jnp.zeros((1, 2), pull.dtype)])
        f = jnp.einsum("nk,nkc->nc", sign, padded[slot])
        return jnp.where(net.node_valid[:, None], f, 0.0)

    def soa(net, s, box, extra):
        i, j = net.bonds[:, 0], net.bonds[:, 1]
        ref = reference_separations(net)
        sx, sy = s[:, 0], s[:, 1]
        ux, uy = sx[j] - sx[i], sy[j] - sy[i]
        ux, uy = ux - jnp.round(ux - ref[:, 0]), uy - jnp.round(uy - ref[:, 1])
        dx, dy = box[0, 0] * ux + box[0, 1] * uy, box[1, 0] * ux + box[1, 1] * uy
        l = jnp.sqrt(dx * dx + dy * dy)
        c = jnp.where(net.active, net.mu / net.l0, 0.0) * (l - net.l0) / jnp.where(l > 0, l, 1.0)
        fx = jax.ops.segment_sum(c * dx, i, n) - jax.ops.segment_sum(c * dx, j, n)
        fy = jax.ops.segment_sum(c * dy, i, n) - jax.ops.segment_sum(c * dy, j, n)
        return jnp.where(net.node_valid[:, None], jnp.stack([fx, fy], -1), 0.0)

    return {"library (segment_sum)": (library, ()), "sorted": (sorted_sums, sorted_extra),
            "gather": (gather, gather_extra), "soa": (soa, ())}


def bench(net, repeat: int, calls: int, eps: float = 0.3) -> list[dict]:
    box = energy.strained_box(net.box, jnp.asarray(eps))
    kick = 1e-3 * jax.random.normal(jax.random.PRNGKey(0), net.positions.shape)
    s = net.positions + kick / jnp.sqrt(net.box[0, 0])
    found = variants(net)
    fns = {name: jax.jit(fn) for name, (fn, _) in found.items()}
    ref = fns["library (segment_sum)"](net, s, box, ())
    rows = {}
    for _ in range(repeat):  # rounds interleaved, so that a busy neighbour hits all alike
        for name, (_, extra) in found.items():
            f = fns[name]
            out = jax.block_until_ready(f(net, s, box, extra))
            t = time.perf_counter()
            for _ in range(calls):
                out = f(net, s, box, extra)
            jax.block_until_ready(out)
            ms = (time.perf_counter() - t) / calls * 1e3
            row = rows.setdefault(name, {"variant": name, "ms": ms,
                                         "max_diff": float(jnp.max(jnp.abs(out - ref)))})
            row["ms"] = min(row["ms"], ms)
    base = rows["library (segment_sum)"]["ms"]
    for row in rows.values():
        row["x_library"] = base / row["ms"]
    return list(rows.values())


def fire_step_rows(net, threads, repeat: int, steps: int, eps: float = 0.3) -> list[dict]:
    """ns per bond of the force passes and FIRE steps (module docstring), both numberings."""
    from dnet_jax import native
    from dnet_jax.minimise import fire
    from dnet_jax.network import bond_images, spatially_ordered

    box = energy.strained_box(net.box, jnp.asarray(eps))
    b = int(net.n_bonds)
    rows = []
    for order, nt in (("file", net), ("morton", spatially_ordered(net))):
        k, im = energy.spring_constants(nt), bond_images(nt)
        cases = {"force pass, package (XLA)": (jax.jit(
            lambda s, nt=nt: energy.spring_forces(nt, s, box)[0]), 1)}
        for th in threads:
            cases[f"force pass, compiled, {th} thread(s)"] = (jax.jit(
                lambda s, nt=nt, k=k, im=im, th=th: native.spring_forces(
                    s, box, nt.bonds, im, k, nt.l0, nt.node_valid, threads=th)), 1)
        settings = {"FIRE step, jax-md (XLA)": fire.FireSettings(
            force_tol=1e-14, max_steps=steps, step="xla")}
        for th in threads:
            settings[f"FIRE step, compiled, {th} thread(s)"] = fire.FireSettings(
                force_tol=1e-14, max_steps=steps, step="compiled", threads=th)
        for name, st in settings.items():
            cases[name] = (jax.jit(lambda s, nt=nt, st=st: fire.relax(nt, box, s, st).positions),
                           steps)
        times = {}
        for _ in range(repeat):  # rounds interleaved, so that a busy neighbour hits all alike
            for name, (fn, per) in cases.items():
                jax.block_until_ready(fn(nt.positions))
                t = time.perf_counter()
                jax.block_until_ready(fn(nt.positions))
                times[name] = min(times.get(name, np.inf), (time.perf_counter() - t) / per)
        floor = times[f"force pass, compiled, {threads[0]} thread(s)"]
        for name, t in times.items():
            rows.append({"order": order, "case": name, "ms": 1e3 * t, "ns_per_bond": 1e9 * t / b,
                         "x_compiled_pass": t / floor})
    floor = next(r["ms"] for r in rows if r["order"] == "morton"
                 and r["case"] == f"force pass, compiled, {threads[0]} thread(s)")
    for r in rows:  # against one compiled pass over the spatially ordered arrays
        r["x_ordered_compiled_pass"] = r["ms"] / floor
    return rows


def _network(size, path=None):
    if path:
        import h5py

        from dnet_jax.io.hdf5 import read_network_group

        with h5py.File(path, "r") as f:
            return read_network_group(f["network"] if "network" in f else f)
    from dnet_jax import generate

    return generate.build(generate.NetworkSpec(n_matrix=size * size, M=3.0, mu_m=0.2,
                                               lam_m=3.0, seed=0))[0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[48, 128])
    ap.add_argument("--net-file", nargs="+", default=None,
                    help="run or network files (instead of --sizes)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--calls", type=int, default=100)
    ap.add_argument("--fire-steps", action="store_true",
                    help="time FIRE steps against a compiled force pass instead")
    ap.add_argument("--threads", type=int, nargs="+", default=[1])
    ap.add_argument("--fire-calls", type=int, default=200, help="FIRE steps per timed call")
    ap.add_argument("-o", "--out", default="out/bench_forces.json")
    args = ap.parse_args(argv)
    results = []
    jobs = [(None, p) for p in args.net_file] if args.net_file else [(n, None) for n in args.sizes]
    for size, path in jobs:
        net = _network(size, path)
        label = f"{int(round(np.sqrt(net.n_nodes)))}^2 nodes" if size is None else f"{size}^2"
        if args.fire_steps:
            for row in fire_step_rows(net, args.threads, args.repeat, args.fire_calls):
                row.update(size=label, bonds=int(net.n_bonds))
                results.append(row)
                print(f"{label:>14s} {row['order']:6s} {row['case']:34s} {row['ms']:8.3f} ms "
                      f"{row['ns_per_bond']:6.2f} ns/bond  x{row['x_ordered_compiled_pass']:.2f}",
                      flush=True)
            continue
        for row in bench(net, args.repeat, args.calls):
            row.update(size=label, bonds=int(net.n_bonds))
            results.append(row)
            print(f"{label:>12s} {row['variant']:24s} {row['ms']:8.3f} ms  x{row['x_library']:.2f}"
                  f"  max diff {row['max_diff']:.1e}", flush=True)
    write_json(args.out, {"command": " ".join(sys.argv), "rows": results})


if __name__ == "__main__":
    main()
