"""Stiffness-versus-toughness design study with optax, verified by real stretch-to-failure runs.

1. On one network (seed 0, M = 3, N_M = 24^2) the uniform-matrix front is scanned over mu_m; then,
   for
   several bounds on the toughness surrogate A (fractions of the paper's compromise
   M = 3, mu_m = 0.2), Adam maximises the stiffness gain G_D/G_M_alone, once with the uniform
   mu_m only and once with the structural matrix-stiffness field (design.Design).
2. Every designed point and the compromise are then applied to *fresh* networks (other seeds,
   N_M = 32^2) and measured there: G_S/G_D and G_D by linear response, A, and eps*, Sigma* from a
   real
   stretch to failure (preset fast).
3. Prints which designs beat the compromise in both measured stiffness gain and measured
   failure strain; writes JSON and the Pareto-front figure.

    python scripts/design_study.py [--design-n 24] [--n 32] [--bounds 1.0 0.8 0.6]
                                   [--steps 100] [--verify-seeds 1 2 3]
"""

from __future__ import annotations

import argparse
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from _bench import write_json  # noqa: E402
from dnet_jax import design, generate, plot  # noqa: E402
from dnet_jax.design import surrogate  # noqa: E402
from dnet_jax.response.propagator import PropagatorSettings  # noqa: E402
from dnet_jax.scenes.stretch import preset  # noqa: E402
from surrogate_ranking import failure_of  # noqa: E402

COMPROMISE = 0.2  # the paper's hand-picked mu_m at M = 3, lam_m = 3


def network(n, seed):
    return generate.build(generate.NetworkSpec(network="double", n_matrix=n * n, M=3.0,
                                               mu_m=COMPROMISE, lam_m=3.0, seed=seed))[0]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--n", type=int, default=32, help="N_M = n^2 of the verification networks")
    p.add_argument("--design-n", type=int, default=24,
                   help="N_M = n^2 of the design network (the field is structural, so a design "
                        "transfers across sizes and seeds)")
    p.add_argument("--bounds", type=float, nargs="+", default=[1.0, 0.8, 0.6],
                   help="bounds on A as fractions of the compromise's A")
    p.add_argument("--steps", type=int, default=100)
    p.add_argument("--verify-seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--preset", default="fast")
    p.add_argument("-o", "--output", default="out/design_study.json")
    p.add_argument("--figure", default="docs/design_pareto.png")
    args = p.parse_args(argv)
    warnings.simplefilter("ignore", RuntimeWarning)
    objectives = jax.jit(design.objectives)
    st = PropagatorSettings(n_origins=200, half_width=1)

    net = network(args.design_n, 0)
    setup = surrogate.neighbour_setup(net, st)
    scan = []
    for mu_m in np.geomspace(0.03, 2.0, 13):
        ob = objectives(design.Design.uniform(mu_m).apply(net), setup)
        scan.append({"mu_m": float(mu_m), "gain": float(ob.gain), "share": float(ob.share),
                     "amplitude": float(ob.amplitude)})
    a_c = float(objectives(design.Design.uniform(COMPROMISE).apply(net), setup).amplitude)
    print(f"design network N_M = {args.design_n}^2 seed 0: compromise A = {a_c:.4f}")

    designs = {"compromise": design.Design.uniform(COMPROMISE)}
    fronts = {}
    for field in (False, True):
        kind = "field" if field else "uniform"
        t = time.perf_counter()
        rows = design.pareto_front(net, setup, [b * a_c for b in args.bounds],
                                   design.DesignSettings(steps=args.steps, field=field))
        print(f"{kind}: {len(rows)} optimisations, {time.perf_counter() - t:.0f} s")
        for r, frac in zip(rows, sorted(args.bounds, reverse=True)):
            designs[f"{kind} A<={frac:g}A_c"] = r.pop("design")
            print(f"  A_max = {frac:g} A_c: gain {r['gain']:.4f}, share {r['share']:.4f}, "
                  f"A {r['amplitude']:.4f}, "
                  f"{ {k: round(v, 3) for k, v in r.items() if k.startswith(('mu_m', 'w_'))} }")
        fronts[kind] = rows

    # ---- verification on fresh networks
    protocol = preset(args.preset, stop_fraction=0.5)
    measured = {name: [] for name in designs}
    for seed in args.verify_seeds:
        fresh = network(args.n, seed)
        fsetup = surrogate.neighbour_setup(fresh, PropagatorSettings(n_origins=200, half_width=1,
                                                                    seed=seed))
        for name, d in designs.items():
            dn = d.apply(fresh)
            ob = objectives(dn, fsetup)
            fail = failure_of(dn, protocol)
            measured[name].append({"seed": seed, "gain": float(ob.gain),
                                   "share": float(ob.share),
                                   "amplitude": float(ob.amplitude), "G_D": float(ob.G_D),
                                   "G_curve": fail["G"], "eps_star": fail["eps_star"],
                                   "sigma_star": fail["sigma_star"], "f": fail["f"]})
            m = measured[name][-1]
            print(f"seed {seed} {name:>22}: gain {m['gain']:.3f}, share {m['share']:.3f}, "
                  f"A {m['amplitude']:.4f}, "
                  f"G_D {m['G_D']:.3f}, eps* {m['eps_star']:.3f}, Sigma* {m['sigma_star']:.3f}",
                  flush=True)

    def mean_sem(name, key):
        v = np.array([m[key] for m in measured[name]])
        return float(v.mean()), float(v.std(ddof=1) / np.sqrt(len(v)) if len(v) > 1 else 0.0)

    summary = {}
    print(f"\nverified on seeds {args.verify_seeds} (N_M = {args.n}^2, preset {args.preset}); "
          "mean ± standard error; paired differences to the compromise")
    print("| design | mu_m, w_touch, w_l0 | G_D/G_M | G_S/G_D | A | G_D | eps* | Sigma* | d gain "
          "| d eps* |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    base = measured["compromise"]
    for name, d in designs.items():
        row = {k: mean_sem(name, k) for k in ("gain", "share", "amplitude", "G_D", "eps_star",
                                              "sigma_star")}
        dgain = [m["gain"] - b["gain"] for m, b in zip(measured[name], base)]
        deps = [m["eps_star"] - b["eps_star"] for m, b in zip(measured[name], base)]
        row["d_gain"] = (float(np.mean(dgain)), float(np.std(dgain, ddof=1) / np.sqrt(len(dgain))))
        row["d_eps_star"] = (float(np.mean(deps)), float(np.std(deps, ddof=1) / np.sqrt(len(deps))))
        row["beats_compromise"] = bool(name != "compromise" and all(x > 0 for x in dgain)
                                       and all(x > 0 for x in deps))
        row["design"] = d.as_dict()
        summary[name] = row
        dd = d.as_dict()
        print(f"| {name} | {dd['mu_m']:.3f}, {dd['w_touches_sacrificial']:+.2f}, "
              f"{dd['w_rest_length']:+.2f} | "
              + " | ".join(f"{row[k][0]:.3f} ± {row[k][1]:.3f}" for k in
                           ("gain", "share", "amplitude", "G_D", "eps_star", "sigma_star",
                            "d_gain", "d_eps_star")) + " |")
    winners = [k for k, v in summary.items() if v["beats_compromise"]]
    print("designs better than the compromise in both G_D/G_M and eps* on every verification "
          f"seed: {winners or 'none'}")
    write_json(args.output, {"N_M": args.n**2, "compromise_A": a_c, "scan": scan,
                             "fronts": fronts, "measured": measured, "summary": summary,
                             "winners": winners})
    figure(args, scan, fronts, summary)


def figure(args, scan, fronts, summary):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    plot.design_front([s["amplitude"] for s in scan], [s["gain"] for s in scan],
                      ax=axes[0], label="uniform mu_m (scan)", style="-")
    for kind, marker in (("uniform", "s"), ("field", "o")):
        plot.design_front([r["amplitude"] for r in fronts[kind]],
                          [r["gain"] for r in fronts[kind]], ax=axes[0],
                          label=f"optax, {kind}", style=marker)
    c = summary["compromise"]
    axes[0].set_title(f"design network (seed 0, N_M = {args.design_n}^2)")
    ax = axes[1]
    for name, row in summary.items():
        kind = "compromise" if name == "compromise" else name.split()[0]
        style = {"compromise": ("*", "k", 14), "uniform": ("s", "tab:orange", 7),
                 "field": ("o", "tab:green", 7)}[kind]
        ax.errorbar(row["gain"][0], row["eps_star"][0], xerr=row["gain"][1],
                    yerr=row["eps_star"][1], marker=style[0], color=style[1], ms=style[2],
                    capsize=2, ls="none")
    ax.plot([], [], "*", color="k", ms=12, label="paper's compromise (mu_m = 0.2)")
    ax.plot([], [], "s", color="tab:orange", label="uniform designs")
    ax.plot([], [], "o", color="tab:green", label="field designs")
    ax.axvline(c["gain"][0], color="0.7", lw=0.8)
    ax.axhline(c["eps_star"][0], color="0.7", lw=0.8)
    ax.set_xlabel(r"measured stiffness gain $G_D / G_M^{alone}$")
    ax.set_ylabel(r"measured failure strain $\epsilon^*$")
    ax.set_title(f"verified on fresh seeds {args.verify_seeds}")
    ax.legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(args.figure, dpi=110)


if __name__ == "__main__":
    main()
