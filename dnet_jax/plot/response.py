"""Figures of the linear response: propagator maps, profiles and their decay with distance
(the paper's Fig. 3), the sacrificial share of the modulus (Fig. 4e, f) and the
stiffness-versus-toughness fronts of the design study.
"""

from __future__ import annotations

import numpy as np

from ..response.propagator import folded_profile
from ._common import _axes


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
