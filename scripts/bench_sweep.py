"""Sweep throughput: points per hour with worker processes against one process.

Runs the same small sweep (double networks, M x seeds, one protocol) twice in fresh
directories: once with ``--workers 0`` (one process, points one after another) and once with
``--workers N`` (N local worker processes, one thread each). Each point generates its network,
compiles its event (network shapes differ) and stretches to failure, so the times include
everything a user waits for. Reported: wall time, points per hour and the ratio.

    python scripts/bench_sweep.py [--n 32] [--M 2.5 3] [--seeds 0-1] [--preset fast]
        [--workers 2] [-o out/bench_sweep.json]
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
    ap.add_argument("--seeds", default="0-1")
    ap.add_argument("--preset", default="fast")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("-o", "--output", default="out/bench_sweep.json")
    args = ap.parse_args()
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from _bench import write_json

    rows = []
    for workers in (0, args.workers):
        out = tempfile.mkdtemp(prefix="bench-sweep-")
        shutil.rmtree(out)
        cmd = [sys.executable, "-m", "dnet_jax.cli", "sweep", "--n-matrix", str(args.n ** 2),
               "--M", *args.M, "--seeds", args.seeds, "--preset", args.preset,
               "--workers", str(workers), "-o", out, "--json"]
        t = time.perf_counter()
        proc = subprocess.run(cmd, capture_output=True, text=True)
        wall = time.perf_counter() - t
        if proc.returncode != 0:
            print(proc.stderr[-3000:], file=sys.stderr)
            raise SystemExit(f"sweep with --workers {workers} failed")
        import json

        res = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append({"workers": workers, "points": res["points"], "wall_s": wall,
                     "points_per_hour": 3600 * res["points"] / wall})
        print(f"--workers {workers}: {res['points']} points in {wall:.1f} s, "
              f"{rows[-1]['points_per_hour']:.0f} points/hour", flush=True)
        shutil.rmtree(out)
    ratio = rows[1]["points_per_hour"] / rows[0]["points_per_hour"]
    print(f"{args.workers} worker processes / one process: {ratio:.2f}x")
    write_json(args.output, {"args": vars(args), "rows": rows, "ratio": ratio})


if __name__ == "__main__":
    main()
