"""The double network's failure extrapolated to the paper's N_M = 320^2, by a rule fixed before
looking at the data: each form (``a + b / L`` and ``a + b ln L``, ``L = sqrt(N_M)``) is fitted
through the seed means of *every* size in a finite-size table (``docs/finite_size.json``,
written by ``scripts/finite_size.py``), and its error is the larger of the fit's formal error
and the jackknife over the fits that leave one size out each (`analysis.extrapolate`). Prints
a Markdown table (value at 320^2 ± error, the range of the leave-one-size-out values, the
reduced chi-square of the fit through all sizes) and, per quantity, which size moves the
answer most when left out.

    python scripts/fit_forms.py docs/finite_size.json [-o docs/finite_size_fits.json]
"""

from __future__ import annotations

import argparse
import json
import math

QUANTITIES = ("eps_star", "sigma_star", "f")
FORMS = {"a + b / L": lambda n: 1 / math.sqrt(n), "a + b ln L": lambda n: 0.5 * math.log(n)}
AT = 320.0**2


def fits(rows: list[dict]) -> list[dict]:
    """One dict per form and quantity: the sizes, `analysis.extrapolate` at 320^2, chi2/dof."""
    from dnet_jax.analysis.stats import extrapolate, seed_means

    double = [r for r in rows if r["network"] == "double"]
    out = []
    for form, x_of in FORMS.items():
        sel = [{**r, "x": x_of(r["n_matrix"])} for r in double]
        for q in QUANTITIES:
            g = seed_means(sel, "x", q, network="double")[0]
            sizes = sorted({r["n_matrix"] for r in sel})
            fit = extrapolate(g["x"], g["mean"], g["sem"], at=[x_of(AT)])
            at = fit["at"][0]
            # each left-out point's size: the one whose x is nearest (x is 1/L or ln L of it)
            nearest = [min(sizes, key=lambda n: abs(x_of(n) - x)) for x in g["x"]]
            loo = dict(sorted(zip(nearest, at["loo"])))
            out.append({"form": form, "quantity": q, "sizes": sizes, "value": at["value"],
                        "formal": at["formal"], "jackknife": at["jackknife"],
                        "error": at["error"], "loo": loo, "chi2_dof": fit["chi2_dof"]})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("table", help="finite_size.json")
    ap.add_argument("-o", "--output", default=None, help="also write the fits as JSON")
    args = ap.parse_args()
    with open(args.table) as fh:
        rows = json.load(fh)["rows"]
    side = lambda n: f"{round(math.sqrt(n))}^2"  # noqa: E731
    table = fits(rows)
    print("| form (all sizes) | quantity | at 320^2 | formal error | jackknife | "
          "leave-one-size-out range | chi2/dof |")
    print("|---|---|---|---|---|---|---|")
    for f in table:
        lo, hi = min(f["loo"].values()), max(f["loo"].values())
        print(f"| `{f['form']}`, {side(f['sizes'][0])} to {side(f['sizes'][-1])} | "
              f"`{f['quantity']}` | {f['value']:.3f} ± {f['error']:.3f} | {f['formal']:.3f} | "
              f"{f['jackknife']:.3f} | {lo:.3f} to {hi:.3f} | {f['chi2_dof']:.2f} |")
    print("\nleft out: the value at 320^2 without that size")
    for f in table:
        cells = ", ".join(f"{side(n)}: {v:.3f}" for n, v in f["loo"].items())
        print(f"- `{f['form']}`, `{f['quantity']}`: {cells}")
    if args.output:
        with open(args.output, "w") as fh:
            json.dump({"rule": "every size; error max(formal, jackknife over leave-one-size-"
                       "out fits)", "fits": [{**f, "loo": {str(k): v for k, v in
                                                           f["loo"].items()}} for f in table]},
                      fh, indent=1)


if __name__ == "__main__":
    main()
