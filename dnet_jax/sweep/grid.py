"""Parameter sweeps: a grid of network specs x seeds under one protocol, one run file a point.

A sweep is what the paper's Fig. 4 needs: the stretch to failure of many networks, differing in
``M``, ``mu_m``, ``lam_m``, ``z_m``, ``N_M`` or the seed, all under one protocol. It lives in
one directory::

    manifest.json            schema, protocol, and every point (id -> network spec)
    networks/<geometry>.h5   each packing, generated once per spec and seed (points that
                             differ only in bond stiffness or threshold share it)
    runs/<point_id>.h5       each point's run file (`runfile`: written as it goes, resumable)
    summary.csv              one row per point: id, status, error, then `analysis.summarise`'s row
    jax_cache/<host>/        compiled events, shared by the workers and by reruns, one
                             folder per kind of CPU

A point's id is a hash of its spec and the protocol, so the same point always lands in the same
file. Rerunning a sweep skips finished points, resumes interrupted ones from their run files
(a killed sweep loses at most each run's events since its last checkpoint) and runs the rest;
a grid that grew adds its new points and keeps the old. A directory whose manifest has
another protocol is another sweep: :func:`open_sweep` refuses it.

:func:`run_sweep` runs the points in local worker processes (``workers``: one per core by
default), each with XLA and BLAS held to one thread and ending itself if the sweep's process
dies; on a Dask cluster (`workers.dask_executor`: a running scheduler, or a ``LocalCluster``);
or as vmapped batches of networks padded to one shape (``batch``, `workers.run_batch`; for
GPUs: on this CPU a batch runs at 0.58x one process, docs/sweeps.md). A point that fails
records its error in the table and the sweep goes on; the table is rewritten as points finish,
and a rerun takes the rows of finished points from it.

This module and `workers` are end points, like the scenes: no library module imports them.

Examples:
    >>> from dnet_jax.sweep.grid import grid_points, parse_seeds
    >>> parse_seeds("0-2,7")
    [0, 1, 2, 7]
    >>> [(p["M"], p["seed"]) for p in grid_points({"M": [2.0, 3.0]}, [0, 1])]
    [(2.0, 0), (2.0, 1), (3.0, 0), (3.0, 1)]
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os

from ..io import atomic_path, spec_dict
from ..records.table import TEXT_COLUMNS, read_table, write_table  # noqa: F401 (re-exported)

SCHEMA = "dnet_jax.sweep/1"
AXES = ("network", "n_matrix", "M", "mu_s", "lam_s", "mu_m", "lam_m", "z_m", "phi_m")
"""Network-spec fields a sweep may vary (and the seed)."""



class SweepError(ValueError):
    """A sweep that cannot be defined, opened or run as asked (bad grid, foreign directory).

    Examples:
        >>> grid_points({"M": [0.5]}, [0])
        Traceback (most recent call last):
        ...
        dnet_jax.sweep.SweepError: ...M...
    """


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-4"``, ``"0,3,5"``, ``"0-2,7"`` or ``"3"`` (sorted, no repeats).

    Examples:
        >>> parse_seeds("0-2,7"), parse_seeds("5,3,3")
        ([0, 1, 2, 7], [3, 5])
    """
    seeds = set()
    for part in str(text).replace(" ", ",").split(","):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise SweepError(f"seeds: cannot read {part!r} in {text!r} (use e.g. 0-4 or 0,3,5)")
        if a < 0 or b < a:
            raise SweepError(f"seeds: {part!r} is not a range of seeds >= 0")
        seeds.update(range(a, b + 1))
    if not seeds:
        raise SweepError(f"seeds: no seed in {text!r}")
    return sorted(seeds)


def grid_points(grid: dict, seeds, base: dict | None = None) -> list[dict]:
    """Every network spec of ``grid`` (axis -> list of values) x ``seeds``, over ``base``
    (fixed spec fields), as dicts of `generate.NetworkSpec` fields, checked by building the
    spec (so a bad value is reported before anything runs).

    Examples:
        >>> pts = grid_points({"mu_m": [0.1, 0.2]}, [0, 1], base={"n_matrix": 400})
        >>> len(pts), [(p["mu_m"], p["seed"]) for p in pts]
        (4, [(0.1, 0), (0.1, 1), (0.2, 0), (0.2, 1)])
    """
    from ..generate import NetworkSpec

    base = dict(base or {})
    unknown = sorted(set(grid) - set(AXES)) + sorted(set(base) - set(AXES) - {"packing_tol"})
    if unknown:
        raise SweepError(f"unknown sweep parameter(s) {unknown}; allowed: {list(AXES)} "
                         f"and seeds")
    for axis, values in grid.items():
        if len(values) == 0:
            raise SweepError(f"{axis}: no values")
        if len(set(map(repr, values))) != len(values):
            raise SweepError(f"{axis}: repeated values {list(values)}")
    both = sorted(set(grid) & set(base))
    if both:
        raise SweepError(f"{both}: given both as a fixed value and as a grid")
    seeds = list(seeds)
    if not seeds:
        raise SweepError("seeds: none given")
    axes = list(grid)
    out = []
    for values in itertools.product(*(grid[a] for a in axes)):
        for seed in seeds:
            fields = {**base, **dict(zip(axes, values)), "seed": int(seed)}
            try:
                out.append(spec_dict(NetworkSpec(**fields)))
            except (TypeError, ValueError) as e:
                raise SweepError(f"point {fields}: {e}")
    return out


def _digest(obj) -> str:
    return hashlib.sha1(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:12]


def point_id(spec: dict, protocol: dict) -> str:
    """The file name stem of a point: a hash of its network spec and the protocol.

    Examples:
        >>> a = point_id({"n_matrix": 400, "seed": 0}, {"d_eps": 1e-3})
        >>> a == point_id({"seed": 0, "n_matrix": 400}, {"d_eps": 1e-3})     # order-free
        True
        >>> a == point_id({"n_matrix": 400, "seed": 1}, {"d_eps": 1e-3})
        False
    """
    return _digest({"spec": spec, "protocol": protocol})


def geometry_id(spec: dict) -> str:
    """The file name stem of a point's network: a hash of its spec without the bond
    parameters (`generate.BOND_PARAMETERS`), so points differing only in ``mu_m``, ``lam_m``,
    ... share one generated network.

    Examples:
        >>> geometry_id({"n_matrix": 400, "mu_m": 0.2}) == geometry_id({"n_matrix": 400, "mu_m": 1})
        True
    """
    from ..generate import BOND_PARAMETERS

    return _digest({k: v for k, v in spec.items() if k not in BOND_PARAMETERS})


def open_sweep(out_dir: str, protocol: dict, points: list[dict]) -> dict:
    """Create or extend the sweep in ``out_dir``; returns the manifest (``points``: id ->
    spec, old and new). Raises :class:`SweepError`, writing nothing, if the directory holds
    something else or a sweep with another protocol.

    Examples:
        >>> import os, tempfile
        >>> out = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> points = grid_points({"mu_m": [0.1, 0.2]}, [0], base={"n_matrix": 400})
        >>> manifest = open_sweep(out, {"d_eps": 1e-3}, points)
        >>> len(manifest["points"]), sorted(os.listdir(out))[:1]
        (2, ['manifest.json'])
        >>> open_sweep(out, {"d_eps": 5e-3}, points)
        Traceback (most recent call last):
        ...
        dnet_jax.sweep.SweepError: ...
    """
    path = os.path.join(out_dir, "manifest.json")
    if os.path.exists(path):
        from ..scenes.protocol import saved_protocol

        old = read_manifest(out_dir)
        # compared as run: an old overdamped sweep without a scheme ran Heun
        before, now = saved_protocol(old["protocol"]), saved_protocol(protocol)
        if before != now:
            diff = sorted(k for k in set(before) | set(now) if before.get(k) != now.get(k))
            raise SweepError(f"{out_dir} holds a sweep with another protocol (differs in "
                             f"{diff}); use another output directory")
        manifest = old
    elif os.path.isdir(out_dir) and os.listdir(out_dir):
        raise SweepError(f"{out_dir} exists, is not empty and holds no sweep manifest")
    else:
        manifest = {"schema": SCHEMA, "protocol": protocol, "points": {}}
    for spec in points:
        manifest["points"].setdefault(point_id(spec, protocol), spec)
    os.makedirs(os.path.join(out_dir, "runs"), exist_ok=True)
    os.makedirs(os.path.join(out_dir, "networks"), exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            json.dump(manifest, f, indent=1)  # points in grid order
    return manifest


def read_manifest(out_dir: str) -> dict:
    """The manifest of the sweep in ``out_dir`` (``schema``, ``protocol``, ``points``); raises
    `SweepError` where there is none, or it is unreadable or not a dnet_jax sweep's.

    Examples:
        >>> import os, tempfile
        >>> out = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> points = grid_points({"mu_m": [0.1, 0.2]}, [0], base={"n_matrix": 400})
        >>> _ = open_sweep(out, {"d_eps": 1e-3}, points)
        >>> len(read_manifest(out)["points"])
        2
    """
    path = os.path.join(out_dir, "manifest.json")
    try:
        with open(path) as f:
            manifest = json.load(f)
    except (OSError, ValueError) as e:
        raise SweepError(f"{path}: not a readable sweep manifest ({e})")
    if not isinstance(manifest, dict) or manifest.get("schema") != SCHEMA:
        raise SweepError(f"{path}: not a dnet_jax sweep manifest")
    return manifest


def point_status(out_dir: str, pid: str) -> str:
    """``"done"``, ``"partial"`` or ``"todo"`` (`runfile.run_status`).

    Examples:
        >>> import tempfile
        >>> point_status(tempfile.mkdtemp(), "abc123")      # no run file yet
        'todo'
    """
    from ..records.runfile import run_status

    return run_status(os.path.join(out_dir, "runs", f"{pid}.h5"))


def progress(out_dir: str) -> dict:
    """How far the sweep in ``out_dir`` has got: the number of points, how many are
    ``"done"``, ``"running"`` (a process is writing the point's run file), ``"partial"``
    (stopped with a checkpoint: a rerun of the sweep resumes it), ``"todo"``, ``"stalled"``
    (finished, but its run stopped because the minimiser could not follow the network: no
    failure point; the table's ``status``), and how many of
    the points neither done nor running failed in the last run (``summary.csv``); ``points``:
    each point's status. Raises `SweepError` where ``out_dir`` holds no readable manifest.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> out = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> _ = toy.small_sweep(out)          # two points, not run yet
        >>> p = progress(out)
        >>> p["n_points"], p["todo"], p["done"], p["failed"]
        (2, 2, 0, 0)
    """
    from ..records.runfile import live_status

    points = list(read_manifest(out_dir)["points"])
    table = os.path.join(out_dir, "summary.csv")
    try:
        rows = read_table(table) if os.path.exists(table) else []
        failed = {r["point"] for r in rows if r.get("status") == "failed"}
        stalled = {r["point"] for r in rows if r.get("status") == "stalled"}
    except (OSError, ValueError, KeyError, csv.Error):
        failed, stalled = set(), set()
    status = {pid: live_status(os.path.join(out_dir, "runs", f"{pid}.h5")) for pid in points}
    # a finished run that stopped stalled (the table says so) is not a done point
    status = {pid: "stalled" if s == "done" and pid in stalled else s
              for pid, s in status.items()}
    counts = {k: sum(v == k for v in status.values()) for k in ("done", "stalled", "running",
                                                                 "partial", "todo")}
    return {"n_points": len(points), **counts,
            "failed": sum(pid in failed and status[pid] in ("partial", "todo") for pid in points),
            "points": status}
