"""Failure observables of a stretch run (``docs/model.md``), from its list of events.

* ``G``: the initial slope of ``Sigma_yy(eps)``: a least-squares fit ``G eps + b eps**2`` over
  the elastic events before the first break with ``eps <= g_strain`` (so that it does not
  depend on the strain step; a line through the origin when there are fewer than 3 points).
* ``eps_star``, ``sigma_star``: strain and value of the maximum of ``Sigma_yy(eps)``; the
  ``_crossing`` pair takes the states at the located crossings into that maximum.
* ``eps_drop10``: first strain after the peak where the stress is below 10 % of ``sigma_star``.
* ``f``: fraction of the sacrificial bonds broken at ``eps_star``.
* cascades: every event with a break, its strain, size by kind and stress drop.
"""

from __future__ import annotations

import numpy as np

from ..loading import UNIAXIAL, Loading, loading_of
from ..network import MATRIX, SACRIFICIAL, intact_counts  # noqa: F401 (re-exported)
# the sweep-table statistics, re-exported (analysis.seed_means, analysis.fit_line, ...)
from .stats import (UNUSED_PARAMETERS, curve_error, extrapolate, fit_line, seed_means,  # noqa: F401
                    select, standard_error, with_modulus_share)


def curves(events, loading: Loading = UNIAXIAL) -> dict:
    """Host arrays over events: ``eps``, ``sigma`` (total, sacrificial, matrix stress that the
    ``loading`` reports: ``Sigma_yy`` of the uniaxial stretch),
    ``n_intact`` ``(k, 2)``, ``n_broken`` ``(k, 2)``, ``broke``, ``sigma_before``.

    Examples:
        >>> from types import SimpleNamespace
        >>> import numpy as np
        >>> ev = [SimpleNamespace(eps=e, stress=np.full((3, 2, 2), s), n_intact=np.array([3, 0]),
        ...                       n_broken=np.array([0, 0]), broke=False, sigma_before=np.zeros(3))
        ...       for e, s in [(0.1, 1.0), (0.2, 2.0)]]
        >>> c = curves(ev)
        >>> c["eps"].tolist(), c["sigma"].shape
        ([0.1, 0.2], (2, 3))
    """
    return {
        "eps": np.array([float(e.eps) for e in events]),
        "sigma": np.array([loading.reported(np.asarray(e.stress)) for e in events]).reshape(-1, 3),
        "sigma_before": np.array([np.asarray(e.sigma_before) for e in events]).reshape(-1, 3),
        "n_intact": np.array([np.asarray(e.n_intact) for e in events]).reshape(-1, 2),
        "n_broken": np.array([np.asarray(e.n_broken) for e in events]).reshape(-1, 2),
        "broke": np.array([bool(e.broke) for e in events]),
    }


def tangent_modulus(eps, sigma, broke, min_step: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The tangent modulus ``G = dSigma/deps`` along a stretch (the inset of the paper's
    Fig. 2b), from its recorded equilibria: the slope between consecutive events with no
    break at the later one (a break's stress drop is not a modulus), at their mean strain.
    Pairs closer than ``min_step`` in strain are skipped (default: half the median step; a
    located crossing can sit 1e-8 from the grid point before it, where the force tolerance's
    stress error over the step is no modulus). ``eps``, ``broke``: shape ``(k,)``, one entry
    per event (strain; whether bonds broke in it); ``sigma``: shape ``(k,)`` or ``(k, parts)``
    (stress in units of ``mu_s``; one column per part). Returns ``(eps_mid, G)``, shapes
    ``(j,)`` and ``(j,)`` or ``(j, parts)``, ``G`` in units of ``mu_s`` per unit strain.

    Examples:
        >>> import numpy as np
        >>> eps = np.array([0.0, 0.1, 0.2, 0.2, 0.3])
        >>> sigma = np.array([0.0, 0.1, 0.2, 0.15, 0.25])       # slope 1; a drop at 0.2
        >>> broke = np.array([False, False, False, True, False])
        >>> mid, g = tangent_modulus(eps, sigma, broke)
        >>> np.round(mid, 3).tolist(), np.round(g, 6).tolist()
        ([0.05, 0.15, 0.25], [1.0, 1.0, 1.0])
    """
    eps, sigma, broke = np.asarray(eps, float), np.asarray(sigma, float), np.asarray(broke, bool)
    if not (eps.shape[0] == sigma.shape[0] == broke.shape[0]):
        raise ValueError(f"eps, sigma and broke must have one entry per event, got "
                         f"{eps.shape[0]}, {sigma.shape[0]}, {broke.shape[0]}")
    de = np.diff(eps)
    if min_step is None:
        min_step = 0.5 * float(np.median(de[de > 0])) if np.any(de > 0) else 0.0
    keep = (~broke[1:]) & (de > 0) & (de >= min_step)
    ds = np.diff(sigma, axis=0)
    g = ds[keep] / (de[keep][:, None] if sigma.ndim == 2 else de[keep])
    return 0.5 * (eps[1:] + eps[:-1])[keep], g


def failure(run, n_intact0=None, g_strain: float = 0.01, loading: Loading | None = None
            ) -> dict:
    """Failure observables of a run.

    Args:
        run: a `run.Run`, or the run's `Event` records (or anything with the same fields).
        n_intact0: with events only: the network the run started from, or its intact bonds
            ``(sacrificial, matrix)`` (a `Run` knows them).
        g_strain: largest strain used for the initial slope ``G``.
        loading: whose reported stress (default: a `Run`'s own, from its protocol; the
            uniaxial stretch's ``Sigma_yy`` for events).

    Returns a dict: ``G`` (initial slope of ``Sigma_yy``, a fit ``G eps + b eps^2`` over the
    elastic events up to ``g_strain``) and ``G_S``, ``G_M`` (the same fit of its sacrificial
    and matrix parts; ``G = G_S + G_M``), ``eps_star``, ``sigma_star`` (the stress maximum:
    failure; NaN for a network that carries no load), ``eps_drop10`` (first strain past the
    peak with the stress below 10 % of it), ``first_break_strain``, ``f`` (fraction of
    sacrificial bonds broken at the peak), ``broken_at_end``, and the cascades (count, sizes,
    strains, stress drops); ``eps_star_crossing``, ``sigma_star_crossing``, ``f_crossing``:
    the maximum over the recorded equilibria and the states just before each break
    (``sigma_before``), and ``f`` there (before that event's breaks if it is one). With
    ``locate = "every"`` those are equilibria at the located crossings, so this failure point
    does not depend on which other equilibria a minimiser records (``sigma_star`` can differ
    by ``G d_eps``); with ``"multiple"`` their bond is past threshold and it overestimates.

    Examples:
        >>> from types import SimpleNamespace
        >>> import numpy as np
        >>> def ev(eps, sigma, broke, n_intact):
        ...     return SimpleNamespace(eps=eps, stress=np.full((3, 2, 2), sigma), broke=broke,
        ...                            n_intact=np.array(n_intact), n_broken=np.array([0, 0]),
        ...                            sigma_before=np.full(3, sigma), converged=True)
        >>> events = [ev(0.005, 0.005, False, [10, 20]), ev(0.01, 0.01, False, [10, 20]),
        ...           ev(0.5, 0.4, True, [6, 20]), ev(0.6, 0.0, True, [0, 0])]
        >>> out = failure(events, n_intact0=(10, 20))
        >>> out["eps_star"], out["sigma_star"], out["f"], round(out["G"], 9)
        (0.5, 0.4, 0.4, 1.0)
        >>> out["sigma_star_crossing"]       # here each break's state before equals the event's
        0.4
    """
    if loading is None:
        loading = loading_of(getattr(run, "protocol", None))
    if hasattr(run, "event_records"):
        events, n_intact0 = run.event_records(), run.n_intact0
    else:
        events = run
        if n_intact0 is None:
            raise ValueError("failure(events): give n_intact0 (the starting network or its "
                             "intact (sacrificial, matrix) counts), or pass a run.Run")
        if hasattr(n_intact0, "intact"):
            n_intact0 = intact_counts(n_intact0)
    c = curves(events, loading)
    eps, sig = c["eps"], c["sigma"][:, 0]
    if eps.size == 0:
        raise ValueError("no events: nothing to analyse")
    first_break = int(np.argmax(c["broke"])) if c["broke"].any() else eps.size
    elastic = np.arange(eps.size) < first_break
    sel = elastic & (eps <= g_strain) & (eps > 0)
    if not sel.any():
        sel = np.zeros(eps.size, bool)
        sel[np.argmax(eps > 0)] = True
    if sel.sum() >= 3:  # Sigma = G eps + b eps^2: the slope at eps = 0, independent of d_eps
        G, G_S, G_M = np.linalg.lstsq(np.stack([eps[sel], eps[sel] ** 2], axis=1),
                                      c["sigma"][sel], rcond=None)[0][0]
    else:
        G, G_S, G_M = eps[sel] @ c["sigma"][sel] / np.sum(eps[sel] ** 2)
    i = int(np.argmax(sig))
    before = c["broke"] & (c["sigma_before"][:, 0] > sig)   # the state before its breaks
    crossing = np.where(before, c["sigma_before"][:, 0], sig)
    j = int(np.argmax(crossing))
    after = np.flatnonzero((np.arange(eps.size) > i) & (sig < 0.1 * sig[i]))
    n0 = np.asarray(n_intact0, float)
    intact_j = (c["n_intact"][j - 1] if j > 0 else n0) if before[j] else c["n_intact"][j]
    cascades = c["broke"]
    sizes = c["n_broken"][cascades]
    drops = (c["sigma_before"][cascades, 0] - sig[cascades])
    return {
        "G": float(G), "G_S": float(G_S), "G_M": float(G_M),
        # a network that carries no load at any strain (fully broken) has no failure point
        "eps_star": float(eps[i]) if sig[i] > 0 else float("nan"),
        "sigma_star": float(sig[i]) if sig[i] > 0 else float("nan"),
        "eps_star_crossing": float(eps[j]) if crossing[j] > 0 else float("nan"),
        "sigma_star_crossing": float(crossing[j]) if crossing[j] > 0 else float("nan"),
        "f_crossing": float(1.0 - intact_j[0] / n0[0]) if n0[0] > 0 else float("nan"),
        "eps_drop10": float(eps[after[0]]) if after.size else float("nan"),
        "first_break_strain": float(eps[first_break]) if first_break < eps.size else float("nan"),
        "f": float(1.0 - c["n_intact"][i, 0] / n0[0]) if n0[0] > 0 else float("nan"),
        "broken_at_end": (n0 - c["n_intact"][-1]).astype(int).tolist(),
        "n_cascades": int(cascades.sum()),
        "cascade_sizes": sizes.sum(axis=1).astype(int).tolist(),
        "cascade_sizes_by_kind": sizes.astype(int).tolist(),
        "cascade_strains": eps[cascades].tolist(),
        "cascade_stress_drops": drops.tolist(),
    }


def percolates(net, positions=None, kind=None, axis: int = 1) -> bool:
    """Whether the active bonds (of ``kind``, if given) contain a cluster that wraps the periodic
    box along ``axis`` (1 = y): a cycle whose summed minimum-image fractional bond vectors
    have a non-zero winding along that axis.

    Host-side union-find with image offsets, ``O(bonds)``; an analysis, not a hot path.

    Examples:
        A ring of springs that wraps the box along y, and not along x:

        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> ring = make_network([[0.5, 1 / 6], [0.5, 0.5], [0.5, 5 / 6]], 3.0 * np.eye(2),
        ...                     [[0, 1], [1, 2], [2, 0]], l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> percolates(ring), percolates(ring, axis=0)
        (True, False)
        >>> percolates(ring.with_intact(np.array([True, False, True])))   # cut once
        False
    """
    s = np.asarray(net.positions if positions is None else positions)
    bonds = np.asarray(net.bonds)
    sel = np.asarray(net.active)
    if kind is not None:
        sel = sel & (np.asarray(net.kind) == kind)
    parent = np.arange(s.shape[0])
    offset = np.zeros((s.shape[0], 2))  # unwrapped position of a node minus its root's

    def find(i):
        path = []
        while parent[i] != i:
            path.append(i)
            i = parent[i]
        root, acc = i, np.zeros(2)
        for j in reversed(path):  # compress, accumulating offsets from the root downwards
            acc = acc + offset[j]
            offset[j] = acc
            parent[j] = root
        return root

    for i, j in bonds[sel]:
        d = s[j] - s[i]
        d -= np.round(d)
        ri, rj = find(i), find(j)
        # unwrapped: u_j = u_i + d; u_i = u_ri + offset[i]
        if ri == rj:
            winding = offset[i] + d - offset[j]
            if abs(winding[axis]) > 0.5:
                return True
        else:
            parent[rj] = ri
            offset[rj] = offset[i] + d - offset[j]
    return False


def localisation(net, positions, bonds, axis: int = 1) -> float:
    """How localised a set of bonds is along ``axis`` (1 = y, the stretch direction), in [0, 1].

    ``R = |mean_b exp(2 pi i y_b)|`` over the fractional midpoints ``y_b`` of the selected bonds
    (``bonds``: a boolean mask ``(b,)``): near 1 for breaks lying on one line across the
    stretch (a crack), about ``1 / sqrt(n)`` for ``n`` breaks spread uniformly (diffuse damage).
    NaN for an empty selection.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> y = np.array([0.1, 0.3, 0.5, 0.7, 0.9])     # five short bonds along x, one per row
        >>> pos = np.stack([np.r_[np.full(5, 0.4), np.full(5, 0.6)], np.r_[y, y]], 1)
        >>> net = make_network(pos, 10.0 * np.eye(2), [[i, i + 5] for i in range(5)], l0=2.0,
        ...                    mu=1.0, lam=0.5, kind=0)
        >>> round(localisation(net, net.positions, np.array([1, 1, 0, 0, 0], bool)), 6)
        0.809017
        >>> round(localisation(net, net.positions, np.ones(5, bool)), 12)   # spread evenly
        0.0
    """
    s = np.asarray(positions)
    b = np.asarray(net.bonds)[np.asarray(bonds, bool)]
    if b.shape[0] == 0:
        return float("nan")
    d = s[b[:, 1], axis] - s[b[:, 0], axis]
    d -= np.round(d)
    mid = s[b[:, 0], axis] + 0.5 * d
    return float(np.abs(np.mean(np.exp(2j * np.pi * mid))))


def decay_exponent(x, values, sem=None, x_max: float | None = None, min_snr: float = 2.0) -> dict:
    """Power-law decay ``P ~ a |x|**-p`` of a y = 0 propagator profile (Eshelby: ``p = 2``).

    The profile is folded over ``+-x`` (``propagator.folded_profile``); points with ``|x| >= 1``, at
    most ``x_max``, positive and at least ``min_snr`` standard errors from zero enter a
    least-squares fit of ``log P`` against ``log |x|``, weighted by ``P / sem``. Returns
    ``p``, its standard error ``p_err`` (from the weights), ``a`` and the ``|x|`` used.

    Examples:
        >>> import numpy as np
        >>> x = np.arange(-6, 7)
        >>> fit = decay_exponent(x, 3.0 / np.maximum(np.abs(x), 1) ** 2)   # an exact 3 |x|**-2
        >>> round(fit["p"], 9), round(fit["a"], 9), fit["x"]
        (2.0, 3.0, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    """
    from ..response.propagator import folded_profile

    r, v, s = folded_profile(x, values, sem)
    s = np.where(s > 0, s, np.abs(v) * 1e-3 + 1e-300)
    keep = (v > 0) & (v >= min_snr * s)
    if x_max is not None:
        keep &= r <= x_max
    if keep.sum() < 2:
        return {"p": float("nan"), "p_err": float("nan"), "a": float("nan"), "x": r[keep].tolist()}
    lx, ly, w = np.log(r[keep]), np.log(v[keep]), v[keep] / s[keep]
    A = np.stack([np.ones_like(lx), -lx], 1) * w[:, None]
    coef, *_ = np.linalg.lstsq(A, ly * w, rcond=None)
    cov = np.linalg.inv(A.T @ A)
    return {"p": float(coef[1]), "p_err": float(np.sqrt(cov[1, 1])), "a": float(np.exp(coef[0])),
            "x": r[keep].tolist()}
