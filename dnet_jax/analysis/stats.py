"""Statistics of sweep tables: means and standard errors over seeds, selections of rows, the
sacrificial share of the modulus, the largest difference between two stress-strain curves,
and weighted straight-line fits with their extrapolations (the finite-size study's
``a + b / L``). Plain NumPy on the host; `dnet_jax.analysis` re-exports every name, so
``analysis.seed_means`` and ``stats.seed_means`` are one function.
"""

from __future__ import annotations

import numpy as np


def with_modulus_share(rows) -> list[dict]:
    """The rows of a sweep table with a ``"G_S/G_D"`` column: the sacrificial share of the
    initial slope, ``G_S / G`` (the paper's Fig. 4e-f), for the double networks whose ``G``
    is known (``None`` for the others).

    Examples:
        >>> with_modulus_share([{"network": "double", "G": 2.0, "G_S": 1.5}])[0]["G_S/G_D"]
        0.75
    """
    return [{**r, "G_S/G_D": r["G_S"] / r["G"] if r.get("network") == "double" and r.get("G")
             and r.get("G_S") is not None else None} for r in rows]


def standard_error(values, axis: int = 0):
    """Standard error of the mean along ``axis``: the sample standard deviation over
    ``sqrt(n)``; NaN where there is one value (no spread can be estimated from it).

    Examples:
        >>> float(standard_error([1.0, 2.0, 3.0]))
        0.5773502691896258
        >>> bool(np.isnan(standard_error([4.0])))
        True
    """
    v = np.asarray(values, float)
    n = v.shape[axis]
    if n < 2:
        return np.full(np.delete(v.shape, axis), np.nan)[()]
    return v.std(ddof=1, axis=axis) / np.sqrt(n)


def curve_error(ref_eps, ref_sigma, eps, sigma, eps_max: float, scale: float) -> float:
    """Largest difference between two stress-strain curves up to ``eps_max``, over ``scale``
    (for instance the reference's ``sigma_star``): on the strains of the sparser curve, the
    denser one interpolated linearly between its events (a run that jumps over elastic
    stretches records few points there; interpolating *it* would measure the interpolation,
    not the run). NaN where the sparser curve has no point at or below ``eps_max``.

    Examples:
        >>> e = np.linspace(0, 1, 11)
        >>> round(curve_error(e, 2 * e, e[::5], 2 * e[::5] + 0.1, eps_max=1.0, scale=2.0), 12)
        0.05
    """
    curves = sorted([(np.asarray(ref_eps), np.asarray(ref_sigma)),
                     (np.asarray(eps), np.asarray(sigma))], key=lambda c: c[0].size)
    (a_eps, a_sig), (b_eps, b_sig) = curves
    sel = a_eps <= eps_max
    if not sel.any():
        return float("nan")
    return float(np.max(np.abs(np.interp(a_eps[sel], b_eps, b_sig) - a_sig[sel])) / scale)


#: Generation parameters that a network kind does not use (its rows carry the defaults).
UNUSED_PARAMETERS = {"single-s": ("mu_m", "lam_m", "z_m"), "single-m": ("mu_s", "lam_s"),
                     "double-m": ("mu_s", "lam_s")}


def select(rows, **where) -> list[dict]:
    """The rows of a sweep table at the given parameter values, for instance the ``M`` sweep
    of one ``mu_m`` out of a table that also holds a ``mu_m`` sweep. A parameter that a
    network kind does not use (:data:`UNUSED_PARAMETERS`: ``mu_m`` of a single sacrificial
    network) does not filter its rows, so the single networks stay in as references.
    Numbers compare to 1e-12 relative.

    Examples:
        >>> rows = [{"network": "double", "mu_m": 0.2}, {"network": "double", "mu_m": 0.5},
        ...         {"network": "single-s", "mu_m": 0.2}]
        >>> [r["mu_m"] for r in select(rows, mu_m=0.5)]
        [0.5, 0.2]
    """
    def same(a, b):
        if isinstance(a, (int, float)) and isinstance(b, (int, float)):
            return abs(a - b) <= 1e-12 * max(abs(a), abs(b))
        return a == b

    return [r for r in rows
            if all(k in UNUSED_PARAMETERS.get(r.get("network"), ()) or same(r.get(k), v)
                   for k, v in where.items())]


def seed_means(rows, x: str, y: str, hue: str | None = None, network: str | None = "double",
               stalled: bool = False) -> list[dict]:
    """Mean and standard error over seeds of column ``y`` against column ``x`` of a sweep
    table (``sweep.read_table`` or ``analysis.summarise`` rows), one group per value of ``hue``.

    Rows of another ``network`` (``None``: any), rows whose ``status`` is not ``"done"`` and
    rows where ``y`` is missing or not finite are left out; a ``"stalled"`` row (its run
    stopped because the minimiser could not follow the network: no failure point) is left out
    unless ``stalled=True``, and counted in ``"stalled"``. Returns, per group in order of its
    ``hue`` value: ``{"hue", "x", "mean", "sem", "n", "stalled"}`` with arrays over the sorted
    ``x`` values (numbers, or names such as the ``network``); ``sem`` is the sample standard
    deviation over ``sqrt(n)`` (NaN for one seed); ``stalled`` the stalled rows left out.

    Examples:
        >>> rows = [{"M": 2, "seed": s, "eps_star": e, "network": "double", "status": "done"}
        ...         for s, e in enumerate([1.0, 1.2])]
        >>> [(g["x"].tolist(), g["mean"].round(6).tolist(), g["n"].tolist())
        ...  for g in seed_means(rows, "M", "eps_star")]
        [([2], [1.1], [2])]
        >>> rows.append({**rows[0], "seed": 2, "eps_star": 2.5, "status": "stalled"})
        >>> [(g["mean"].round(6).tolist(), g["n"].tolist(), g["stalled"].tolist())
        ...  for g in seed_means(rows, "M", "eps_star")]      # left out, and counted
        [([1.1], [2], [1])]
    """
    ok = ("done", "stalled") if stalled else ("done",)
    mine = [r for r in rows if (network is None or r.get("network") == network)]
    keep = [r for r in mine if r.get("status", "done") in ok
            and r.get(y) is not None and np.isfinite(float(r[y]))]
    left_out = {}
    for r in mine:
        if r.get("status") == "stalled" and not stalled:
            key = (r.get(hue) if hue else None, r[x])
            left_out[key] = left_out.get(key, 0) + 1
    groups = {}
    for h, v in left_out:  # (an x with stalled rows only: n = 0, mean NaN)
        groups.setdefault(h, {}).setdefault(v, [])
    for r in keep:
        h = r.get(hue) if hue else None
        groups.setdefault(h, {}).setdefault(r[x], []).append(float(r[y]))
    out = []
    for h in sorted(groups, key=lambda v: (v is None, v)):
        xs = sorted(groups[h])
        vals = [np.asarray(groups[h][v], float) for v in xs]
        n = np.array([v.size for v in vals])
        sem = np.array([standard_error(v) if v.size else np.nan for v in vals])
        mean = np.array([v.mean() if v.size else np.nan for v in vals])
        out.append({"hue": h, "x": np.asarray(xs), "mean": mean,
                    "sem": sem, "n": n,
                    "stalled": np.array([left_out.get((h, v), 0) for v in xs])})
    return out


def fit_line(x, y, sem=None, at=()) -> dict:
    """Least-squares line ``y = a + b x`` (weighted by ``1 / sem**2`` where every ``sem`` is
    finite and positive), for a finite-size extrapolation in ``x = 1 / L``: ``a`` is the
    value at infinite size. Returns ``a``, ``b`` and their standard errors (scaled by the
    reduced chi-square when it exceeds 1, so that scatter beyond the error bars widens them),
    ``chi2_dof`` (NaN with two points), and ``at``: ``[(x0, y0, y0_err)]`` for each ``x0``.

    Examples:
        >>> L = np.array([32.0, 48.0, 64.0])
        >>> fit = fit_line(1 / L, 2.0 + 3.0 / L, at=[1 / 320])
        >>> round(fit["a"], 9), round(fit["b"], 9), round(fit["at"][0][1], 9)
        (2.0, 3.0, 2.009375)
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    s = None if sem is None else np.asarray(sem, float)
    weighted = s is not None and bool(np.all(np.isfinite(s)) and np.all(s > 0))
    w = 1.0 / s**2 if weighted else np.ones_like(x)
    A = np.stack([np.ones_like(x), x], 1)
    cov = np.linalg.inv(A.T @ (w[:, None] * A))
    coef = cov @ (A.T @ (w * y))
    dof = x.size - 2
    chi2 = float(np.sum(w * (y - A @ coef) ** 2) / dof) if dof > 0 else float("nan")
    if not weighted:  # errors from the residuals alone (NaN with two points)
        cov = cov * chi2
    elif chi2 > 1:
        cov = cov * chi2
    at_rows = [(float(x0), float(coef[0] + coef[1] * x0),
                float(np.sqrt(cov[0, 0] + 2 * x0 * cov[0, 1] + x0**2 * cov[1, 1])))
               for x0 in at]
    return {"a": float(coef[0]), "a_err": float(np.sqrt(cov[0, 0])), "b": float(coef[1]),
            "b_err": float(np.sqrt(cov[1, 1])), "chi2_dof": chi2, "at": at_rows}


def extrapolate(x, y, sem=None, at=()) -> dict:
    """A finite-size extrapolation with a range rule fixed in advance: `fit_line` through every
    point, and as its error the spread of the fits that leave one point (one size) out each.

    The formal error of a two-parameter fit trusts the form ``a + b x`` over the whole range;
    leaving out each size in turn shows how far one size moves the answer (a size that sits
    off the line, a bend the form cannot follow). Returns, for each ``x0`` in ``at``:
    ``value`` (the fit through all points), ``formal`` (its error, `fit_line`'s),
    ``jackknife`` (the jackknife standard error over the leave-one-out values,
    ``sqrt((n - 1) / n sum (v_i - mean v)**2)``), ``loo`` (those values, one per point left
    out) and ``error`` (the larger of ``formal`` and ``jackknife``); and, of the fit through
    all points, ``a``, ``b``, their formal errors ``a_err``, ``b_err`` and ``chi2_dof`` (as
    `fit_line`). Needs at least three points.

    Examples:
        >>> L = np.array([32.0, 48.0, 64.0, 96.0])
        >>> out = extrapolate(1 / L, 2.0 + 3.0 / L, at=[0.0])
        >>> round(out["at"][0]["value"], 9), round(out["at"][0]["jackknife"], 9)
        (2.0, 0.0)
        >>> bent = extrapolate(1 / L, 2.0 + 3.0 / L + np.array([0, 0.05, 0, 0]), at=[0.0])
        >>> len(bent["at"][0]["loo"]), bent["at"][0]["jackknife"] > 0.01
        (4, True)
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    s = None if sem is None else np.asarray(sem, float)
    n = x.size
    if n < 3:
        raise ValueError(f"x must hold at least 3 points (one to leave out), got {n}")
    full = fit_line(x, y, s, at=at)
    loo = []
    for i in range(n):
        keep = np.arange(n) != i
        part = fit_line(x[keep], y[keep], None if s is None else s[keep], at=at)
        loo.append([v for _, v, _ in part["at"]])
    loo = np.asarray(loo).reshape(n, len(at))
    jack = np.sqrt((n - 1) / n * np.sum((loo - loo.mean(0)) ** 2, axis=0))
    rows = [{"x": x0, "value": v, "formal": e, "jackknife": float(j), "loo": loo[:, k].tolist(),
             "error": float(max(e, j))}
            for k, ((x0, v, e), j) in enumerate(zip(full["at"], jack))]
    return {"at": rows, "chi2_dof": full["chi2_dof"], "a": full["a"], "a_err": full["a_err"],
            "b": full["b"], "b_err": full["b_err"]}
