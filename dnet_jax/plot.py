"""All plotting lives here. Every function takes ``ax=None`` and returns the axes.

matplotlib is imported lazily, so the numerical core runs without it.
"""

from __future__ import annotations

import numpy as np

from .network import MATRIX, SACRIFICIAL, Network

COLORS = {SACRIFICIAL: "tab:red", MATRIX: "tab:blue"}


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt
        _, ax = plt.subplots(figsize=(6, 6))
    return ax


def network(net: Network, positions=None, box=None, ax=None, show_broken=False, lw=None):
    """Draw the intact bonds, sacrificial red and matrix blue (like the paper's Fig. 1).

    Args:
        net: the network.
        positions: fractional positions, shape ``(n, 2)`` (default: ``net.positions``).
        box: box to draw in, shape ``(2, 2)`` (default: ``net.box``, zero strain).
        show_broken: also draw broken bonds, light grey.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> ax = network(net)                         # the one sacrificial bond, red
        >>> type(ax).__name__, ax.get_aspect()
        ('Axes', 1.0)
    """
    from matplotlib.collections import LineCollection

    ax = _axes(ax)
    box = np.asarray(net.box if box is None else box)
    s = np.mod(np.asarray(net.positions if positions is None else positions), 1.0)
    bonds = np.asarray(net.bonds)
    d = s[bonds[:, 1]] - s[bonds[:, 0]]
    d -= np.round(d)
    start = s[bonds[:, 0]] @ box.T
    end = start + d @ box.T
    segs = np.stack([start, end], axis=1)
    valid = np.asarray(net.bond_valid)
    intact = np.asarray(net.intact) & valid
    kind = np.asarray(net.kind)
    n = max(int(valid.sum()), 1)
    width = lw if lw is not None else float(np.clip(60.0 / np.sqrt(n), 0.2, 2.0))
    if show_broken:
        ax.add_collection(LineCollection(segs[valid & ~intact], colors="0.85", linewidths=width))
    # Matrix first, sacrificial on top.
    for k in (MATRIX, SACRIFICIAL):
        sel = intact & (kind == k)
        ax.add_collection(LineCollection(segs[sel], colors=COLORS[k],
                                         linewidths=width * (1.5 if k == SACRIFICIAL else 1.0)))
    corners = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]]) @ box.T
    ax.plot(corners[:, 0], corners[:, 1], color="k", lw=0.5)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return ax


def stress_strain(eps, sigma, ax=None, parts=True, mark_failure=True, label=None):
    """Stress-strain curve (like the paper's Fig. 2).

    Args:
        eps: strains, shape ``(k,)``.
        sigma: ``Sigma_yy``, shape ``(k,)`` or ``(k, 3)`` (total, sacrificial, matrix).
        parts: with ``(k, 3)`` input, also draw the sacrificial (red dashed) and matrix (blue
            dotted) parts.
        mark_failure: mark the maximum (``eps*``, ``Sigma*``).

    Examples:
        >>> import numpy as np
        >>> eps = np.linspace(0.0, 1.0, 11)
        >>> sigma = np.outer(eps * (1 - eps), [1.0, 0.6, 0.4])   # total, sacrificial, matrix

        >>> ax = stress_strain(eps, sigma)            # total, its two parts, the failure point
        >>> ax.get_xlabel().startswith("strain"), len(ax.lines)
        (True, 4)
    """
    ax = _axes(ax)
    eps = np.asarray(eps)
    sigma = np.asarray(sigma)
    total = sigma if sigma.ndim == 1 else sigma[:, 0]
    ax.plot(eps, total, color="k", lw=1.5, label=label or "total")
    if parts and sigma.ndim == 2:
        ax.plot(eps, sigma[:, 1], "--", color=COLORS[SACRIFICIAL], lw=1.2, label="sacrificial")
        ax.plot(eps, sigma[:, 2], ":", color=COLORS[MATRIX], lw=1.5, label="matrix")
    if mark_failure and total.size:
        i = int(np.argmax(total))
        ax.plot([eps[i]], [total[i]], "o", mfc="none", mec="k", ms=8)
    ax.set_xlabel(r"strain $\epsilon$")
    ax.set_ylabel(r"stress $\Sigma_{yy}$")
    ax.legend(frameon=False)
    return ax


def cascade_sizes(sizes, ax=None):
    """Histogram of cascade sizes (bonds broken per event), log-binned.

    Examples:
        >>> import numpy as np
        >>> ax = cascade_sizes(np.array([1, 1, 2, 5, 30]))
        >>> ax.get_xscale(), ax.get_xlabel()
        ('log', 'cascade size (bonds)')
    """
    ax = _axes(ax)
    sizes = np.asarray(sizes)
    if sizes.size:
        bins = np.unique(np.round(np.logspace(0, np.log10(max(sizes.max(), 1)) + 0.01, 20)))
        ax.hist(sizes, bins=np.append(bins, bins[-1] + 1), color="0.4")
        ax.set_xscale("log")
        ax.set_yscale("log")
    ax.set_xlabel("cascade size (bonds)")
    ax.set_ylabel("count")
    return ax


def propagator_map(x, values, ax=None, label=r"$\delta\sigma_{sb} / \sigma_{sb}^{0}$"):
    """A propagator map (paper Fig. 3a-d): ``values[y, x]`` on origin-centred unit squares
    with centres ``x`` (the same along y), diverging colours centred on zero; empty squares
    blank.

    Examples:
        >>> import numpy as np
        >>> x = np.arange(-2, 3)
        >>> ax = propagator_map(x, np.outer(np.ones(5), 1.0 / np.maximum(np.abs(x), 1) ** 2))
        >>> type(ax).__name__
        'Axes'
    """
    ax = _axes(ax)
    v = np.asarray(values, float)
    x = np.asarray(x, float)
    lim = np.nanmax(np.abs(v)) if np.isfinite(v).any() else 1.0
    half = 0.5 * (x[1] - x[0]) if x.size > 1 else 0.5
    im = ax.imshow(v, origin="lower", cmap="RdBu_r", vmin=-lim, vmax=lim,
                   extent=(x[0] - half, x[-1] + half, x[0] - half, x[-1] + half))
    ax.figure.colorbar(im, ax=ax, label=label)
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    return ax


def propagator_profile(x, values, sem=None, ax=None, label=None):
    """A propagator profile along x at y = 0 (paper Fig. 3e, f), with standard-error bars.

    Examples:
        >>> import numpy as np
        >>> x = np.arange(-3, 4)
        >>> ax = propagator_profile(x, 1.0 / np.maximum(np.abs(x), 1) ** 2, sem=0.01 * np.ones(7))
        >>> type(ax).__name__
        'Axes'
    """
    ax = _axes(ax)
    ax.errorbar(np.asarray(x), np.asarray(values), yerr=None if sem is None else np.asarray(sem),
                marker="o", ms=4, capsize=2, label=label)
    ax.axhline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("x (sacrificial bond lengths)")
    ax.set_ylabel(r"$\delta\sigma_{sb} / \sigma_{sb}^{0}$ at $y = 0$")
    if label is not None:
        ax.legend(frameon=False)
    return ax


def folded_profile(x, values, sem=None):
    """Mean of a y = 0 profile over ``+x`` and ``-x`` for ``x >= 1``: ``(|x|, value, sem)``.

    Examples:
        >>> import numpy as np
        >>> x = np.arange(-2, 3)
        >>> ax_x, value, sem = folded_profile(x, np.array([0.2, 1.0, 5.0, 1.2, 0.3]))
        >>> ax_x.tolist(), value.round(12).tolist()          # means of +-1 and of +-2
        ([1.0, 2.0], [1.1, 0.25])
    """
    x = np.asarray(x, float)
    v = np.asarray(values, float)
    s = np.zeros_like(v) if sem is None else np.asarray(sem, float)
    pos = x >= 1
    mirror = np.array([int(np.argmin(np.abs(x + xi))) for xi in x[pos]])
    return x[pos], 0.5 * (v[pos] + v[mirror]), 0.5 * np.sqrt(s[pos] ** 2 + s[mirror] ** 2)


def propagator_decay(x, values, sem=None, ax=None, label=None, guide=True):
    """The decay of a propagator profile with distance (log-log), folded over ``+-x``, with the
    Eshelby ``x**-2`` form through the ``|x| = 1`` point as a guide; non-positive points are
    left out of the log axes.

    Examples:
        >>> import numpy as np
        >>> x = np.arange(-6, 7)
        >>> ax = propagator_decay(x, 3.0 / np.maximum(np.abs(x), 1) ** 2)
        >>> ax.get_xscale(), ax.get_yscale()
        ('log', 'log')
    """
    ax = _axes(ax)
    r, v, s = folded_profile(x, values, sem)
    keep = v > 0
    line = ax.errorbar(r[keep], v[keep], yerr=s[keep], marker="o", ms=4, capsize=2, label=label)
    if guide and keep.any():
        ax.plot(r, v[keep][0] * (r / r[keep][0]) ** -2.0, "--", lw=0.8,
                color=line[0].get_color(), alpha=0.6)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("|x| (sacrificial bond lengths)")
    ax.set_ylabel(r"$\delta\sigma_{sb} / \sigma_{sb}^{0}$ at $y = 0$")
    if label is not None:
        ax.legend(frameon=False)
    return ax


def modulus_ratio(param, ratio, sem=None, ax=None, xlabel="M", label=None):
    """``G_S / G_D`` against a parameter (paper Fig. 4e, f), with standard-error bars.

    Examples:
        >>> import numpy as np
        >>> ax = modulus_ratio(np.array([2, 3, 5]), np.array([0.3, 0.4, 0.5]))
        >>> ax.get_xlabel()
        'M'
    """
    ax = _axes(ax)
    ax.errorbar(np.asarray(param), np.asarray(ratio), yerr=None if sem is None else sem,
                marker="o", ms=5, capsize=2, color="k", label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(r"$G_S / G_D$")
    ax.set_ylim(bottom=0)
    if label is not None:
        ax.legend(frameon=False)
    return ax


def design_front(amplitude, stiffness, ax=None, label=None, style="o",
                 ylabel=r"stiffness gain $G_D / G_M^{alone}$"):
    """A stiffness-versus-toughness front: a stiffness objective (default the gain
    ``G_D / G_M_alone``; up: stiffer than the matrix) against the surrogate ``A`` (left: less
    stress propagated, tougher). ``style`` is a matplotlib format string.

    Examples:
        >>> import numpy as np
        >>> ax = design_front(np.array([0.2, 0.3, 0.5]), np.array([1.5, 2.0, 2.8]), label="front")
        >>> len(ax.lines), ax.get_ylabel()
        (1, 'stiffness gain $G_D / G_M^{alone}$')
    """
    ax = _axes(ax)
    a = np.asarray(amplitude)
    order = np.argsort(a) if style == "-" else np.arange(a.size)
    ax.plot(a[order], np.asarray(stiffness)[order], style, label=label)
    ax.set_xlabel("toughness surrogate A (propagator at x = ±1; lower is tougher)")
    ax.set_ylabel(ylabel)
    if label is not None:
        ax.legend(frameon=False)
    return ax


LABELS = {"eps_star": r"$\epsilon^*$", "sigma_star": r"$\Sigma^*$ ($\mu_s$)", "f": "$f$",
          "G": r"$G$ ($\mu_s$)", "M": "$M$", "mu_m": r"$\mu_m$", "lam_m": r"$\lambda_m$",
          "z_m": "$z_m$", "n_matrix": "$N_M$", "G_S/G_D": "$G_S / G_D$",
          "inv_L": r"$1 / L = N_M^{-1/2}$", "rigidity_lost_eps": r"$\epsilon$ (S rigidity lost)",
          "eps_ratio": r"$\epsilon^*_D / \epsilon^*_M$",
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
    from .analysis import UNUSED_PARAMETERS, seed_means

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
    """
    from .analysis import with_modulus_share

    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(1, 3, figsize=(13, 3.8), constrained_layout=True)
    share = [r for r in with_modulus_share(rows) if r["G_S/G_D"] is not None]
    threshold = hue in ("lam_s", "lam_m")  # the modulus does not depend on it: one curve,
    if threshold and share:  # from the first threshold's rows (the rest: the same networks)
        first = min(r[hue] for r in share)
        share = [r for r in share if r[hue] == first]
    failure_vs(rows, x=x, y="eps_star", hue=hue, ax=axes[0])
    failure_vs(rows, x=x, y="sigma_star", hue=hue, ax=axes[1])
    failure_vs(share, x=x, y="G_S/G_D", hue=None if threshold else hue, ax=axes[2],
               references=())
    return axes


def fig2(single_s, single_m, double, axes=None, title: str | None = None):
    """The paper's Fig. 2 from three runs (`run.Run`, one network each at the same ``M``):
    left, the single sacrificial (red) and single matrix (blue) networks; right, the double
    network (black) with its sacrificial (dashed) and matrix (dotted) parts of ``Sigma_yy``;
    failure points (the stress maxima) circled. ``axes``: two axes (default: a new 1 x 2
    figure). Returns the axes.

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded
        >>> axes = fig2(run, run, run)     # (the same run three times, for the layout)
        >>> len(axes)
        2
    """
    if axes is None:
        import matplotlib.pyplot as plt
        _, axes = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)

    def sigma(run):
        return run.events["eps"], run.events["stress"][:, :, 1, 1]

    for run, name, kind in ((single_s, "single S", SACRIFICIAL), (single_m, "single M", MATRIX)):
        eps, sig = sigma(run)
        axes[0].plot(eps, sig[:, 0], color=COLORS[kind], lw=1.5, label=name)
        i = int(np.argmax(sig[:, 0]))
        axes[0].plot([eps[i]], [sig[i, 0]], "o", mfc="none", mec=COLORS[kind], ms=8)
    axes[0].set_xlabel(r"strain $\epsilon$")
    axes[0].set_ylabel(r"stress $\Sigma_{yy}$")
    axes[0].legend(frameon=False)
    stress_strain(*sigma(double), ax=axes[1], label="double")
    if title:
        axes[0].set_title(title, loc="left")
    return axes


def run_figures(run, title: str | None = None) -> dict:
    """Every figure of one run (`run.Run`), each on its own new axes: ``"stress_strain"`` (the
    curve with its parts and failure point), one per snapshot (``"peak"``, ``"end"``, requested
    strains: the intact network in its strained box) and ``"cascades"`` (bonds broken per
    event). Returns name -> axes, in that order (what ``dnet plot run.h5`` saves).

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded
        >>> sorted(run_figures(run))
        ['cascades', 'end', 'peak', 'stress_strain']
    """
    from .energy import strained_box

    ev = run.events
    out = {"stress_strain": stress_strain(ev["eps"], ev["stress"][:, :, 1, 1])}
    if title:
        out["stress_strain"].set_title(title)
    net = run.network
    for name, snap in run.snapshots.items():
        ax = network(net.with_intact(snap["intact"]), snap["positions"],
                     strained_box(net.box, snap["eps"]))
        ax.set_title(f"{name}: eps = {snap['eps']:.3f}")
        out[name] = ax
    out["cascades"] = cascade_sizes(ev["n_broken"][ev["broke"].astype(bool)].sum(axis=1))
    return out


def finite_size(rows, y: str, fit: dict | None = None, ax=None):
    """``y`` of a finite-size sweep table against ``inv_L = 1 / sqrt(N_M)`` (:func:`failure_vs`:
    the double networks with error bars, the single networks' bands), with the double
    networks' fitted line ``a + b / L`` (`analysis.fit_line`) drawn down to ``1 / L = 0``
    and its extrapolation there marked.

    Examples:
        >>> rows = [{"network": "double", "inv_L": 1 / n, "seed": s, "status": "done",
        ...          "eps_star": 2.0 - 3.0 / n + 0.01 * s} for n in (32, 64) for s in (0, 1)]
        >>> from dnet_jax.analysis import fit_line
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
