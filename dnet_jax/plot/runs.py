"""Figures of one network and one run: the network drawn like the paper's Fig. 1, stress-strain
curves with their sacrificial and matrix parts (Fig. 2), cascade-size histograms, snapshots
(strained and in the reference box), every figure of a run (`run_figures`, what ``dnet
stretch`` saves), one sheet of them all (`run_sheet`, what ``dnet plot run.h5 -o x.png``
writes), and a cyclic run's loops over its virgin curve (`cycles`, `cycle_run`).
"""

from __future__ import annotations

import numpy as np

from ..loading import loading_of
from ..network import MATRIX, SACRIFICIAL, Network
from ._common import COLORS, _axes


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


def stress_strain(eps, sigma, ax=None, parts=True, mark_failure=True, label=None, color=None):
    """Stress-strain curve (like the paper's Fig. 2).

    Args:
        eps: strains, shape ``(k,)``.
        sigma: ``Sigma_yy``, shape ``(k,)`` or ``(k, 3)`` (total, sacrificial, matrix).
        parts: with ``(k, 3)`` input, also draw the sacrificial (red dashed) and matrix (blue
            dotted) parts.
        mark_failure: mark the maximum (``eps*``, ``Sigma*``).
        label, color: of the total's curve; ``color`` defaults to black with its parts drawn,
            else to the axes' next colour, so that overlaid curves tell apart.

    Examples:
        >>> import numpy as np
        >>> eps = np.linspace(0.0, 1.0, 11)
        >>> sigma = np.outer(eps * (1 - eps), [1.0, 0.6, 0.4])   # total, sacrificial, matrix

        >>> ax = stress_strain(eps, sigma)            # total, its two parts, the failure point
        >>> ax.get_xlabel().startswith("strain"), len(ax.lines)
        (True, 4)

        Two overlaid totals get two colours (the design notebook's overlay):

        >>> ax = stress_strain(eps, sigma[:, 0], parts=False, label="a")
        >>> ax = stress_strain(eps, 0.5 * sigma[:, 0], ax=ax, parts=False, label="b")
        >>> len({line.get_color() for line in ax.lines if line.get_label() in ("a", "b")})
        2
    """
    ax = _axes(ax)
    eps = np.asarray(eps)
    sigma = np.asarray(sigma)
    total = sigma if sigma.ndim == 1 else sigma[:, 0]
    with_parts = parts and sigma.ndim == 2
    if color is None and with_parts:
        color = "k"
    (line,) = ax.plot(eps, total, color=color, lw=1.5, label=label or "total")
    if with_parts:
        ax.plot(eps, sigma[:, 1], "--", color=COLORS[SACRIFICIAL], lw=1.2, label="sacrificial")
        ax.plot(eps, sigma[:, 2], ":", color=COLORS[MATRIX], lw=1.5, label="matrix")
    if mark_failure and total.size:
        i = int(np.argmax(total))
        ax.plot([eps[i]], [total[i]], "o", mfc="none", mec=line.get_color(),
                color=line.get_color(), ms=8)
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


def fig2(single_s, single_m, double, axes=None, title: str | None = None,
         inset_strain: float | None = 0.6):
    """The paper's Fig. 2 from three runs (`run.Run`, one network each at the same ``M``):
    left, the single sacrificial (red) and single matrix (blue) networks; right, the double
    network (black) with its sacrificial (dashed) and matrix (dotted) parts of ``Sigma_yy``;
    failure points (the stress maxima) circled; inset (the paper's), the double network's
    tangent modulus ``G = dSigma/deps`` and its parts up to ``inset_strain``
    (`analysis.tangent_modulus`; None: no inset). ``axes``: two axes (default: a new 1 x 2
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
        return run.events["eps"], loading_of(run.protocol).reported(run.events["stress"])

    for run, name, kind in ((single_s, "single S", SACRIFICIAL), (single_m, "single M", MATRIX)):
        eps, sig = sigma(run)
        axes[0].plot(eps, sig[:, 0], color=COLORS[kind], lw=1.5, label=name)
        i = int(np.argmax(sig[:, 0]))
        axes[0].plot([eps[i]], [sig[i, 0]], "o", mfc="none", mec=COLORS[kind], ms=8)
    axes[0].set_xlabel(r"strain $\epsilon$")
    axes[0].set_ylabel(r"stress $\Sigma_{yy}$")
    axes[0].legend(frameon=False)
    stress_strain(*sigma(double), ax=axes[1], label="double")
    if inset_strain is not None:
        from ..analysis.observables import tangent_modulus

        eps, sig = sigma(double)
        mid, g = tangent_modulus(eps, sig, double.events["broke"])
        sel = mid <= inset_strain
        inset = axes[1].inset_axes([0.6, 0.07, 0.37, 0.27])
        for col, style in ((0, dict(color="k", lw=1.0)),
                           (1, dict(color=COLORS[SACRIFICIAL], ls="--", lw=1.0)),
                           (2, dict(color=COLORS[MATRIX], ls=":", lw=1.2))):
            inset.plot(mid[sel], g[sel, col], **style)
        inset.set_xlabel(r"$\epsilon$", fontsize=8, labelpad=1)
        inset.set_ylabel(r"$G = d\Sigma/d\epsilon$", fontsize=8, labelpad=1)
        inset.tick_params(labelsize=7)
        inset.set_ylim(bottom=0)
    if title:
        axes[0].set_title(title, loc="left")
    return axes


def snapshot(net: Network, snap: dict, loading, axes=None):
    """A snapshot of a run in two panels: the network in its strained box (its true shape,
    narrow at large strain: a box of 3.8 x 30 at eps = 1.8) and, larger, the same relaxed
    fractional positions drawn in the reference box, where the damage can be read at any
    strain (non-affine motion kept, the affine stretch taken out). ``snap`` is a snapshot of
    `run.Run`: ``eps`` (the strain), ``positions`` (relaxed fractional positions, ``(n, 2)``),
    ``intact`` (``(b,)``); ``loading`` maps the strain to the box (`loading.Loading`). Lengths
    in sacrificial bond lengths. ``axes``: two axes (default: a new figure, titled with the
    strain). Returns ``(strained, reference)`` axes.

    Examples:
        >>> from dnet_jax import toy
        >>> from dnet_jax.loading import loading_of
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded
        >>> strained, reference = snapshot(run.network, run.snapshots["peak"],
        ...                                loading_of(run.protocol))
        >>> reference.get_title()
        'in the reference box'
    """
    box = np.asarray(loading.box(net.box, snap["eps"]))
    own = axes is None
    if own:
        import matplotlib.pyplot as plt
        # the strained panel as wide as its box's aspect allows, at least a sixth of the other
        aspect = abs(np.linalg.det(box)) / max(np.linalg.norm(box[:, 1]), 1e-300) ** 2
        fig, axes = plt.subplots(1, 2, figsize=(9, 6), gridspec_kw={
            "width_ratios": [float(np.clip(aspect, 1 / 6, 1)), 1]})
    strained, reference = axes
    damaged = net.with_intact(snap["intact"])
    network(damaged, snap["positions"], box, ax=strained)
    network(damaged, snap["positions"], net.box, ax=reference)
    strained.set_title("strained box")
    reference.set_title("in the reference box")
    if own:
        reference.figure.suptitle(f"eps = {snap['eps']:.3f}")
    return strained, reference


def _cascades(events) -> np.ndarray:
    """Bonds broken in each event that broke any (a run's ``events`` arrays)."""
    return events["n_broken"][events["broke"].astype(bool)].sum(axis=1)


def run_figures(run, title: str | None = None) -> dict:
    """Every figure of one run (`run.Run`), each on its own new figure: ``"stress_strain"``
    (the curve with its parts and failure point), one per snapshot (``"peak"``, ``"end"``,
    requested strains: `snapshot`'s two panels) and ``"cascades"`` (bonds broken per event).
    Returns name -> axes, in that order (what ``dnet stretch`` saves as ``run_<name>.png``).

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded
        >>> sorted(run_figures(run))
        ['cascades', 'end', 'peak', 'stress_strain']
    """
    ev = run.events
    loading = loading_of(run.protocol)
    out = {"stress_strain": stress_strain(ev["eps"], loading.reported(ev["stress"]))}
    if title:
        out["stress_strain"].set_title(title)
    for name, snap in run.snapshots.items():
        _, out[name] = snapshot(run.network, snap, loading)
        out[name].figure.suptitle(f"{name}: eps = {snap['eps']:.3f}")
    out["cascades"] = cascade_sizes(_cascades(ev))
    return out


def run_sheet(run, title: str | None = None):
    """One figure of a whole run (what ``dnet plot run.h5 -o run.png`` writes): the
    stress-strain curve and the cascade sizes on top, each snapshot below, drawn in the
    reference box (`snapshot`'s larger panel). Returns the figure.

    Examples:
        >>> from dnet_jax import toy
        >>> fig = run_sheet(toy.ring_run())
        >>> len(fig.axes)                  # curve, cascades, peak and end
        4
    """
    import matplotlib.pyplot as plt

    ev = run.events
    loading = loading_of(run.protocol)
    # in the order of the stretch: the requested strains, the peak, the end
    names = sorted(run.snapshots, key=lambda n: float(run.snapshots[n]["eps"]) + (n == "end"))
    cols = max(2, len(names))
    fig = plt.figure(figsize=(4.5 * cols, 9), layout="constrained")
    grid = fig.add_gridspec(2, 2 * cols)
    half = cols  # the top row's two panels share the width
    curve = stress_strain(ev["eps"], loading.reported(ev["stress"]),
                          ax=fig.add_subplot(grid[0, :half]))
    cascade_sizes(_cascades(ev), ax=fig.add_subplot(grid[0, half:]))
    for i, name in enumerate(names):
        snap = run.snapshots[name]
        ax = fig.add_subplot(grid[1, 2 * i:2 * i + 2])
        network(run.network.with_intact(snap["intact"]), snap["positions"], run.network.box,
                ax=ax)
        ax.set_title(f"{name}: eps = {snap['eps']:.3f} (reference box)")
    if title:
        curve.set_title(title)
    return fig


CONJUGATE_LABEL = "(Sigma_yy - Sigma_xx) / (1 + eps)  (mu_s / length)"


def cycles(eps, sigma, legs, virgin_eps=None, virgin_sigma=None, ax=None, title=None,
           ylabel=CONJUGATE_LABEL):
    """A cyclic test's stress against strain, one colour per cycle (loading solid, unloading
    dashed), over the virgin curve (grey) where given; the zero-stress line drawn.

    Args:
        eps, sigma: strain and stress after each event, ``(k,)``: the work-conjugate stress
            (`Loading.conjugate`, the default label), whose loops close at zero and enclose
            the dissipated work.
        legs: each event's leg (``2c`` loads cycle ``c``, ``2c + 1`` unloads it), ``(k,)``.
        virgin_eps, virgin_sigma: the monotonic stretch of the same network.

    Examples:
        >>> import numpy as np
        >>> e = np.array([0.1, 0.2, 0.1, 0.0]); s = np.array([1.0, 2.0, 0.8, 0.0])
        >>> ax = cycles(e, s, np.array([0, 0, 1, 1]), virgin_eps=e[:2], virgin_sigma=s[:2])
        >>> len(ax.lines), ax.get_xlabel()
        (4, 'strain eps')
    """
    import matplotlib.pyplot as plt

    ax = _axes(ax)
    if virgin_eps is not None:
        ax.plot(virgin_eps, virgin_sigma, color="0.6", lw=2.5, label="virgin", zorder=0)
    legs = np.asarray(legs)
    palette = plt.get_cmap("viridis")
    n = int(legs.max()) // 2 + 1 if legs.size else 0
    for c in range(n):
        color = palette(c / max(n - 1, 1))
        for leg, style in ((2 * c, "-"), (2 * c + 1, "--")):
            rows = np.flatnonzero(legs == leg)
            if rows.size:
                start = rows[:1] - 1 if rows[0] > 0 else rows[:0]
                idx = np.concatenate([start, rows])
                e = np.concatenate([[0.0] if rows[0] == 0 else [], np.asarray(eps)[idx]])
                s = np.concatenate([[0.0] if rows[0] == 0 else [], np.asarray(sigma)[idx]])
                ax.plot(e, s, style, color=color, lw=1.2,
                        label=f"cycle {c + 1}" if style == "-" else None)
    ax.axhline(0.0, color="0.85", lw=0.8, zorder=-1)
    ax.set_xlabel("strain eps")
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.legend(frameon=False, fontsize=8)
    return ax


def cycle_run(run: dict, virgin: dict | None = None, ax=None, title=None):
    """:func:`cycles` of a cyclic run file read by `records.runfile.read_run` (and its virgin
    run), in the work-conjugate stress of its loading."""
    loading = loading_of(run["protocol"])
    conj = lambda ev: loading.conjugate(ev["stress"][:, 0], ev["eps"])
    ev = run["events"]
    v = None if virgin is None else virgin["events"]
    return cycles(ev["eps"], conj(ev), ev["leg"], None if v is None else v["eps"],
                  None if v is None else conj(v), ax=ax, title=title)
