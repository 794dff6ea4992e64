"""Figures of sweep tables and of many runs: the paper's Fig. 4 (failure against M, mu_m,
lam_m with the single networks as references), the finite-size study against ``1 / L``,
cascade-size distributions, rigid-cluster shares and damage curves ``f(eps)``.
"""

from __future__ import annotations

import numpy as np

from ._common import _axes


LABELS = {"eps_star": r"$\epsilon^*$", "sigma_star": r"$\Sigma^*$ ($\mu_s$)", "f": "$f$",
          "G": r"$G$ ($\mu_s$)", "M": "$M$", "mu_m": r"$\mu_m$", "lam_m": r"$\lambda_m$",
          "z_m": "$z_m$", "n_matrix": "$N_M$", "G_S/G_D": "$G_S / G_D$",
          "inv_L": r"$1 / L = N_M^{-1/2}$", "rigidity_lost_eps": r"$\epsilon$ (S rigidity lost)",
          "eps_ratio": r"$\epsilon^*_D / \epsilon^*_M$",
          "eps_ratio_own": r"$\epsilon^*_D / \epsilon^*_M$ (its own matrix)",
          "max_cascade_before_peak": "largest cascade before the peak (bonds)"}


def failure_vs(rows, x: str = "M", y: str = "eps_star", hue: str | None = "lam_m", ax=None,
               references=("single-s", "single-m")):
    """The paper's Fig. 4 from a sweep table: ``y`` (default ``eps_star``; ``sigma_star``,
    ``f``, ...) of the double networks against ``x``, one curve per ``hue`` value, with error
    bars (standard error over seeds, `analysis.seed_means`), and the single networks of
    ``references`` in the table with their standard-error band: dashed (single S) and dotted
    (single M) curves against ``x`` where the table has them at several ``x`` (the single
    sacrificial network of each ``M`` is another network), horizontal lines with a square at
    the one ``x`` where the table has them at one (a single matrix network's failure stress
    grows with ``M`` in units of ``mu_s``: shorter bonds); one per ``hue`` value where they
    have several (the single matrix network of each ``lam_m``).

    Examples:
        >>> rows = [{"network": "double", "M": M, "lam_m": 3.0, "seed": s, "status": "done",
        ...          "eps_star": e, "sigma_star": 2 * e, "G_S / G": 0.5}
        ...         for M, s, e in [(2, 0, 1.0), (2, 1, 1.2), (3, 0, 1.5), (3, 1, 1.7)]]

        >>> ax = failure_vs(rows, x="M", y="eps_star")   # one curve per lam_m, seed means
        >>> len(ax.lines) >= 1, ax.get_xlabel()
        (True, '$M$')
    """
    from ..analysis.stats import UNUSED_PARAMETERS, seed_means

    ax = _axes(ax)
    fmt = lambda v: f"{v:g}" if isinstance(v, (int, float)) else str(v)  # noqa: E731
    colors = {}  # hue value -> colour of its double-network curve
    for g in seed_means(rows, x, y, hue):
        v = g["hue"]
        label = None if v is None else f"{LABELS.get(hue, hue)} = {fmt(v)}"
        bars = ax.errorbar(g["x"], g["mean"], yerr=np.nan_to_num(g["sem"]), marker="o",
                           capsize=3, label=label)
        colors[v] = bars.lines[0].get_color()
    for k, name in enumerate(references):
        groups = seed_means(rows, x, y, hue, network=name)
        for j, g in enumerate(groups):
            label = f"single {name[-1].upper()}"
            color = f"C{7 + 2 * (k % 2)}"  # grey (single S), cyan (single M)
            if len(groups) > 1:  # one per hue value, in that value's colour
                label += f" ({LABELS.get(hue, hue)} = {fmt(g['hue'])})"
                color = colors.get(g["hue"], color)
            m, s = g["mean"], np.nan_to_num(g["sem"])
            style = {"ls": ("--", ":")[k % 2], "color": color, "label": label}
            if len(m) > 1:
                line, = ax.plot(g["x"], m, **style)
                ax.fill_between(g["x"], m - s, m + s, color=line.get_color(), alpha=0.15)
            else:  # measured at one x: a line through it, and a marker where it was measured
                line = ax.axhline(float(m[0]), **style)
                ax.axhspan(float(m[0] - s[0]), float(m[0] + s[0]), color=line.get_color(),
                           alpha=0.15)
                if x not in UNUSED_PARAMETERS.get(name, ()):  # (mu_m of a single S: no x)
                    ax.plot(g["x"], m, marker="s", ls="none", color=line.get_color())
    ax.set_xlabel(LABELS.get(x, x))
    ax.set_ylabel(LABELS.get(y, y))
    if ax.get_legend_handles_labels()[0]:
        ax.legend()
    return ax


_NETWORK_KEYS = ("network", "n_matrix", "M", "mu_s", "lam_s", "mu_m", "lam_m", "z_m", "phi_m",
                 "seed")
"""The columns that name a network (`sweep.AXES` and the seed)."""


def failure_panels(rows, x: str = "M", hue: str | None = "lam_m", axes=None):
    """The paper's Fig. 4 columns from a sweep table: failure strain ``eps*``, failure stress
    ``Sigma*`` and the sacrificial share of the modulus ``G_S / G_D`` (double networks; the
    table's ``G_S / G``) against ``x``, one curve per ``hue`` value (:func:`failure_vs`); the
    share is one curve where ``hue`` is a threshold (the modulus does not depend on it).
    ``axes``: three axes (default: a new 1 x 3 figure). Returns the axes.

    Examples:
        >>> rows = [{"network": "double", "M": M, "lam_m": 3.0, "seed": s, "status": "done",
        ...          "eps_star": e, "sigma_star": 2 * e, "G_S / G": 0.5}
        ...         for M, s, e in [(2, 0, 1.0), (2, 1, 1.2), (3, 0, 1.5), (3, 1, 1.7)]]

        >>> axes = failure_panels(rows)                  # eps*, Sigma*, G_S / G_D against M
        >>> len(axes)
        3

        Against mu_m, with a second threshold swept at mu_m = 0.2 only: the share panel has a
        point at every mu_m (each network once, whatever its threshold).

        >>> rows = [{"network": "double", "M": 3.5, "mu_m": mu, "lam_m": lam, "seed": 0,
        ...          "status": "done", "eps_star": 1.0, "sigma_star": 1.0, "G": 1.0, "G_S": g}
        ...         for mu, lam, g in [(0.1, 3.0, 0.8), (0.2, 3.0, 0.7), (0.2, 1.0, 0.7),
        ...                            (0.5, 3.0, 0.5)]]
        >>> axes = failure_panels(rows, x="mu_m")
        >>> [float(x) for x in axes[2].containers[0].lines[0].get_xdata()]
        [0.1, 0.2, 0.5]
    """
    from ..analysis.stats import with_modulus_share

    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    share = [r for r in with_modulus_share(rows) if r["G_S/G_D"] is not None]
    threshold = hue in ("lam_s", "lam_m")  # the modulus does not depend on it: one curve,
    if threshold:  # one row per network (x, seed and the rest but the threshold): the
        seen, unique = set(), []  # thresholds' rows of a network have the same modulus
        for r in share:
            key = tuple(sorted((k, str(v)) for k, v in r.items()
                               if k in _NETWORK_KEYS and k != hue))
            if key not in seen:
                seen.add(key)
                unique.append(r)
        share = unique
    failure_vs(rows, x=x, y="eps_star", hue=hue, ax=axes[0])
    failure_vs(rows, x=x, y="sigma_star", hue=hue, ax=axes[1])
    failure_vs(share, x=x, y="G_S/G_D", hue=None if threshold else hue, ax=axes[2],
               references=())
    return axes


def finite_size(rows, y: str, fit: dict | None = None, ax=None):
    """``y`` of a finite-size sweep table against ``inv_L = 1 / sqrt(N_M)`` (:func:`failure_vs`:
    the double networks with error bars, the single networks' bands), with the double
    networks' fitted line ``a + b / L`` (`analysis.fit_line`) drawn down to ``1 / L = 0``
    and its extrapolation there marked.

    Examples:
        >>> rows = [{"network": "double", "inv_L": 1 / n, "seed": s, "status": "done",
        ...          "eps_star": 2.0 - 3.0 / n + 0.01 * s} for n in (32, 64) for s in (0, 1)]
        >>> from dnet_jax.analysis.stats import fit_line
        >>> ax = finite_size(rows, "eps_star", fit_line([1 / 32, 1 / 64], [1.8, 1.9]))
        >>> ax.get_xlabel(), bool(ax.get_xlim()[0] <= 0)
        ('$1 / L = N_M^{-1/2}$', True)
    """
    ax = failure_vs(rows, x="inv_L", y=y, hue=None, ax=ax)
    if fit is not None and np.isfinite(fit["a"]):
        x_max = max(float(r["inv_L"]) for r in rows)
        xs = np.array([0.0, x_max])
        ax.plot(xs, fit["a"] + fit["b"] * xs, "k-", lw=0.8, label="fit $a + b / L$")
        ax.errorbar([0.0], [fit["a"]], yerr=[fit["a_err"]], fmt="k*", capsize=3)
        ax.set_xlim(left=-0.02 * x_max)
        ax.legend()
    return ax


def cascade_ccdf(groups: dict, ax=None):
    """Cascade-size distributions as complementary cumulative fractions ``P(size >= s)``
    (bonds broken per event), one curve per ``label -> sizes`` of ``groups``, log-log: a
    knock-on cascade shows as a tail to large sizes.

    Examples:
        >>> import numpy as np
        >>> ax = cascade_ccdf({"a": np.array([1, 1, 2, 5]), "b": np.array([1, 3])})
        >>> len(ax.lines), ax.get_xscale(), ax.get_ylabel()
        (2, 'log', 'P(size >= s)')
    """
    ax = _axes(ax)
    for label, sizes in groups.items():
        s = np.sort(np.asarray(sizes))
        if s.size:
            ax.step(s, 1.0 - np.arange(s.size) / s.size, where="post", label=label)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("cascade size s (bonds)")
    ax.set_ylabel("P(size >= s)")
    if groups:
        ax.legend()
    return ax


def rigid_fraction(groups: dict, ax=None, ylabel="largest rigid cluster (share of S bonds)"):
    """One curve per ``label -> (x, mean, sem)`` of ``groups`` (arrays of one length): the
    share of the sacrificial bonds in the largest rigid cluster against the strain (or its
    fraction of ``eps*``), with error bars, as `scripts/rigidity.py` draws it.

    Examples:
        >>> import numpy as np
        >>> ax = rigid_fraction({"48^2": (np.array([0.0, 0.5, 1.0]), np.array([1.0, 0.7, 0.1]),
        ...                               np.array([0.0, 0.05, 0.01]))})
        >>> len(ax.containers), bool(ax.get_ylim()[0] <= 0.0)     # one curve with error bars
        (1, True)
    """
    ax = _axes(ax)
    for label, (x, mean, sem) in groups.items():
        ax.errorbar(x, mean, yerr=sem, marker="o", ms=3, capsize=2, label=label)
    ax.set_ylim(bottom=0.0)
    ax.set_ylabel(ylabel)
    if groups:
        ax.legend()
    return ax


def damage_curves(curves: dict, ax=None):
    """The damage curve ``f(eps)`` (fraction of the sacrificial bonds broken against the
    strain) of several runs, one colour per ``label -> [(eps, f), ...]`` of ``curves`` (each
    run's arrays over its events; several runs share their label's colour), as
    `scripts/damage_history.py --plot` draws it: whether runs of different sizes or rules
    accumulate damage alike.

    Examples:
        >>> import numpy as np
        >>> e = np.linspace(0, 1, 5)
        >>> ax = damage_curves({"48^2": [(e, e / 2), (e, e / 3)], "128^2": [(e, e / 2)]})
        >>> len(ax.lines), ax.get_xlabel()
        (3, 'strain eps')
    """
    ax = _axes(ax)
    for k, (label, runs) in enumerate(curves.items()):
        for j, (eps, f) in enumerate(runs):
            ax.plot(eps, f, color=f"C{k}", lw=1.0, label=label if j == 0 else None)
    ax.set_xlabel("strain eps")
    ax.set_ylabel("f (sacrificial bonds broken)")
    if curves:
        ax.legend()
    return ax
