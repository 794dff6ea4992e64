"""Stretch runs at the extremes of the parameters (issue 12, item 5): every run must end with a
stated reason (`analysis.stop_reason`) and no NaN, in float64 and in float32.

Cases (double networks at N_M = 400 unless said; M = 3, mu_m = 0.2, lam_m = 3 otherwise):
mu_m = 1e-4 and 10, lam_m = 0.5 and 10, M = 2, M = 10 (N_M = 1600, so N_S = 16), the
reference, and the reference with every bond broken; each stretched to strain 10 with the
``fast`` preset (float32: ``force_tol = root_tol = 1e-5``, what float32 resolves). A float64 run
that FIRE does not converge is run again on the Newton engine (``newton`` preset).

    python scripts/extremes.py -o docs/extremes            # writes extremes.json and .md
    python scripts/extremes.py -o docs/extremes --cases "M = 2" --keep rows.jsonl   # rerun some

Each run's row: converged, stop reason, events, bonds broken, eps*, Sigma*, whether any NaN
appeared (stress, strain, final positions), wall time.
"""

import argparse
import json
import os
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from dnet_jax import generate  # noqa: E402
from dnet_jax.records import run  # noqa: E402
from dnet_jax.records import runfile  # noqa: E402
from dnet_jax.analysis.summary import summarise  # noqa: E402
from dnet_jax.scenes.protocol import preset  # noqa: E402

BASE = dict(network="double", n_matrix=400, M=3.0, mu_m=0.2, lam_m=3.0, seed=0)
CASES = {
    "reference": {},
    "mu_m = 1e-4": {"mu_m": 1e-4},
    "mu_m = 10": {"mu_m": 10.0},
    "lam_m = 0.5": {"lam_m": 0.5},
    "lam_m = 10": {"lam_m": 10.0},
    "M = 2": {"M": 2.0},
    "M = 10 (N_M = 1600)": {"M": 10.0, "n_matrix": 1600},
    "fully broken": {},
}
MAX_STRAIN = 10.0


def one(name, spec_kw, dtype, preset_name, tmp):
    spec = generate.NetworkSpec(**{**BASE, **spec_kw})
    net = generate.build(spec)[0]
    if name == "fully broken":
        net = net.with_intact(jnp.zeros_like(net.intact))
    over = {"max_strain": MAX_STRAIN}
    if dtype == "float32":
        net = net.astype(jnp.float32)
        over.update(force_tol=1e-5, root_tol=1e-5)
    proto = preset(preset_name, **over)
    path = os.path.join(tmp, "run.h5")
    if os.path.exists(path):
        os.remove(path)
    t = time.perf_counter()
    runfile.stretch_to_file(net, proto, path)
    wall = time.perf_counter() - t
    r = run.load_run(path)
    row = summarise(r)
    final = np.asarray(r.snapshots["end"]["positions"]) if "end" in r.snapshots else np.zeros(1)
    nan = bool(np.isnan(r.events["stress"]).any() or np.isnan(r.events["eps"]).any()
               or np.isnan(final).any())
    out = {"case": name, "dtype": dtype, "preset": preset_name, "converged": row["converged"],
           "stop_reason": row["stop_reason"], "events": row["events"],
           "unconverged_events": row["unconverged_events"],
           "broken": [row["broken_sacrificial"], row["broken_matrix"]],
           "eps_end": float(r.events["eps"][-1]), "eps_star": row["eps_star"],
           "sigma_star": row["sigma_star"], "fire_steps": row["fire_steps"], "nan": nan,
           "wall_s": wall}
    print(json.dumps(out), flush=True)
    return out


def table(rows):
    head = ("| case | dtype | engine | converged | stop reason | events (unconverged) | "
            "broken S, M | eps at end | eps* | Sigma* | NaN | wall (s) |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    fmt = lambda v: "–" if v is None or (isinstance(v, float) and np.isnan(v)) else f"{v:.4g}"
    return head + "".join(
        f"| {r['case']} | {r['dtype']} | {r['preset']} | {'yes' if r['converged'] else 'no'} | "
        f"{r['stop_reason']} | {r['events']} ({r['unconverged_events']}) | "
        f"{r['broken'][0]}, {r['broken'][1]} | {fmt(r['eps_end'])} | {fmt(r['eps_star'])} | "
        f"{fmt(r['sigma_star'])} | {'yes' if r['nan'] else 'no'} | {r['wall_s']:.1f} |\n"
        for r in rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("-o", "--output", required=True, help="output stem (.json and .md)")
    ap.add_argument("--cases", nargs="*", default=list(CASES), help="subset of the cases")
    ap.add_argument("--dtypes", nargs="*", default=["float64", "float32"])
    ap.add_argument("--presets", nargs="*", default=["fast", "newton"],
                    help="newton runs only where float64 fast did not converge")
    ap.add_argument("--keep", metavar="JSONL", help="rows of an earlier run (one JSON object "
                    "per line, as this script prints them) to keep where not run again")
    args = ap.parse_args(argv)
    unknown = set(args.cases) - set(CASES)
    if unknown:
        print(f"error: --cases: unknown {sorted(unknown)}; known: {list(CASES)}",
              file=sys.stderr)
        return 2
    kept = []
    if args.keep:
        with open(args.keep) as f:
            kept = [json.loads(line) for line in f if line.strip()]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.cases:
            for dtype in args.dtypes:
                fast = None
                if "fast" in args.presets:
                    rows.append(fast := one(name, CASES[name], dtype, "fast", tmp))
                else:
                    fast = next((r for r in kept if (r["case"], r["dtype"], r["preset"])
                                 == (name, dtype, "fast")), None)
                if ("newton" in args.presets and dtype == "float64" and fast is not None
                        and not fast["converged"]):
                    rows.append(one(name, CASES[name], dtype, "newton", tmp))
    done = {(r["case"], r["dtype"], r["preset"]) for r in rows}
    rows += [r for r in kept if (r["case"], r["dtype"], r["preset"]) not in done]
    order = {name: i for i, name in enumerate(CASES)}
    rows.sort(key=lambda r: (order[r["case"]], r["dtype"] != "float64", r["preset"] != "fast"))
    with open(args.output + ".json", "w") as f:
        json.dump(rows, f, indent=1)
    with open(args.output + ".md", "w") as f:
        f.write(f"Written by `python scripts/extremes.py -o {args.output}` "
                f"(jax {jax.__version__}).\n\n" + table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
