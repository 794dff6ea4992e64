"""A/B timing of the compiled FIRE kernel against an earlier revision's, alternating processes.

The machine this project runs on is noisy (other tenants' memory traffic changes a 320^2 step
by 2x within the hour), so one timing of each kernel says little; this alternates fresh
processes of the two, ``--pairs`` times, on one core, and prints each pair's ratio. The old
kernel is this checkout's package with ``dnet_jax/native/fire_relax.cc`` taken from
``--old-rev`` (built into its own cache), so only the kernel differs.

Each process relaxes a network from the affine state at eps = 0.3 for ``--steps`` FIRE steps,
``--repeat`` times, and reports the fastest per step (the harness's per-call cost, about 1 ms
a step at 320^2 for 200 steps, is in both).

    taskset -c 1 python benchmarks/kernel_ab.py NET.h5 --old-rev a7d12d2 [--pairs 2]
        [--threads 1] [-o benchmarks/results/kernel_ab_320.json]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

CHILD = r"""
import sys, time, jax
jax.config.update("jax_enable_x64", True)
import dnet_jax
assert dnet_jax.__file__.startswith(sys.argv[1]), dnet_jax.__file__
from dnet_jax.io import load_network
from dnet_jax.loading import strained_box
from dnet_jax.minimise.fire import FireSettings, relax
net = load_network(sys.argv[2]); net = net[0] if isinstance(net, tuple) else net
steps, repeat, threads = int(sys.argv[3]), int(sys.argv[4]), int(sys.argv[5])
box = strained_box(net.box, 0.3)
f = jax.jit(lambda n, b: relax(n, b, None, FireSettings(step="compiled", threads=threads,
                                                        max_steps=steps)))
r = f(net, box); r.positions.block_until_ready()
best = float("inf")
for _ in range(repeat):
    t = time.perf_counter(); r = f(net, box); r.positions.block_until_ready()
    best = min(best, (time.perf_counter() - t) / int(r.steps))
print(best)
"""


def _package_copy(rev: str, where: str) -> str:
    """This checkout's package with the kernel source of ``rev``."""
    dst = os.path.join(where, "old")
    shutil.copytree(os.path.join(ROOT, "dnet_jax"), os.path.join(dst, "dnet_jax"),
                    ignore=shutil.ignore_patterns("__pycache__"))
    src = subprocess.run(["git", "-C", ROOT, "show", f"{rev}:dnet_jax/native/fire_relax.cc"],
                         check=True, capture_output=True, text=True).stdout
    with open(os.path.join(dst, "dnet_jax", "native", "fire_relax.cc"), "w") as f:
        f.write(src)
    return dst


def _time(package: str, cache: str, args) -> float:
    env = {**os.environ, "PYTHONPATH": package, "DNET_JAX_CACHE": cache}
    # from the package's parent, so that the checkout's own package (the working directory
    # comes first on the path of ``python -c``) cannot shadow the old copy
    out = subprocess.run([sys.executable, "-c", CHILD, package, os.path.abspath(args.net),
                          str(args.steps), str(args.repeat), str(args.threads)], env=env,
                         check=True, capture_output=True, text=True, cwd=package).stdout
    return float(out.strip().splitlines()[-1])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("net", help="network file (.h5)")
    ap.add_argument("--old-rev", required=True, help="git revision of the old kernel")
    ap.add_argument("--pairs", type=int, default=2)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("-o", "--out", default=None)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old = _package_copy(args.old_rev, tmp)
        rows = []
        for k in range(args.pairs):
            t_old = _time(old, os.path.join(tmp, "cache_old"), args)
            t_new = _time(ROOT, os.path.join(tmp, "cache_new"), args)
            rows.append({"old_ms": 1e3 * t_old, "new_ms": 1e3 * t_new,
                         "ratio": t_old / t_new})
            print(f"pair {k}: old {1e3 * t_old:.3f} ms a step, new {1e3 * t_new:.3f} ms: "
                  f"{t_old / t_new:.2f}x", flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump({"net": args.net, "old_rev": args.old_rev, "threads": args.threads,
                       "steps": args.steps, "pairs": rows,
                       "command": " ".join(["python", "benchmarks/kernel_ab.py",
                                            *sys.argv[1:]])}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
