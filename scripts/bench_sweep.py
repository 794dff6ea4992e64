"""Sweep throughput: points per hour of each way ``dnet sweep`` can run its points.

Runs the same small sweep (double networks, M x seeds, one protocol) in fresh directories,
once per backend: ``one`` (``--workers 0``: this process, one point after another),
``processes`` (``--workers N`` local worker processes, one thread each), ``dask`` (``--scheduler
local --workers N``: a Dask LocalCluster of N one-thread worker processes) and ``batch``
(``--workers 0 --batch B``: the points as vmapped batches of B, padded to one shape). Each
point generates its network, compiles its event (network shapes differ) and stretches to
failure, so the times include everything a user waits for (and the cluster's start). Reported:
wall time, points per hour and the ratio to the first backend.

    python scripts/bench_sweep.py [--n 32] [--M 2.5 3] [--lam-m 3] [--seeds 0-1] [--preset fast]
        [--workers 2] [--batch 4] [--backends one processes dask batch]
        [-o out/bench_sweep.json]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=32)
    ap.add_argument("--M", nargs="+", default=["2.5", "3"])
    ap.add_argument("--lam-m", default="3", help="matrix threshold of every point")
    ap.add_argument("--seeds", default="0-1")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--backends", nargs="+", default=["one", "processes"],
                    choices=["one", "processes", "dask", "batch"])
    ap.add_argument("-o", "--output", default="out/bench_sweep.json")
    args = ap.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _bench import write_json

    backend_args = {"one": ["--workers", "0"], "processes": ["--workers", str(args.workers)],
                    "dask": ["--scheduler", "local", "--workers", str(args.workers)],
                    "batch": ["--workers", "0", "--batch", str(args.batch)]}
    rows = []
    for backend in args.backends:
        out = tempfile.mkdtemp(prefix="bench-sweep-")
        shutil.rmtree(out)
        cmd = [sys.executable, "-m", "dnet_jax.cli", "sweep", "--n-matrix", str(args.n ** 2),
               "--M", *args.M, "--lam-m", args.lam_m, "--seeds", args.seeds,
               "--preset", args.preset, *backend_args[backend], "-o", out, "--json"]
        t = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            print(proc.stderr[-3000:], file=sys.stderr)
            raise SystemExit(f"sweep with {backend} failed")
        import json

        res = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append({"backend": backend, "args": " ".join(backend_args[backend]),
                     "points": res["points"], "wall_s": wall,
                     "points_per_hour": 3600 * res["points"] / wall})
        rows[-1]["x_first"] = rows[-1]["points_per_hour"] / rows[0]["points_per_hour"]
        print(f"{backend} ({rows[-1]['args']}): {res['points']} points in {wall:.1f} s, "
              f"{rows[-1]['points_per_hour']:.0f} points/hour, "
              f"{rows[-1]['x_first']:.2f}x {args.backends[0]}", flush=True)
        shutil.rmtree(out)
    write_json(args.output, {"args": vars(args), "rows": rows})


if __name__ == "__main__":
    main()
