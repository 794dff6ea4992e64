"""The observables of a cyclic test, one record per cycle: work, what breaks and snap-throughs
dissipate, what is left at zero stress, the softened reload modulus, and whether the reload
rejoins the virgin curve past the previous maximum (the Mullins signature).

A cyclic path (`dnet_jax.scenes.cycle`) is a sequence of legs, two per cycle: leg ``2k`` loads
cycle ``k`` to its maximum strain, leg ``2k + 1`` unloads it to zero conjugate stress. The
energies come from `analysis.work` (per unit reference area, units of ``mu_s`` per length);
the moduli are linear responses ``dSigma_yy / deps`` (`response.linear.moduli`), of the
virgin network at zero strain and of the state at each cycle's zero-stress end (where the next
reload starts: a cycle's ``reload_modulus`` is the one its loading starts from). The virgin
curve is a monotonic stretch of the same network by the same protocol; the reload *rejoins*
it where, past the previous maximum strain, the stress before an event's breaks is within
``REJOIN_TOL`` of the virgin curve's at that strain (the virgin branch interpolated linearly
between its events, before their breaks).
"""

from __future__ import annotations

import numpy as np

from .work import SNAP_TOL, energy_balance, totals

REJOIN_TOL = 0.02
"""Relative stress difference within which a reload has rejoined the virgin curve."""


def virgin_stress(virgin: dict, eps, loading) -> np.ndarray:
    """The virgin curve's reported stress at strains ``eps``, on the branch between its events
    (from the state after event ``i - 1`` to the state before event ``i``'s breaks); NaN
    beyond its last event or before its first.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.loading import UNIAXIAL
        >>> t = lambda s: np.array([[[0.0, 0.0], [0.0, s]]] * 3)
        >>> virgin = {"eps": np.array([0.1, 0.2]), "stress": np.stack([t(1.0), t(0.5)]),
        ...           "sigma_before": np.array([[1.0] * 3, [2.0] * 3])}   # a break at 0.2
        >>> virgin_stress(virgin, np.array([0.15, 0.2, 0.3]), UNIAXIAL).tolist()
        [1.5, 2.0, nan]
    """
    e = np.asarray(virgin["eps"], np.float64)
    x = np.atleast_1d(np.asarray(eps, np.float64))
    if e.size < 2:
        return np.full(x.shape, np.nan)
    after = np.asarray(loading.reported(np.asarray(virgin["stress"])[:, 0]), np.float64)
    before = np.asarray(virgin["sigma_before"], np.float64)[:, 0]
    i = np.clip(np.searchsorted(e, x, side="left"), 1, max(e.size - 1, 1))
    t = (x - e[i - 1]) / np.where(e[i] > e[i - 1], e[i] - e[i - 1], 1.0)
    out = after[i - 1] + t * (before[i] - after[i - 1])
    return np.where((x > e[0]) & (x <= e[-1] * (1 + 1e-12)), out, np.nan)


def cycle_observables(events: dict, loading, area0: float, strains, start: dict,
                      moduli: dict, virgin: dict | None = None,
                      snap_tol: float = SNAP_TOL) -> list[dict]:
    """One record per cycle of a cyclic path.

    Args:
        events: the path's event fields (`runfile.FIELDS`, with ``leg`` and ``leg_end``).
        loading: its `Loading`; ``area0``: the reference cell's area.
        strains: each cycle's maximum strain.
        start: ``energy``, ``conjugate``, ``eps`` of the state the path starts from.
        moduli: ``virgin`` (the network's ``dSigma_yy / deps`` at zero strain) and
            ``zero`` (a list: the same at each cycle's zero-stress end, None where missing).
        virgin: the virgin curve's event fields, for ``rejoins`` (None: not judged).
        snap_tol: see `analysis.work`.

    Returns:
        A list of dicts with ``max_strain``, ``work``, ``dissipated``, ``snaps``, ``n_snaps``,
        ``residual_energy``, ``balance_error``, ``residual_strain``, ``reload_modulus`` (at the
        start of the cycle's loading: the virgin one, then the last cycle's zero-stress end's),
        ``modulus_at_zero`` (at its own zero-stress end), ``virgin_modulus``, ``broken``
        (bonds broken in the cycle) and ``broken_by_kind`` (``[sacrificial, matrix]``) and
        ``rejoins`` (None for the first cycle, for an unfinished one, or without a virgin
        curve) with ``rejoin_strain``; and ``complete`` (the cycle reached zero stress).
    """
    legs = np.asarray(events["leg"])
    ends = np.asarray(events["leg_end"]).astype(bool)
    balance = energy_balance(events, loading, area0, start["energy"], start["conjugate"],
                             start.get("eps", 0.0), snap_tol)
    out = []
    energy_start = start["energy"] / area0
    for k, top in enumerate(strains):
        rows = (legs // 2) == k
        if not rows.any():
            break
        t = totals(balance, rows, energy_start)
        unload_end = np.flatnonzero(rows & (legs == 2 * k + 1) & ends)
        load = np.flatnonzero(rows & (legs == 2 * k))
        complete = unload_end.size > 0
        rec = {"cycle": k, "max_strain": float(np.max(events["eps"][load])) if load.size
               else None, "target_strain": float(top), **t,
               "residual_strain": float(events["eps"][unload_end[0]]) if complete else None,
               "reload_modulus": moduli["virgin"] if k == 0 else (
                   moduli["zero"][k - 1] if k - 1 < len(moduli["zero"]) else None),
               "modulus_at_zero": moduli["zero"][k] if k < len(moduli["zero"]) else None,
               "virgin_modulus": moduli["virgin"],
               "broken": int(np.sum(np.asarray(events["n_broken"])[rows])),
               "broken_by_kind": np.sum(np.asarray(events["n_broken"])[rows], axis=0)
               .astype(int).tolist(), "complete": bool(complete), "rejoins": None,
               "rejoin_strain": None}
        if k > 0 and virgin is not None and load.size:
            past = load[events["eps"][load] > strains[k - 1] * (1 + 1e-9)]
            if past.size:
                ref = virgin_stress(virgin, events["eps"][past], loading)
                got = np.asarray(events["sigma_before"])[past, 0]
                hit = np.isfinite(ref) & (np.abs(got - ref) <= REJOIN_TOL * np.abs(ref))
                rec["rejoins"] = bool(hit.any())
                rec["rejoin_strain"] = float(events["eps"][past][hit][0]) if hit.any() \
                    else None
        out.append(rec)
        if complete:
            energy_start = balance["energy"][unload_end[0]]
    return out
