"""A run's one-row summary for sweep tables (`summarise`: parameters, moduli, failure point,
percolation, work, why it stopped, versions), its columns (`summary_columns`), where a run file
stands with its summary so far (`progress`), and why a run stopped (`stop_reason`).

Analysis of the run record (`dnet_jax.records.run.Run`): above the records, which it reads.

Examples:
    >>> from dnet_jax.analysis.summary import summary_columns
    >>> "eps_star" in summary_columns() and "percolates_peak" in summary_columns()
    True
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from ..loading import loading_of
from ..network import MATRIX, SACRIFICIAL
from ..records.run import Run, run_from_read
from . import observables as analysis


_FAILURE = ("G", "G_S", "G_M", "eps_star", "sigma_star", "eps_drop10", "first_break_strain", "f",
            "n_cascades")
_WORK = ("events", "break_events", "relaxations", "fire_steps", "solves", "factorizations",
         "psd_retries", "unconverged_events", "converged", "stop_reason", "wall_s")
_PERCOLATION = tuple(f"percolates{part}_{name}" for name in ("peak", "end")
                     for part in ("", "_sacrificial", "_matrix"))


def summary_columns(spec_keys=(), protocol_keys=()) -> list[str]:
    """The columns of :func:`summarise`'s row, in order: the network's parameters, the
    results (failure, damage, percolation, work), then the protocol's settings and the
    versions (a table reads left to right as what was run, what it gave, how).

    Examples:
        >>> cols = summary_columns(spec_keys=["seed"], protocol_keys=["d_eps"])
        >>> cols[:2], cols.index("eps_star") < cols.index("d_eps"), "stop_reason" in cols
        (['seed', 'G'], True, True)
    """
    return (list(spec_keys) + list(_FAILURE)
            + ["broken_sacrificial", "broken_matrix"] + list(_PERCOLATION) + list(_WORK)
            + list(protocol_keys) + ["dnet_jax_version", "jax_version"])


def summarise(run: Run) -> dict:
    """One flat row describing ``run``: its network spec and protocol fields, the failure
    observables of ``analysis.failure`` (``G``, ``eps_star``, ``sigma_star``, ``eps_drop10``,
    ``f``, ...; stress units of ``mu_s``), bonds broken by the end, whether the intact network
    (all bonds, sacrificial, matrix) percolates along the stretch at the peak and at the end,
    the work (events, relaxations, minimiser steps, sparse solves, ...), whether every event
    converged, why the run stopped (:func:`stop_reason`), the wall time (s) and the versions
    that produced it. Values are plain Python numbers, strings and bools (``None`` where a
    snapshot is missing).

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded
        >>> row = summarise(run)
        >>> round(row["eps_star"], 6), round(row["sigma_star"], 6), row["stop_reason"]
        (0.2, 0.08, 'stress_drop')
    """
    clash = set(run.spec) & set(run.protocol)
    if clash:
        raise ValueError(f"spec and protocol share field names {sorted(clash)}")
    row = {k: _plain(v) for k, v in run.spec.items()}
    out = analysis.failure(run)
    row.update({k: out[k] for k in _FAILURE})
    row["broken_sacrificial"], row["broken_matrix"] = (int(x) for x in out["broken_at_end"])
    for name in ("peak", "end"):
        snap = run.snapshots.get(name)
        for part, kind in (("", None), ("_sacrificial", SACRIFICIAL), ("_matrix", MATRIX)):
            row[f"percolates{part}_{name}"] = None if snap is None else bool(
                analysis.percolates(run.network.with_intact(np.asarray(snap["intact"], bool)),
                                    snap["positions"], kind=kind))
    ev = run.events
    row.update(events=run.n_events, break_events=int(np.sum(ev["broke"])),
               relaxations=int(np.sum(ev["relaxations"])),
               fire_steps=int(np.sum(ev["fire_steps"])), solves=int(np.sum(ev["solves"])),
               factorizations=int(np.sum(ev["factorizations"])),
               psd_retries=int(np.sum(ev["psd_retry"])),
               unconverged_events=int(np.sum(~ev["converged"].astype(bool))),
               converged=bool(np.all(ev["converged"])), stop_reason=stop_reason(run),
               wall_s=float(run.wall_s))
    row.update({k: _plain(v) for k, v in run.protocol.items()})
    row["dnet_jax_version"] = str(run.provenance.get("dnet_jax_version", ""))
    row["jax_version"] = str(run.provenance.get("jax_version", ""))
    return row


def progress(path) -> dict:
    """Where the run in the file ``path`` stands, also while a process is writing it:
    ``status`` (`runfile.live_status`: ``"running"``: a process holds its write lock;
    ``"done"``; ``"partial"``: stopped, with a checkpoint to resume from; ``"todo"``), the
    strain, stress ``Sigma_yy`` and bonds broken after the last event, the event count at the
    last checkpoint, and the run's :func:`summarise` row over the events so far (its failure
    observables are those of the events so far, and ``stop_reason`` is ``"unfinished"`` until
    the run's stop rule has ended it). Raises ``runfile.RunFileError`` for a file that is not a
    readable run file.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.records import runfile
        >>> from dnet_jax.scenes import StretchProtocol
        >>> path = os.path.join(tempfile.mkdtemp(), "ring.h5")
        >>> _ = runfile.stretch_to_file(toy.ring(), StretchProtocol(d_eps=0.05, max_strain=0.5),
        ...                             path)
        >>> p = progress(path)
        >>> p["status"], p["events"], round(p["eps"], 6), p["checkpoint_events"]
        ('done', 5, 0.25, 5)
    """
    from ..records.runfile import live_status, read_run

    raw = read_run(path)  # the RunFileError of a file that is not a run file, first
    status = live_status(path)
    ev = raw["events"]
    k = int(ev["eps"].shape[0])
    out = {"status": status, "events": k,
           "checkpoint_events": None if raw["checkpoint"] is None
           else int(raw["checkpoint"]["n_events"])}
    if k == 0:
        return out
    sigma = loading_of(raw["protocol"]).reported(ev["stress"][-1])[0]
    out.update(eps=float(ev["eps"][-1]), sigma=float(sigma),
               broken=[int(x) for x in np.sum(ev["n_broken"], axis=0)])
    return {**out, "summary": summarise(run_from_read(raw))}


def stop_reason(run: Run) -> str:
    """Why ``run`` stopped: one of `scenes.protocol.STOP_REASONS` (the stop rule replayed on
    its events), or ``"unfinished"`` for a run that was interrupted before its rule stopped
    it (``"no_events"`` if it has none).

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded
        >>> stop_reason(run)        # the stress fell below 1e-3 of its peak
        'stress_drop'
    """
    from ..scenes.protocol import StopRule, StretchProtocol
    if run.n_events == 0:
        return "no_events"
    ev = run.events
    rule = StopRule(StretchProtocol.from_saved(run.protocol))
    for k in range(run.n_events):
        rule.update(SimpleNamespace(eps=ev["eps"][k], stress=ev["stress"][k],
                                    broke=ev["broke"][k], converged=ev["converged"][k],
                                    n_intact=ev["n_intact"][k]))
    return rule.reason if rule.stop else "unfinished"


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v
