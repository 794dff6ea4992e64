"""Figures of the scenes beyond the stretch to failure: `cycles` (a cyclic test's stress-strain
loops over its virgin curve) and `cycle_run` (the same from run files)."""

from __future__ import annotations

import numpy as np

from ._common import _axes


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
    from ..loading import loading_of

    loading = loading_of(run["protocol"])
    conj = lambda ev: loading.conjugate(ev["stress"][:, 0], ev["eps"])
    ev = run["events"]
    v = None if virgin is None else virgin["events"]
    return cycles(ev["eps"], conj(ev), ev["leg"], None if v is None else v["eps"],
                  None if v is None else conj(v), ax=ax, title=title)
