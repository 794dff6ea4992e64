"""Cyclic runs in run files: `cycle_to_file` writes (and resumes) one, `cycle_summary` reads
one back into the per-cycle observables (`analysis.cycles`) of ``dnet cycle --json``.

A cyclic run file is a stretch run file (`records.runfile`) whose ``run.attrs["scene"]`` holds
the `CycleSettings`, whose events carry their leg (``events/leg``, ``events/leg_end``), and
which keeps the state that ends each leg (snapshot ``leg_<j>``): the peak of each loading and
the zero-stress state of each unloading, from which the reload moduli are computed.
"""

from __future__ import annotations

import numpy as np

from ..analysis.work import SNAP_TOL

from ..network import Network
from .cycle import CyclePath, CycleSettings, cycle, cycle_protocol, replay
from .protocol import StretchProtocol, check_precision


def cycle_to_file(net: Network, protocol: StretchProtocol, settings: CycleSettings, path: str,
                  spec=None, checkpoint_every: int = 20, callback=None,
                  resume: bool = False) -> CyclePath:
    """:func:`cycle` writing every event to the run file at ``path`` (`records.runfile`: the
    legs in ``events/leg``, ``events/leg_end``, the state at each leg's end in the snapshot
    ``leg_<j>``, the settings in ``run.attrs["scene"]``); with ``resume``, continue the file
    from its newest checkpoint (``net``, ``protocol`` and ``settings`` are then the file's).
    A run killed at any moment resumes bit for bit.

    Examples:
        >>> import os, tempfile
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> pos = np.stack([np.full(6, 0.5), (np.arange(6) + 0.5) / 6], axis=1)
        >>> chain = make_network(pos, 6 * np.eye(2), [[i, (i + 1) % 6] for i in range(6)],
        ...                      1.0, 1.0, 0.5, 0)
        >>> where = os.path.join(tempfile.mkdtemp(), "cycle.h5")
        >>> run = cycle_to_file(chain, StretchProtocol(d_eps=0.05),
        ...                     CycleSettings(strains=(0.1,)), where)
        >>> from dnet_jax.records.runfile import read_run
        >>> back = read_run(where)
        >>> back["scene"]["strains"], back["events"]["leg"].tolist(), sorted(back["snapshots"])
        ([0.1], [0, 0, 1, 1], ['end', 'leg_0', 'leg_1', 'peak'])
    """
    from ..records.runfile import RunWriter, read_run, write_lock
    from ..records.runfile.reader import events_of
    from ..records.runfile.resuming import protocol_of, resume as resume_run

    if resume:
        run = read_run(path)
        if run["scene"].get("name") != "cycle":
            raise ValueError(f"{path}: a {run['scene'].get('name')} run, not a cyclic one")
        settings = CycleSettings.from_saved(run["scene"])
        if run["checkpoint"] is None:  # killed before its first checkpoint: start again
            return cycle_to_file(run["network"], protocol_of(run, StretchProtocol), settings,
                                 path, run["spec"] or None, checkpoint_every, callback)
    with write_lock(path):
        if resume:
            writer, state, protocol = resume_run(path, StretchProtocol)
            run = read_run(path)
            history = CyclePath(state, tuple(events_of(run)),
                                tuple(run["events"]["leg"].tolist()),
                                tuple(run["events"]["leg_end"].astype(bool).tolist()))
            net = run["network"]
        else:
            protocol = cycle_protocol(protocol, settings)
            check_precision(protocol, net.positions.dtype)  # before the file appears
            writer = RunWriter(path, net, protocol, spec, checkpoint_every,
                                       scene=settings.saved(), legs=2 * len(settings.strains))
            history = None
        writer.every = checkpoint_every

        def record(st, ev, wall, leg, end):
            writer.write(st, ev, wall, leg, end)
            if callback is not None:
                callback(st, ev, wall, leg, end)

        with writer:
            out = cycle(net, protocol, settings, history, callback=record)
            writer.finish()
    return out


def start_of(net, loading) -> dict:
    """Where a path from ``net``'s own positions at zero strain starts: its spring ``energy``,
    ``conjugate`` stress (`Loading.conjugate`) and ``eps`` (0), what `analysis.work` needs.

    Examples:
        >>> from dnet_jax import toy
        >>> from dnet_jax.loading import UNIAXIAL
        >>> s = start_of(toy.ring(), UNIAXIAL)      # a ring at rest: no energy, no stress
        >>> abs(s["energy"]) < 1e-15, abs(s["conjugate"]) < 1e-15, s["eps"]
        (True, True, 0.0)
    """
    from ..energy import stress, total_energy

    box = loading.box(net.box, 0.0)
    st = stress(net, net.positions, box)["total"]
    return {"energy": float(total_energy(net, net.positions, box)),
            "conjugate": float(loading.conjugate(st, 0.0)), "eps": 0.0}


def cycle_summary(path: str, virgin_path: str | None = None,
                  snap_tol: float = SNAP_TOL) -> dict:
    """The observables of the cyclic run file at ``path`` (`analysis.cycles`), judged against
    the virgin curve of the stretch run file ``virgin_path`` (None: ``rejoins`` not judged),
    with steps losing more than ``snap_tol`` of their work counted as snap-throughs
    (`analysis.work`; in (0, 1)).

    Returns ``{"cycles": [...], "stop_reason", "events", "strains", "wall_s"}``; the moduli
    (``virgin_modulus``, each cycle's ``reload_modulus`` at its zero-stress end) are the
    linear responses ``dSigma_yy/deps`` of `response.linear.moduli`.
    """
    import jax.numpy as jnp

    if not 0 < snap_tol < 1:
        raise ValueError(f"snap_tol must lie in (0, 1), got {snap_tol}")
    from ..analysis.cycles import cycle_observables
    from ..energy import area
    from ..loading import loading_of
    from ..records.runfile import read_run
    from ..records.runfile.layout import leg_snapshot
    from ..response.linear import moduli_jit as moduli

    run = read_run(path)
    settings = CycleSettings.from_saved(run["scene"])
    net, loading = run["network"], loading_of(run["protocol"])
    ev = run["events"]
    zero = []
    for k in range(len(settings.strains)):
        snap = run["snapshots"].get(leg_snapshot(2 * k + 1))
        if snap is None:
            break
        m = moduli(net.with_intact(jnp.asarray(snap["intact"])), jnp.asarray(snap["positions"]),
                   snap["eps"], loading=loading)
        zero.append(float(m.G) if bool(m.solve.converged) else None)
    virgin = read_run(virgin_path)["events"] if virgin_path else None
    m0 = moduli(net, loading=loading)
    cycles = cycle_observables(ev, loading, float(area(net.box)), settings.strains,
                               start_of(net, loading),
                               {"virgin": float(m0.G), "zero": zero}, virgin,
                               snap_tol)
    from ..records.runfile.reader import events_of

    recorded = CyclePath(None, tuple(events_of(run)), tuple(ev["leg"].tolist()),
                         tuple(ev["leg_end"].astype(bool).tolist()))
    reason = replay(recorded, StretchProtocol.from_saved(run["protocol"]), settings)[1]
    return {"cycles": cycles, "stop_reason": reason,
            "events": int(ev["eps"].shape[0]), "strains": list(settings.strains),
            "wall_s": float(np.sum(ev["wall_s"]))}

