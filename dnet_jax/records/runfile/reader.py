"""Reading run files: `read_run` (everything, validated: dtypes, shapes, finite positions),
and `events_of` (`status.run_status` says where a file stands without reading it).
"""

from __future__ import annotations

import json

import h5py
import numpy as np

from ...io import provenance, read_network_group
from ...network import unwrap
from ...scenes.protocol import saved_protocol
from .layout import BREAK_FIELDS, FIELDS, MISSING, POSITIONS, SCHEMA, RunFileError
from .status import run_status  # noqa: F401 (re-exported)


class _Row:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def event_records(events: dict) -> list:
    """Records with `scenes.stretch.Event`'s field names, one per row of ``events`` (field ->
    array with one row per event).

    Examples:
        >>> import numpy as np
        >>> recs = event_records({"eps": np.array([0.1, 0.2]), "broke": np.array([0, 1])})
        >>> [(float(r.eps), bool(r.broke)) for r in recs]
        [(0.1, False), (0.2, True)]
    """
    n = events["eps"].shape[0]
    return [_Row(**{k: v[i] for k, v in events.items()}) for i in range(n)]


def read_run(path) -> dict:
    """Read a run file (also one left by a killed run): network, protocol, events, breaks, and
    the newest valid checkpoint (``None`` if none was written).

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "junk.h5")
        >>> _ = open(path, "w").write("not HDF5")
        >>> read_run(path)
        Traceback (most recent call last):
        ...
        dnet_jax.records.runfile.RunFileError: ...junk.h5: not a readable run file (...)
    """
    try:
        f = h5py.File(path, "r", swmr=True)
    except OSError as e:
        raise RunFileError(f"{path}: not a readable run file ({e})") from e
    try:
        with f:
            out = _read_run(f)
    except RunFileError as e:
        raise RunFileError(f"{path}: {e}") from e
    except (KeyError, ValueError, TypeError, IndexError, OSError) as e:  # a damaged file
        raise RunFileError(f"{path}: a damaged run file ({type(e).__name__}: {e})") from e
    return out


def _read_run(f) -> dict:
    """:func:`read_run` of an open file (its errors get the path there)."""
    if f.get("run") is None or f["run"].attrs.get("schema") != SCHEMA:
        raise RunFileError("not a dnet_jax run file")
    if not isinstance(json.loads(f["run"].attrs["protocol"]), dict):
        raise RunFileError("run/protocol: not a JSON object of protocol settings")
    net = read_network_group(f["network"])
    # the scheme an old overdamped run ran, made explicit (`scenes.protocol.saved_protocol`)
    out = {"network": net, "protocol": saved_protocol(json.loads(f["run"].attrs["protocol"])),
           "dtype": str(f["run"].attrs.get("dtype", "float64")),
           "spec": json.loads(f["network"].attrs.get("spec", "{}")),
           "events": _read_events(f["events"]),
           "breaks": {k: f["breaks"][k][()] for k in BREAK_FIELDS}, "checkpoint": None}
    out["snapshot_strains"] = json.loads(f["run"].attrs.get("snapshot_strains", "[]"))
    out["scene"] = json.loads(f["run"].attrs.get("scene", '{"name": "stretch"}'))
    out["legs"] = int(f["run"].attrs.get("legs", 0))
    out["backend"] = json.loads(f["run"].attrs.get("backend", "{}"))
    # files written before bonds kept fixed images stored positions wrapped into the cell:
    # the states read from them are unwrapped here (`network.unwrap`)
    unwrapped = f["run"].attrs.get("positions", "wrapped") == POSITIONS
    out["provenance"] = {k: str(f["run"].attrs[k]) for k in provenance()
                         if k in f["run"].attrs}
    out["snapshots"] = {
        name: {"event": int(g["event"][0]), "eps": float(g["eps"][0]),
               "sigma": float(g["sigma"][0]), "positions": g["positions"][()],
               "intact": g["intact"][()].astype(bool)}
        for name, g in f["snapshots"].items() if int(g["valid"][0])}
    out["peak"] = out["snapshots"].get("peak")
    best = -1
    for slot in ("0", "1"):
        g = f[f"checkpoint/{slot}"]
        k = int(g["n_events"][0])
        if k > best and k <= out["events"]["eps"].shape[0]:
            best = k
            out["checkpoint"] = {"n_events": k, "eps": float(g["eps"][0]),
                                 "positions": g["positions"][()],
                                 "intact": g["intact"][()].astype(bool),
                                 "break_ratio": g["break_ratio"][()],
                                 "velocity": g["velocity"][()]}
    _check_shapes(out)
    if not unwrapped:
        states = list(out["snapshots"].values()) + [out["checkpoint"] or {}]
        for st in states:
            if "positions" in st:
                st["positions"] = np.asarray(unwrap(net, st["positions"]), np.float64).astype(
                    st["positions"].dtype)
    return out


def _kind(v, kinds: str, where: str):
    """``v`` as an array whose dtype kind is one of ``kinds`` (f: float, i/u: integer, b:
    bool), else a `RunFileError` naming ``where``."""
    v = np.asarray(v)
    if v.dtype.kind not in kinds:
        raise RunFileError(f"{where}: dtype {v.dtype} (expected kind {kinds!r})")
    return v


def _check_shapes(run: dict):
    """Event fields of one length, dtype and per-row shape; snapshots and checkpoint of the
    network's shapes, with finite positions."""
    for k, v in run["events"].items():
        _kind(v, "f" if FIELDS[k][1][0] == "f" else "iub", f"events/{k}")
    for k, v in run["breaks"].items():
        _kind(v, "f" if BREAK_FIELDS[k][0] == "f" else "iu", f"breaks/{k}")
    net = run["network"]
    n, b = net.positions.shape[0], net.bonds.shape[0]
    lengths = {k: v.shape[0] for k, v in run["events"].items()}
    if len(set(lengths.values())) > 1:
        raise RunFileError(f"events: fields of different lengths {lengths}")
    for k, v in run["events"].items():
        if v.shape[1:] != FIELDS[k][0]:
            raise RunFileError(f"events/{k}: shape must be (k, *{FIELDS[k][0]}), got {v.shape}")
    lengths = {k: v.shape[0] for k, v in run["breaks"].items()}
    if len(set(lengths.values())) > 1:
        raise RunFileError(f"breaks: fields of different lengths {lengths}")
    states = [(f"snapshots/{name}", g) for name, g in run["snapshots"].items()]
    if run["checkpoint"] is not None:
        states.append(("checkpoint", run["checkpoint"]))
    for where, g in states:
        _kind(g["positions"], "f", f"{where}/positions")
        if g["positions"].shape != (n, 2) or g["intact"].shape != (b,):
            raise RunFileError(f"{where}: positions {g['positions'].shape} and intact "
                               f"{g['intact'].shape} must be ({n}, 2) and ({b},)")
        if not np.all(np.isfinite(g["positions"])):
            raise RunFileError(f"{where}/positions: not finite")


def _read_events(group) -> dict:
    """Every event field; one missing from an older file (solves, factorizations,
    psd_retry, leg, ...) reads as zeros, or as `layout.MISSING` says (NaN: not recorded)."""
    n = group["eps"].shape[0]
    return {k: group[k][()] if k in group
            else np.full((n,) + FIELDS[k][0], MISSING.get(k, 0), FIELDS[k][1]) for k in FIELDS}


def events_of(run: dict) -> list:
    """The events of a run read by :func:`read_run`, as records with `Event`'s field names.

    Examples:
        >>> import numpy as np
        >>> run = {"events": {"eps": np.array([0.1, 0.2]), "broke": np.array([0, 1], "u1")}}
        >>> [(float(e.eps), bool(e.broke)) for e in events_of(run)]
        [(0.1, False), (0.2, True)]
    """
    return event_records(run["events"])
