"""Microcracks against the sweep's parameters (issue 13, item 3): how many clusters the broken
sacrificial bonds form, and how large, at the stress peak and on the way to it.

For every finished double-network run of SWEEP_DIR: `damage.microcracks` at the peak
(its snapshot) and at the fractions ``--fractions`` of ``eps*`` (the state after the last event at
or below that strain), with the broken fraction there and, for comparison, the cracks that as
many sacrificial bonds broken at random would form (`damage.random_cracks`, the null model of
diffuse damage); the largest pre-peak cascade and its extent (`damage.damage_summary`); means
and standard errors over seeds per value of the ``--by`` columns, as ``OUT.md`` (and every
row in ``OUT.json``).

    dnet sweep --network double --n-matrix 2304 --M 2 3 5 --seeds 0-3 --preset fast \\
        -o out/cracks
    dnet sweep --network double --n-matrix 2304 --mu-m 0.05 0.2 0.8 --seeds 0-3 \\
        --preset fast -o out/cracks
    python scripts/microcracks.py out/cracks --by M mu_m -o docs/microcracks
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np


def crack_columns(run, eps_star: float, fractions) -> dict:
    """Cracks, and as many random breaks' cracks, at each fraction of ``eps_star`` and at the
    peak's snapshot (the state that defines ``f``, before any cascade at the same strain)."""
    from dnet_jax.analysis.damage import microcracks, random_cracks
    from dnet_jax.network import SACRIFICIAL

    n_s = int(np.sum(np.asarray(run.network.kind) == SACRIFICIAL))
    out = {}
    for frac in (*fractions, "peak"):
        tag = frac if frac == "peak" else f"{frac:g}"
        cracks = microcracks(run, frac if frac == "peak" else frac * eps_star)
        broken = int(cracks.sum())    # (the cracks partition the broken sacrificial bonds)
        chance = random_cracks(run.network, broken, seed=int(run.spec.get("seed", 0)))
        out.update({f"f_{tag}": broken / n_s, f"cracks_{tag}": int(cracks.size),
                    f"largest_{tag}": int(cracks[0]) if cracks.size else 0,
                    f"largest_share_{tag}": float(cracks[0] / broken) if broken else 0.0,
                    f"cracks_random_{tag}": int(chance.size),
                    f"largest_random_{tag}": int(chance[0]) if chance.size else 0})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweep_dir")
    ap.add_argument("--by", nargs="+", default=["M", "mu_m"])
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.25, 0.5, 0.75])
    ap.add_argument("-o", "--out", default="docs/microcracks")
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    from dnet_jax import analysis
    from dnet_jax.analysis.damage import sweep_damage
    from dnet_jax.records.run import load_run

    rows, _ = sweep_damage(args.sweep_dir, {"network": ["double"]})
    for r in rows:
        run = load_run(os.path.join(args.sweep_dir, "runs", f"{r['point']}.h5"))
        r.update(crack_columns(run, r["eps_star"], args.fractions))
    tags = [f"{f:g}" for f in args.fractions] + ["peak"]
    cols = ["eps_star", "f", "max_cascade_before_peak", "max_extent_before_peak"]
    for t in tags:
        cols += [f"f_{t}", f"cracks_{t}", f"cracks_random_{t}", f"largest_{t}",
                 f"largest_random_{t}"]
    lines = ["| " + " | ".join(args.by) + " | seeds | " + " | ".join(cols) + " |",
             "|---" * (len(args.by) + 1 + len(cols)) + "|"]
    for key in sorted({tuple(r[b] for b in args.by) for r in rows}):
        sel = [r for r in rows if tuple(r[b] for b in args.by) == key]
        cells = []
        for c in cols:
            v = np.array([float(r[c]) for r in sel])
            cells.append(f"{v.mean():.4g} ± {float(analysis.standard_error(v)):.2g}")
        lines.append("| " + " | ".join(f"{k:g}" for k in key) + f" | {len(sel)} | "
                     + " | ".join(cells) + " |")
    with open(args.out + ".md", "w") as fh:
        fh.write("Columns with a suffix are taken at that fraction of eps* ('peak': at eps*).\n\n"
                 + "\n".join(lines) + "\n")
    with open(args.out + ".json", "w") as fh:
        json.dump(rows, fh, indent=1, default=float)
    print("\n".join(lines))


if __name__ == "__main__":
    main()
