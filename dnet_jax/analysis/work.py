"""The energy balance of a quasistatic loading path: work done, energy released by breaks and
by elastic snap-throughs, event by event.

A scene records a path of equilibria (`scenes.state.Event`). Between two recorded states the
network follows an equilibrium branch from the last state (strain ``eps[i-1]``, energy
``energy[i-1]``) to the strain ``eps[i]`` of the next one, where it may break bonds at fixed
strain. Along a branch the energy changes by the work of the loading,

    dW / A0 = c d eps,     c = loading.conjugate(Sigma, eps)

(`dnet_jax.loading`: at constant area ``c = (Sigma_yy - Sigma_xx) / (1 + eps)``, not
``Sigma_yy``), so for event ``i``, per unit reference area ``A0``:

* ``work[i]``: the trapezoid ``(c[i-1] + c_before[i]) / 2 * (eps[i] - eps[i-1])`` of the
  conjugate stress after the last event and just before this one's breaks
  (``conjugate_before``);
* ``released[i] = (energy_before[i] - energy[i]) / A0``: what the breaks and the relaxation
  that follows them release at fixed strain (zero for a plain step);
* ``loss[i] = work[i] - (energy_before[i] - energy[i-1]) / A0``: work that the branch did not
  store. On a smooth branch this is the trapezoid's error, ``O(d_eps^3)``, and round-off of
  the relaxations; where the branch ends within the step (a saddle-node: the state jumps to
  another branch with no bond broken, a *snap-through*) it is the energy the jump released.
  A step is a snap-through where ``loss > snap_tol * scale``, ``scale = |d eps| * max(|c|
  at its two ends, SCALE_FLOOR * max |c| of the path)``.

Then ``sum(work) = sum(released) + sum(loss) + (energy[-1] - energy_start) / A0`` holds
exactly, and ``sum(work) - sum(released) - sum(snaps) - residual`` (``balance_error``) is the
integration error of the smooth steps: a check of the conjugate stress and the relaxations,
not an identity.
"""

from __future__ import annotations

import numpy as np

SNAP_TOL = 2e-3
"""Default ``snap_tol``: a step whose branch failed to store more than this fraction of its work
is a snap-through. On the stored 400-node double network cycled to 0.4, 0.8, 1.2 by the strict
protocol (d_eps = 1e-3) the steps miss by less than 9e-4 of it either way but for 34 that lose
1e-3 to 19 times it; the trapezoid's part of the miss grows as ``d_eps^2`` (1.1e-3 at d_eps =
5e-3: take ``snap_tol`` 1e-2 there). Smaller snap-throughs count as integration error
(docs/cycles.md measures how the balance and the snap count move with it)."""
SCALE_FLOOR = 1e-3
"""A step's work scale is at least this fraction of the path's largest conjugate stress times
its strain step (near zero stress the step's own stress is no scale)."""


def energy_balance(events: dict, loading, area0: float, energy0: float, conjugate0: float,
                   eps0: float = 0.0, snap_tol: float = SNAP_TOL) -> dict:
    """Work, break release and snap-through loss of every event of a path (module docstring).

    Args:
        events: event fields (`runfile.FIELDS` names: ``eps``, ``stress`` ``(k, 3, 2, 2)``,
            ``energy``, ``energy_before``, ``conjugate_before``), one row per event, in order.
        loading: the path's `dnet_jax.loading.Loading`.
        area0: the reference cell's area ``A0`` (units of length squared).
        energy0, conjugate0, eps0: the energy, conjugate stress and strain of the state the
            path starts from.
        snap_tol: the loss, as a fraction of a step's work scale, above which a step is a
            snap-through.

    Returns:
        Arrays of shape ``(k,)``, energies per unit reference area (units of ``mu_s`` / length):
        ``work``, ``released``, ``loss``, ``snap`` (bool), ``conjugate`` (after each event),
        ``energy`` (after each event, per unit area).

    Examples:
        One spring along y, stretched twice by 0.1 (energy ``0.5 (eps)^2`` for unit
        stiffness, conjugate stress ``eps``), then broken: the trapezoid's error on this
        quadratic energy is zero, the break releases what was stored.

        >>> import numpy as np
        >>> from dnet_jax.loading import ClampedStrip
        >>> sig = lambda c: np.array([[[0.0, 0.0], [0.0, c]]] * 3)
        >>> ev = {"eps": np.array([0.1, 0.2]), "stress": np.stack([sig(0.1), sig(0.0)]),
        ...       "energy": np.array([0.005, 0.0]), "energy_before": np.array([0.005, 0.02]),
        ...       "conjugate_before": np.array([0.1, 0.2])}
        >>> b = energy_balance(ev, ClampedStrip(), 1.0, 0.0, 0.0)
        >>> np.round(b["work"], 12).tolist(), np.round(b["released"], 12).tolist()
        ([0.005, 0.015], [0.0, 0.02])
        >>> bool(np.abs(b["loss"]).max() < 1e-15), b["snap"].tolist()
        (True, [False, False])
    """
    eps = np.asarray(events["eps"], np.float64)
    conj = np.asarray(loading.conjugate(np.asarray(events["stress"])[:, 0], eps), np.float64)
    e_prev = np.concatenate([[eps0], eps[:-1]])
    c_prev = np.concatenate([[conjugate0], conj[:-1]])
    c_before = np.asarray(events["conjugate_before"], np.float64)
    energy = np.asarray(events["energy"], np.float64) / area0
    before = np.asarray(events["energy_before"], np.float64) / area0
    u_prev = np.concatenate([[energy0 / area0], energy[:-1]])
    d = eps - e_prev
    work = 0.5 * (c_prev + c_before) * d
    loss = work - (before - u_prev)
    peak = float(np.max(np.abs(np.concatenate([conj, c_before, [conjugate0]])))) if eps.size \
        else 0.0
    scale = np.abs(d) * np.maximum(np.maximum(np.abs(c_prev), np.abs(c_before)),
                                   SCALE_FLOOR * peak)
    return {"work": work, "released": before - energy, "loss": loss,
            "snap": loss > snap_tol * scale, "conjugate": conj, "energy": energy}


def totals(balance: dict, rows=slice(None), energy_start: float | None = None) -> dict:
    """Sums of :func:`energy_balance` over some of its events (``rows``: a slice or a mask):
    ``work``, ``dissipated`` (break release), ``snaps`` (snap-through loss), ``residual_energy``
    (energy after the last row less ``energy_start``, per unit area; default: before the first
    row) and ``balance_error = work - dissipated - snaps - residual_energy``.

    Examples:
        >>> import numpy as np
        >>> b = {"work": np.array([1.0, 2.0]), "released": np.array([0.0, 1.5]),
        ...      "loss": np.array([1e-9, 0.25]), "snap": np.array([False, True]),
        ...      "energy": np.array([1.0, 1.25])}
        >>> t = totals(b, energy_start=0.0)
        >>> t["dissipated"], t["snaps"], t["residual_energy"], round(t["balance_error"], 12)
        (1.5, 0.25, 1.25, 0.0)
    """
    idx = np.arange(balance["work"].shape[0])[rows]
    if idx.size == 0:
        return {"work": 0.0, "dissipated": 0.0, "snaps": 0.0, "residual_energy": 0.0,
                "balance_error": 0.0, "n_snaps": 0}
    if energy_start is None:
        energy_start = balance["energy"][idx[0]] - (balance["work"][idx[0]]
                                                    - balance["released"][idx[0]]
                                                    - balance["loss"][idx[0]])
    work = float(np.sum(balance["work"][idx]))
    released = float(np.sum(balance["released"][idx]))
    snap = balance["snap"][idx]
    snaps = float(np.sum(balance["loss"][idx][snap]))
    residual = float(balance["energy"][idx[-1]] - energy_start)
    return {"work": work, "dissipated": released, "snaps": snaps, "residual_energy": residual,
            "balance_error": work - released - snaps - residual, "n_snaps": int(np.sum(snap))}
