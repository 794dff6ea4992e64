"""The record of one stretch run, and its one-row summary for sweep tables.

A stretch produces, event by event, a stress-strain history and a growing set of broken bonds.
:class:`Run` is that whole record in one immutable object:

* ``network``: the network at the start (zero strain, every bond it started with);
* ``protocol``, ``spec``: the protocol settings and the network's generation parameters, as
  plain dicts (``StretchProtocol(**run.protocol)``, ``NetworkSpec(**run.spec)`` rebuild them);
* ``events``: one row per recorded equilibrium, a dict of arrays with the run file's fields
  (``runfile.FIELDS``: ``eps``, ``stress`` ``(k, 3, 2, 2)``, ``n_intact`` ``(k, 2)``, ...);
* ``breaks``: one row per broken bond, in the order they broke (``event``, ``bond``, ``kind``,
  ``ratio`` = strain / lam just before breaking);
* ``snapshots``: states after an event, by name (``peak``: the stress maximum, i.e. failure;
  ``end``; ``eps_<x>`` for requested strains), each ``{event, eps, sigma, positions,
  intact}``.

Two ways to get one, with the same content: :func:`load_run` reads a run file (also the file
of a killed run, whose last checkpoint stands in for ``end``), and :class:`Recorder` collects
one in memory as the ``callback`` of ``scenes.stretch.stretch``. :func:`summarise` turns a run
into one flat row (parameters, moduli, failure point, percolation, work, versions): the row of
a sweep's table. Everything here is host-side NumPy; nothing is jitted.

Examples:
    >>> import numpy as np
    >>> from dnet_jax.records.run import summary_columns
    >>> "eps_star" in summary_columns() and "percolates_peak" in summary_columns()
    True
"""

from __future__ import annotations

from types import SimpleNamespace

import equinox as eqx
import numpy as np

from .. import analysis
from ..loading import loading_of
from ..network import MATRIX, SACRIFICIAL, Network
from .runfile.reader import event_records  # noqa: F401 (re-exported)
from .runfile.writer import new_breaks


class Run(eqx.Module):
    """One stretch run (module docstring). Host arrays throughout.

    Attributes:
        network: the network at the start.
        protocol: protocol settings, a JSON-able dict.
        spec: generation parameters (empty if the network came from a file).
        events: event fields -> arrays with one row per event.
        breaks: ``event``, ``bond``, ``kind``, ``ratio`` -> arrays with one row per bond.
        snapshots: name -> ``{event, eps, sigma, positions, intact}``.
        wall_s: wall time of the stretch (sum over events), s.
        provenance: versions and creation time.

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(Run)][:6]
        ['network', 'protocol', 'spec', 'events', 'breaks', 'snapshots']
    """

    network: Network
    protocol: dict
    spec: dict
    events: dict
    breaks: dict
    snapshots: dict
    wall_s: float = 0.0
    provenance: dict = eqx.field(default_factory=dict)

    @property
    def n_events(self) -> int:
        return int(self.events["eps"].shape[0])

    @property
    def n_intact0(self) -> tuple[int, int]:
        """Intact ``(sacrificial, matrix)`` bonds at the start."""
        return analysis.intact_counts(self.network)

    def event_records(self) -> list:
        """The events as records with `scenes.stretch.Event`'s field names (what
        ``analysis.failure`` and the stop rule read)."""
        return event_records(self.events)


def load_run(path) -> Run:
    """Read a run file (``runfile``) into a :class:`Run`; a run killed before its end gets its
    newest checkpoint as the ``end`` snapshot. Raises ``runfile.RunFileError`` if ``path``
    is not a readable run file.

    Examples:
        >>> import os, tempfile
        >>> load_run(os.path.join(tempfile.mkdtemp(), "missing.h5"))
        Traceback (most recent call last):
        ...
        dnet_jax.records.runfile.RunFileError: ...missing.h5: not a readable run file (...)
    """
    from .runfile import read_run

    return _run_of(read_run(path))


def _run_of(r: dict) -> Run:
    """The `Run` of a run file read by `runfile.read_run` (:func:`load_run`)."""
    snaps = dict(r["snapshots"])
    cp = r["checkpoint"]
    if "end" not in snaps and cp is not None and cp["n_events"] > 0:
        ev = r["events"]
        k = cp["n_events"] - 1
        sigma = loading_of(r["protocol"]).reported(ev["stress"][k])[0]
        snaps["end"] = {"event": k, "eps": cp["eps"], "sigma": float(sigma),
                        "positions": cp["positions"], "intact": cp["intact"]}
    events = dict(r["events"])
    return Run(network=r["network"], protocol=r["protocol"], spec=r["spec"], events=events,
               breaks=r["breaks"], snapshots=snaps, wall_s=float(np.sum(events["wall_s"])),
               provenance=r.get("provenance", {}))


class Recorder:
    """Collect a :class:`Run` in memory: pass it as ``callback`` to ``stretch``, then call
    :meth:`run`. Keeps the same breaks and snapshots as a run file (``peak``, ``end`` and the
    first event at or beyond each of ``snapshot_strains``).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.scenes import StretchProtocol
        >>> protocol = StretchProtocol(d_eps=0.05, max_strain=0.5)   # strict, coarse steps

        >>> from dnet_jax.scenes import stretch
        >>> recorder = Recorder(ring, protocol)
        >>> _ = stretch(ring, protocol, callback=recorder)
        >>> run = recorder.run()
        >>> run.n_events, run.breaks["bond"].tolist(), sorted(run.snapshots)
        (5, [1], ['end', 'peak'])
    """

    def __init__(self, net: Network, protocol, spec=None, snapshot_strains=()):
        from ..io import provenance, spec_dict

        self.net, self.protocol, self.spec = net, spec_dict(protocol), spec_dict(spec)
        self.loading = loading_of(self.protocol)
        self.targets = sorted(float(x) for x in snapshot_strains)
        self.rows, self.breaks, self.snapshots = [], [], {}
        self.prev = np.asarray(net.intact)
        self.peak, self.wall = -np.inf, 0.0
        self.provenance = provenance()

    def __call__(self, state, event, wall_s=0.0):
        from .runfile import FIELDS

        k = len(self.rows)
        self.rows.append({n: wall_s if n == "wall_s" else np.asarray(getattr(event, n))
                          for n in FIELDS})
        self.wall += wall_s
        if bool(event.broke):
            self.breaks.append(new_breaks(self.prev, state, k))
        self.prev = np.asarray(state.network.intact)
        sig = float(self.loading.reported(np.asarray(event.stress))[0])
        snap = {"event": k, "eps": float(event.eps), "sigma": sig,
                "positions": np.asarray(state.positions), "intact": self.prev}
        if sig > self.peak:
            self.peak, self.snapshots["peak"] = sig, snap
        for x in self.targets:
            name = f"eps_{x:.6g}"
            if float(event.eps) >= x and name not in self.snapshots:
                self.snapshots[name] = snap
        self.snapshots["end"] = snap

    def run(self) -> Run:
        from .runfile import BREAK_FIELDS, FIELDS

        events = {n: np.array([r[n] for r in self.rows], dtype=FIELDS[n][1]).reshape(
            (len(self.rows),) + FIELDS[n][0]) for n in FIELDS}
        breaks = {n: np.concatenate([b[n] for b in self.breaks]).astype(BREAK_FIELDS[n])
                  if self.breaks else np.zeros(0, BREAK_FIELDS[n]) for n in BREAK_FIELDS}
        return Run(network=self.net, protocol=self.protocol, spec=self.spec, events=events,
                   breaks=breaks, snapshots=dict(self.snapshots), wall_s=self.wall,
                   provenance=self.provenance)


_FAILURE = ("G", "G_S", "G_M", "eps_star", "sigma_star", "eps_drop10", "first_break_strain", "f",
            "n_cascades")
_WORK = ("events", "break_events", "relaxations", "fire_steps", "solves", "factorizations",
         "psd_retries", "unconverged_events", "converged", "stop_reason", "wall_s")
_PERCOLATION = tuple(f"percolates{part}_{name}" for name in ("peak", "end")
                     for part in ("", "_sacrificial", "_matrix"))


def summary_columns(spec_keys=(), protocol_keys=()) -> list[str]:
    """The columns of :func:`summarise`'s row, in order (parameters first).

    Examples:
        >>> cols = summary_columns(spec_keys=["seed"], protocol_keys=["d_eps"])
        >>> cols[:2], "eps_star" in cols, "stop_reason" in cols
        (['seed', 'd_eps'], True, True)
    """
    return (list(spec_keys) + list(protocol_keys) + list(_FAILURE)
            + ["broken_sacrificial", "broken_matrix"] + list(_PERCOLATION) + list(_WORK)
            + ["dnet_jax_version", "jax_version"])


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
    row = {k: _plain(v) for k, v in {**run.spec, **run.protocol}.items()}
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
    from .runfile import live_status, read_run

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
    return {**out, "summary": summarise(_run_of(raw))}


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
    rule = StopRule(StretchProtocol(**run.protocol))
    for k in range(run.n_events):
        rule.update(SimpleNamespace(eps=ev["eps"][k], stress=ev["stress"][k],
                                    broke=ev["broke"][k], converged=ev["converged"][k],
                                    n_intact=ev["n_intact"][k]))
    return rule.reason if rule.stop else "unfinished"


def _plain(v):
    if isinstance(v, np.generic):
        return v.item()
    return v
