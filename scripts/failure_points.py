"""The failure point of run files, as recorded and at the located crossings, and how their
break strains agree with the first file's.

For each run file: its minimiser and ``locate``, the break events, ``eps*``, ``Sigma*``, ``f``
(`analysis.failure`: the maximum over the recorded equilibria) and ``eps_star_crossing``,
``sigma_star_crossing``, ``f_crossing`` (the located crossings' states in the maximum: what
two engines that break the same bonds agree on), and, after the first, how many of its break
strains agree with the first file's to ``--tol``.

    python scripts/failure_points.py out/x256/fire.h5 out/x256/hybrid.h5 [--tol 1e-6]
"""

from __future__ import annotations

import argparse

import numpy as np


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("runs", nargs="+", help="run files (.h5)")
    ap.add_argument("--tol", type=float, default=1e-6, help="break strains agree to this")
    args = ap.parse_args()
    import jax

    jax.config.update("jax_enable_x64", True)
    from dnet_jax.analysis.observables import failure
    from dnet_jax.records.run import load_run

    first = None
    print("| run | minimiser | locate | break events | eps* | Sigma* | f | eps_star_crossing "
          "| sigma_star_crossing | f_crossing | breaks as the first's |")
    print("|---" * 11 + "|")
    for path in args.runs:
        run = load_run(path)
        o = failure(run)
        broke = np.asarray(run.events["broke"]).astype(bool)
        eps = np.asarray(run.events["eps"])[broke]
        if first is None:
            first, same = eps, "–"
        else:
            n = min(first.size, eps.size)
            agree = np.abs(first[:n] - eps[:n]) < args.tol
            lead = int(np.argmin(agree)) if not agree.all() else n
            same = f"{lead}/{max(first.size, eps.size)} leading"
        print(f"| {path} | {run.protocol.get('minimiser')} | {run.protocol.get('locate')} | "
              f"{int(broke.sum())} | {o['eps_star']:.8f} | {o['sigma_star']:.7f} | "
              f"{o['f']:.6f} | {o['eps_star_crossing']:.8f} | {o['sigma_star_crossing']:.7f} | "
              f"{o['f_crossing']:.6f} | {same} |")


if __name__ == "__main__":
    main()
