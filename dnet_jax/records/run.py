"""The record of one stretch run.

A stretch produces, event by event, a stress-strain history and a growing set of broken bonds.
:class:`Run` is that whole record in one immutable object:

* ``network``: the network at the start (zero strain, every bond it started with);
* ``protocol``, ``spec``: the protocol settings and the network's generation parameters, as
  plain dicts (``StretchProtocol.from_saved(run.protocol)``, ``NetworkSpec(**run.spec)``
  rebuild them);
* ``events``: one row per recorded equilibrium, a dict of arrays with the run file's fields
  (``runfile.FIELDS``: ``eps``, ``stress`` ``(k, 3, 2, 2)``, ``n_intact`` ``(k, 2)``, ...);
* ``breaks``: one row per broken bond, in the order they broke (``event``, ``bond``, ``kind``,
  ``ratio`` = strain / lam just before breaking);
* ``snapshots``: states after an event, by name (``peak``: the stress maximum, i.e. failure;
  ``end``; ``eps_<x>`` for requested strains), each ``{event, eps, sigma, positions,
  intact}``.

Two ways to get one, with the same content: :func:`load_run` reads a run file (also the file
of a killed run, whose last checkpoint stands in for ``end``), and :class:`Recorder` collects
one in memory as the ``callback`` of ``scenes.stretch.stretch``; `analysis.summarise` turns a
run into one flat row, the row of a sweep's table. Everything here is host-side NumPy; nothing
is jitted.

Examples:
    >>> from dnet_jax import toy
    >>> run = toy.ring_run()              # the ring stretched in steps of 0.05, recorded
    >>> run.n_events, run.n_intact0, sorted(run.snapshots)
    (5, (3, 0), ['end', 'peak'])
"""

from __future__ import annotations


import equinox as eqx
import numpy as np

from ..io.files import provenance, spec_dict
from ..loading import loading_of
from ..scenes.protocol import saved_protocol
from ..network import Network, intact_counts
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
        return intact_counts(self.network)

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

    return run_from_read(read_run(path))


def run_from_read(r: dict) -> Run:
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
        # the protocol as a file read back gives it (`runfile.read_run`)
        self.net, self.spec = net, spec_dict(spec)
        self.protocol = saved_protocol(spec_dict(protocol))
        self.loading = loading_of(self.protocol)
        self.targets = sorted(float(x) for x in snapshot_strains)
        self.rows, self.breaks, self.snapshots = [], [], {}
        self.prev = np.asarray(net.intact)
        self.peak, self.wall = -np.inf, 0.0
        self.provenance = provenance()

    def __call__(self, state, event, wall_s=0.0, leg: int = 0, leg_end: bool = False):
        from .runfile import FIELDS
        from .runfile.layout import SCENE_FIELDS

        k = len(self.rows)
        scene = {"wall_s": wall_s, "leg": leg, "leg_end": bool(leg_end)}
        self.rows.append({n: scene[n] if n in SCENE_FIELDS else np.asarray(getattr(event, n))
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
