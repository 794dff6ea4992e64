"""The damage of a stretch run: its cascades, its microcracks, and whether what is left of a
network still bears load.

The paper's mechanism for the toughness of a double network is the *knock-on cascade*: in the
sacrificial network alone, a broken bond overloads its neighbours, which break in the same
event, and a crack runs across the sample; the matrix is said to suppress that, so that damage
stays diffuse and the sacrificial network ends up broken into pieces (no longer percolating)
at failure. This module measures each part of that story from a `run.Run`:

* :func:`cascades`: every event that broke bonds, with how many of each kind, its strain and
  stress drop, and its spatial extent (radius of gyration of the broken bonds' midpoints in
  the zero-strain positions, in units of the sacrificial bond length).
* :func:`microcracks`: the broken bonds of one kind at a snapshot (``peak``: failure), grouped
  into cracks (bonds that share a node belong to one crack), largest first.
* :func:`rigidity_lost`: the event after which the intact sacrificial bonds, *alone*, stop
  bearing load (`rigidity.load_bearing`: rigidity percolation by linear response;
  connectivity, what the run summaries report, can hold long after that). Bonds only break,
  so the answer changes once: a bisection over the events. `rigid_clusters.rigid_clusters` splits
  what is left into rigid clusters (:func:`damage_summary` reports the largest at the peak).

Examples:
    >>> from dnet_jax import toy
    >>> run = toy.ring_run()     # a ring of 3 bonds along y stretched until its weak one breaks
    >>> rigidity_lost(run)["eps"], cascades(run)["size"].tolist()
    (0.25, [1])
"""

from __future__ import annotations

import numpy as np

from ..loading import loading_of
from ..network import SACRIFICIAL, Network, reference_separations
from .rigid_clusters import rigid_clusters
from .rigidity import MAX_DENSE_NODES, load_bearing, nodes_touched


def bond_midpoints(net: Network) -> np.ndarray:
    """Midpoints of the bonds in the zero-strain positions, real coordinates, ``(b, 2)``
    (each bond's reference image, `network.reference_separations`).

    Examples:
        >>> from dnet_jax import toy
        >>> bond_midpoints(toy.one_bond()).round(6).tolist()    # nodes at y = 0.2 and 0.8
        [[1.0, 0.5]]
    """
    s = np.asarray(net.positions)
    d = np.asarray(reference_separations(net))
    mid = s[np.asarray(net.bonds)[:, 0]] + 0.5 * d
    return (mid % 1.0) @ np.asarray(net.box).T


def _extent(points: np.ndarray, box: np.ndarray) -> float:
    """Radius of gyration of ``points`` (real, ``(k, 2)``) in a periodic ``box``, each taken
    at its minimum image from the first."""
    if len(points) < 2:
        return 0.0
    inv = np.linalg.inv(box)
    d = (points - points[0]) @ inv.T
    d -= np.round(d)
    r = d @ box.T
    return float(np.sqrt(np.mean(np.sum((r - r.mean(0)) ** 2, axis=1))))


def cascades(run) -> dict:
    """Every event of ``run`` (a `run.Run`) that broke bonds, as arrays over those events:
    ``event`` (index), ``eps``, ``size`` (bonds broken), ``sacrificial`` and ``matrix``
    (broken of each kind), ``stress_drop`` (``Sigma_yy`` before minus after, units of
    ``mu_s``) and ``extent`` (radius of gyration of the broken bonds' zero-strain midpoints,
    real units: sacrificial bond lengths; 0 for one bond).

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded

        >>> c = cascades(run)      # one event broke the weak bond, at eps = 0.25
        >>> c["eps"].round(6).tolist(), c["size"].tolist(), c["extent"].tolist()
        ([0.25], [1], [0.0])
        >>> c["stress_drop"].round(6).tolist()      # all of 3 T l / A = 3 (0.25) (1.25) / 9
        [0.104167]
    """
    ev, br = run.events, run.breaks
    events = np.flatnonzero(np.asarray(ev["broke"], bool))
    n_broken = np.asarray(ev["n_broken"]).reshape(-1, 2)[events]
    sigma = loading_of(run.protocol).reported(np.asarray(ev["stress"])[events, 0])
    before = np.asarray(ev["sigma_before"]).reshape(-1, 3)[events, 0]
    mid = bond_midpoints(run.network)
    box = np.asarray(run.network.box)
    which, bonds = np.asarray(br["event"]), np.asarray(br["bond"])
    extent = np.array([_extent(mid[bonds[which == k]], box) for k in events])
    return {"event": events, "eps": np.asarray(ev["eps"])[events],
            "size": n_broken.sum(1), "sacrificial": n_broken[:, 0], "matrix": n_broken[:, 1],
            "stress_drop": before - sigma, "extent": extent}


def microcracks(run, at: str | float = "peak", kind: int | None = SACRIFICIAL) -> np.ndarray:
    """Sizes (bonds) of the cracks of ``run`` at ``at``, largest first: the bonds of ``kind``
    (``None``: all) broken by then, grouped by shared nodes (two broken bonds with a common
    node are one crack). ``at``: a snapshot's name (``"peak"``, ``"end"``) or a strain (the
    state after the last event at or below it, from the run's record of breaks).

    Examples:
        >>> import numpy as np
        >>> from types import SimpleNamespace
        >>> from dnet_jax.network import make_network
        >>> chain = make_network(np.array([[0.5, y] for y in (0.1, 0.3, 0.5, 0.7, 0.9)]),
        ...                      5.0 * np.eye(2), [[0, 1], [1, 2], [2, 3], [3, 4], [4, 0]],
        ...                      l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> broken = np.array([True, True, False, True, False])     # bonds 0-1, 1-2 and 3-4
        >>> run = SimpleNamespace(network=chain, snapshots={"peak": {"intact": ~broken}})
        >>> microcracks(run).tolist()                 # bonds 0 and 1 share node 1
        [2, 1]
        >>> run.snapshots["peak"]["intact"] = ~np.array([True, False, False, True, False])
        >>> microcracks(run).tolist()                 # 0-1 and 3-4: node 2 lies between
        [1, 1]

        At a strain, from the record of breaks (bond 0 at eps = 0.2, bonds 1 and 3 at 0.4):

        >>> run.events = {"eps": np.array([0.1, 0.2, 0.3, 0.4])}
        >>> run.breaks = {"event": np.array([1, 3, 3]), "bond": np.array([0, 1, 3])}
        >>> microcracks(run, 0.3).tolist(), microcracks(run, 0.4).tolist()
        ([1], [2, 1])
    """
    net = run.network
    if isinstance(at, str):
        if at not in run.snapshots:
            raise ValueError(f"no snapshot {at!r} in the run (it has {sorted(run.snapshots)})")
        intact = np.asarray(run.snapshots[at]["intact"], bool)
    else:
        eps = np.asarray(run.events["eps"])
        intact = intact_after(run, int(np.searchsorted(eps, at, side="right")) - 1)
    broken = np.asarray(net.intact, bool) & ~intact
    if kind is not None:
        broken &= np.asarray(net.kind) == kind
    return _clusters(net, broken)


def _clusters(net: Network, broken: np.ndarray) -> np.ndarray:
    """Sizes of the clusters (bonds sharing nodes) of the bonds ``broken`` selects, largest
    first."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    b = np.asarray(net.bonds)[broken]
    if b.size == 0:
        return np.zeros(0, int)
    n = net.n_nodes
    graph = coo_matrix((np.ones(len(b)), (b[:, 0], b[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    size = np.bincount(label[b[:, 0]])
    return np.sort(size[size > 0])[::-1]    # (labels of nodes without broken bonds: none)


def random_cracks(net: Network, n_broken: int, kind: int | None = SACRIFICIAL,
                  seed: int = 0) -> np.ndarray:
    """The null model of :func:`microcracks`: crack sizes, largest first, when ``n_broken``
    bonds of ``kind`` (``None``: all), chosen uniformly at random (seeded), are broken. Damage
    that is as diffuse as chance gives these; a knock-on cascade gives fewer, larger cracks.
    Above the bond-percolation threshold of the broken bonds' graph, chance alone gives one
    crack through the sample.

    Examples:
        >>> from dnet_jax import toy
        >>> net = toy.double_network()      # N_M = 400: 44 sacrificial nodes, 118 bonds
        >>> random_cracks(net, 10).tolist()     # 10 of 118 at random: 7 cracks
        [3, 2, 1, 1, 1, 1, 1]
        >>> random_cracks(net, 40).tolist(), random_cracks(net, 118).tolist()   # a third; all
        ([31, 3, 2, 1, 1, 1, 1], [118])
    """
    pool = np.flatnonzero(np.asarray(net.intact, bool)
                          & (True if kind is None else np.asarray(net.kind) == kind))
    if not 0 <= n_broken <= pool.size:
        raise ValueError(f"n_broken must lie in [0, {pool.size}] (the intact bonds of that "
                         f"kind), got {n_broken}")
    broken = np.zeros(net.n_bonds, bool)
    broken[np.random.default_rng(seed).choice(pool, n_broken, replace=False)] = True
    return _clusters(net, broken)


def intact_after(run, event: int) -> np.ndarray:
    """The intact bonds of ``run`` after its event ``event`` (``-1``: at the start), from its
    record of breaks, ``(b,)`` bool.

    Examples:
        >>> import numpy as np
        >>> from types import SimpleNamespace
        >>> from dnet_jax import toy
        >>> run = SimpleNamespace(network=toy.ring(), breaks={"event": np.array([4]),
        ...                                                   "bond": np.array([1])})
        >>> intact_after(run, 3).tolist(), intact_after(run, 4).tolist()
        ([True, True, True], [True, False, True])
    """
    intact = np.asarray(run.network.intact, bool).copy()
    which = np.asarray(run.breaks["event"])
    intact[np.asarray(run.breaks["bond"])[which <= event]] = False
    return intact


def rigidity_lost(run, kind: int | None = SACRIFICIAL) -> dict:
    """When the intact bonds of ``kind`` alone stop bearing load (:func:`load_bearing`) in
    ``run``: ``event`` (the first event after which they are floppy; ``None`` if they never
    are), its strain ``eps`` (NaN if never), and the modulus ``G0`` at the start. A bisection
    over the events that broke bonds of ``kind``: about ``log2(events)`` solves.

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded

        >>> lost = rigidity_lost(run)       # the weak bond's break, at 0.25
        >>> lost["event"], round(lost["eps"], 6), round(lost["G0"], 9)
        (4, 0.25, 0.333333333)
    """
    net = run.network
    kinds = np.asarray(run.breaks["kind"])
    events = np.unique(np.asarray(run.breaks["event"])[
        kinds == kind if kind is not None else slice(None)])
    g0 = load_bearing(net, None, kind)
    out = {"event": None, "eps": float("nan"), "G0": g0}
    if g0 == 0.0 or events.size == 0 or load_bearing(net, intact_after(run, events[-1]),
                                                     kind) > 0:
        return out
    lo, hi = -1, events.size - 1    # rigid after events[lo] (-1: the start); floppy after hi
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if load_bearing(net, intact_after(run, events[mid]), kind) > 0:
            lo = mid
        else:
            hi = mid
    k = int(events[hi])
    return {"event": k, "eps": float(np.asarray(run.events["eps"])[k]), "G0": g0}


def damage_summary(run, max_rigid_nodes: int = MAX_DENSE_NODES) -> dict:
    """The damage columns of a run, for a sweep table: ``rigidity_lost_eps`` (the strain at
    which the intact sacrificial bonds alone stop bearing load, :func:`rigidity_lost`; NaN if
    they never do or there are none), ``rigid_peak`` (whether they still do at the stress
    peak), ``max_cascade`` and ``max_cascade_before_peak`` (most bonds broken in one event;
    before the peak: the knock-on cascades that precede failure), ``mean_cascade``,
    ``max_extent_before_peak`` (largest radius of gyration of a cascade before the peak,
    sacrificial bond lengths), and ``cracks_peak``, ``largest_crack_peak`` (the broken
    sacrificial bonds at the peak, grouped by shared nodes: :func:`microcracks`), and
    ``largest_rigid_peak`` (the share of the network's sacrificial bonds in the largest rigid
    cluster of those intact at the peak, `rigid_clusters.rigid_clusters`; NaN without sacrificial
    bonds or a peak, and where those bonds touch more than ``max_rigid_nodes`` nodes: its
    dense QR would take hours, as for the sacrificial network at ``N_M = 320^2``).

    Examples:
        >>> from dnet_jax import toy
        >>> run = toy.ring_run()      # the toy ring stretched in steps of 0.05, recorded

        >>> row = damage_summary(run)    # the peak is at 0.2, before the break
        >>> row["rigidity_lost_eps"], row["rigid_peak"], row["max_cascade"], row["cracks_peak"]
        (0.25, True, 1, 0)
        >>> row["largest_rigid_peak"]      # the three bonds, a rigid line through the box
        1.0
    """
    from .observables import failure

    c = cascades(run)
    before = c["eps"] <= failure(run)["eps_star"]    # (none when the peak is NaN)
    has_s = bool(np.any(np.asarray(run.network.kind) == SACRIFICIAL))
    lost = rigidity_lost(run) if has_s else {"eps": float("nan")}
    peak = run.snapshots.get("peak")
    cracks = microcracks(run, "peak") if peak is not None else np.zeros(0, int)
    # rigid at the peak: rigid at the start and not lost by the peak's event (bonds only break)
    rigid = (bool(lost["G0"] > 0 and (lost["event"] is None or lost["event"] > peak["event"]))
             if peak is not None and has_s else None)
    largest = float("nan")
    if peak is not None and has_s:
        net = run.network
        if nodes_touched(net, peak["intact"]) <= max_rigid_nodes:
            clusters = rigid_clusters(net, peak["intact"], max_nodes=max_rigid_nodes)
            largest = clusters.largest / int(np.sum(np.asarray(net.kind) == SACRIFICIAL))
    return {"rigidity_lost_eps": lost["eps"], "rigid_peak": rigid,
            "largest_rigid_peak": largest,
            "max_cascade": int(c["size"].max()) if c["size"].size else 0,
            "max_cascade_before_peak": int(c["size"][before].max()) if before.any() else 0,
            "mean_cascade": float(c["size"].mean()) if c["size"].size else 0.0,
            "max_extent_before_peak": float(c["extent"][before].max()) if before.any() else 0.0,
            "cracks_peak": int(cracks.size),
            "largest_crack_peak": int(cracks[0]) if cracks.size else 0}


def sweep_damage(sweep_dir: str, where: dict | None = None,
                 max_rigid_nodes: int = MAX_DENSE_NODES) -> tuple[list[dict], dict]:
    """The finished rows of a sweep's table (``sweep_dir/summary.csv``; those whose columns
    take one of the values ``where`` lists, column -> values, if given) with the damage
    columns of their run files (:func:`damage_summary`), ``G_M_pinned`` (a double network's
    matrix bonds alone, pinned at the sacrificial nodes' positions: the paper's ``G_M``; None
    for a single network) and ``inv_L = 1 / sqrt(N_M)``; and the sizes of the cascades before
    the peak (bonds broken per event), pooled over seeds, by ``(network, n_matrix)``.
    ``max_rigid_nodes`` goes to :func:`damage_summary`.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.sweep import run_sweep
        >>> out = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> _ = run_sweep(out, toy.small_sweep(out), workers=0, progress=False)
        >>> rows, sizes = sweep_damage(out)
        >>> [(r["lam_m"], r["rigid_peak"], round(r["inv_L"], 6)) for r in rows]
        [(2.0, True, 0.083333), (3.0, True, 0.083333)]
        >>> list(sizes)           # the two points pooled: one network kind, one size
        [('double', 144)]
        >>> [r["lam_m"] for r in sweep_damage(out, where={"lam_m": [3.0]})[0]]
        [3.0]
    """
    import math
    import os

    from ..network import MATRIX
    from ..response.linear import moduli_jit
    from ..records.run import load_run
    from ..sweep.grid import read_table

    rows, sizes = [], {}
    for r in read_table(os.path.join(sweep_dir, "summary.csv")):
        if r["status"] != "done" or any(r.get(k) not in v for k, v in (where or {}).items()):
            continue
        run = load_run(os.path.join(sweep_dir, "runs", f"{r['point']}.h5"))
        pinned = (float(moduli_jit(run.network.only_kind(MATRIX)).G)
                  if r["network"] == "double" else None)
        c = cascades(run)
        before = c["eps"] <= r["eps_star"]    # (the table's failure point; NaN: none)
        sizes.setdefault((r["network"], r["n_matrix"]), []).extend(c["size"][before].tolist())
        rows.append({**r, **damage_summary(run, max_rigid_nodes), "G_M_pinned": pinned,
                     "inv_L": 1.0 / math.sqrt(r["n_matrix"])})
    return rows, sizes
