"""How far the extrapolation of the double network's failure to the paper's N_M = 320^2 depends
on the form of the fit and on the sizes fitted: `stats.fit_line` through the seed means of a
finite-size table (``docs/finite_size.json``, written by ``scripts/finite_size.py``), with
``x = 1 / L`` or ``x = ln L`` (``L = sqrt(N_M)``), over every size or from ``--from`` up, and
``--up-to`` the largest size fitted (larger ones are compared out of sample). Prints a
Markdown table: each fit's value at 320^2 for eps*, Sigma* and f, with errors (widened by the
reduced chi-square where it exceeds 1), and the reduced chi-square of the f fit; with
``--up-to``, a second table sets each fit's prediction at every larger size in the table
against the seed mean measured there.

    python scripts/fit_forms.py docs/finite_size.json --from 2304 --up-to 16384
"""

from __future__ import annotations

import argparse
import json
import math

QUANTITIES = ("eps_star", "sigma_star", "f")
FORMS = {"a + b / L": lambda n: 1 / math.sqrt(n), "a + b ln L": lambda n: 0.5 * math.log(n)}


def fits(rows: list[dict], lowest: int, highest: int | None, at_n=(320.0**2,)) -> list:
    """``(form, sizes fitted, {quantity: [(value, error) at each at_n]}, chi2_dof of f)`` for
    each form, fitted over all sizes and over those from ``lowest`` up (to ``highest``)."""
    from dnet_jax.analysis.stats import fit_line, seed_means

    double = [r for r in rows if r["network"] == "double"
              and (highest is None or r["n_matrix"] <= highest)]
    out = []
    for form, x_of in FORMS.items():
        for low in sorted({min(r["n_matrix"] for r in double), lowest}):
            sel = [{**r, "x": x_of(r["n_matrix"])} for r in double if r["n_matrix"] >= low]
            values, chi2 = {}, float("nan")
            for q in QUANTITIES:
                g = seed_means(sel, "x", q, network="double")[0]
                fit = fit_line(g["x"], g["mean"], g["sem"], at=[x_of(n) for n in at_n])
                values[q] = [a[1:] for a in fit["at"]]
                chi2 = fit["chi2_dof"] if q == "f" else chi2
            sizes = sorted({r["n_matrix"] for r in sel})
            out.append((form, sizes, values, chi2))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("table", help="finite_size.json")
    ap.add_argument("--from", dest="lowest", type=int, default=2304, metavar="N_M",
                    help="the second range starts at this size (default 48^2)")
    ap.add_argument("--up-to", type=int, default=None, metavar="N_M",
                    help="fit only sizes up to this one (default: all)")
    args = ap.parse_args()
    with open(args.table) as fh:
        rows = json.load(fh)["rows"]
    side = lambda n: f"{round(math.sqrt(n))}^2"  # noqa: E731
    print("| fit through the seed means | sizes | `eps*` at 320^2 | `Sigma*` | `f` | "
          "chi-square / dof for `f` |")
    print("|---|---|---|---|---|---|")
    larger = sorted({r["n_matrix"] for r in rows if r["network"] == "double"
                     and args.up_to is not None and r["n_matrix"] > args.up_to})
    table = fits(rows, args.lowest, args.up_to, at_n=[320.0**2] + larger)
    for form, sizes, values, chi2 in table:
        cells = " | ".join(f"{v:.3f} ± {e:.3f}" for v, e in (values[q][0] for q in QUANTITIES))
        print(f"| `{form}` | {side(sizes[0])} to {side(sizes[-1])} | {cells} | {chi2:.2f} |")
    if not larger:
        return
    from dnet_jax.analysis.stats import seed_means

    print("\n| size (out of sample) | quantity | measured (seeds) | "
          + " | ".join(f"`{f}`, {side(s[0])} up" for f, s, _, _ in table) + " |")
    print("|---" * (3 + len(table)) + "|")
    for k, n in enumerate(larger, start=1):
        here = [r for r in rows if r["network"] == "double" and r["n_matrix"] == n]
        for q in QUANTITIES:
            g = seed_means(here, "n_matrix", q, network="double")[0]
            pred = " | ".join(f"{v[q][k][0]:.3f} ± {v[q][k][1]:.3f}" for _, _, v, _ in table)
            print(f"| {side(n)} | `{q}` | {g['mean'][0]:.3f} ± {g['sem'][0]:.3f} "
                  f"({len(here)}) | {pred} |")


if __name__ == "__main__":
    main()
