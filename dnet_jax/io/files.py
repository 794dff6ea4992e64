"""Files without JAX: atomic writes, provenance, and a network file's arrays read and checked.

What every writer and reader of the package shares, in numpy, h5py and the standard library
alone, so that bookkeeping (``dnet info``, a sweep's table, a run file's status) needs no JAX:
`atomic_path` (a write that lands whole or not at all), `provenance` (versions and time stored
with every file), `spec_dict` (a spec or settings object as JSON), and the native network
layout (:data:`SCHEMA`) read into checked numpy arrays (`read_arrays`, `load_arrays`;
`hdf5.load_network` makes the `Network` of them).

Examples:
    >>> import os, tempfile
    >>> from dnet_jax import toy
    >>> from dnet_jax.io import save_network
    >>> path = os.path.join(tempfile.mkdtemp(), "net.h5")
    >>> save_network(path, toy.one_bond())
    >>> arrays, meta = load_arrays(path)
    >>> arrays["bonds"].tolist(), meta["schema"]
    ([[0, 1]], 'dnet_jax.network/1')
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import importlib.metadata
import json
import os
import tempfile
from types import SimpleNamespace

import h5py
import numpy as np

from .. import __version__
from ..topology import validate

SCHEMA = "dnet_jax.network/1"
_FIELDS = ("positions", "box", "bonds", "l0", "mu", "lam", "kind", "intact", "bond_valid",
           "node_valid", "in_sacrificial", "in_matrix")


# the dtype kinds each field may have on disk (f: float; i, u: integer; b: bool)
_KINDS = {"positions": "f", "box": "f", "bonds": "iu", "l0": "f", "mu": "f", "lam": "f",
          "kind": "iu", "intact": "b", "bond_valid": "b", "node_valid": "b",
          "in_sacrificial": "b", "in_matrix": "b"}
_KIND_NAMES = {"f": "floating point", "iu": "integer", "b": "boolean"}


class NetworkFileError(ValueError):
    """A file that is not a readable network of the expected format.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax.io import load_arrays
        >>> path = os.path.join(tempfile.mkdtemp(), "junk.h5")
        >>> _ = open(path, "w").write("not HDF5")
        >>> load_arrays(path)
        Traceback (most recent call last):
        ...
        dnet_jax.io.NetworkFileError: ...junk.h5...
    """


NATIVE_EXTENSIONS = (".h5", ".hdf5")
"""The extensions of the native network files (`load_arrays`, `hdf5.load_network`)."""


def read_arrays(group: h5py.Group) -> dict[str, np.ndarray]:
    """The arrays of the network stored in an open HDF5 group, checked: the schema, every
    field present with a dtype of its kind, and the network well formed (`topology.validate`).
    Raises `NetworkFileError` naming the field.

    Examples:
        >>> import h5py, os, tempfile
        >>> from dnet_jax import toy
        >>> from dnet_jax.io import save_network
        >>> path = os.path.join(tempfile.mkdtemp(), "net.h5")
        >>> save_network(path, toy.one_bond())
        >>> with h5py.File(path, "r") as f:
        ...     read_arrays(f["network"])["l0"].shape
        (1,)
    """
    if group.attrs.get("schema") != SCHEMA:
        raise NetworkFileError(f"unknown network schema {group.attrs.get('schema')!r} "
                               f"(expected {SCHEMA!r})")
    missing = [f for f in _FIELDS if f not in group]
    if missing:
        raise NetworkFileError(f"network group lacks datasets {missing}")
    arrays = {}
    for f in _FIELDS:
        v = np.asarray(group[f][()])
        want = _KINDS[f]
        if v.dtype.kind not in want:
            raise NetworkFileError(f"network/{f}: dtype must be {_KIND_NAMES[want]}, got "
                                   f"{v.dtype}")
        arrays[f] = v
    try:
        validate(SimpleNamespace(**arrays))
    except ValueError as e:
        raise NetworkFileError(f"network/{e}") from e
    return arrays


def load_arrays(path: str) -> tuple[dict[str, np.ndarray], dict]:
    """``(arrays, meta)`` of a native network file: the checked arrays (`read_arrays`) and the
    group's attributes (``spec`` and ``report`` decoded from JSON). Raises `NetworkFileError`
    on a truncated, foreign or corrupt file, naming it.

    Examples:
        >>> import os, tempfile
        >>> load_arrays(os.path.join(tempfile.mkdtemp(), "missing.h5"))
        Traceback (most recent call last):
        ...
        dnet_jax.io.NetworkFileError: ...
    """
    try:
        with h5py.File(path, "r") as f:
            if "network" not in f:
                raise NetworkFileError(f"{path}: no /network group (not a dnet_jax file)")
            g = f["network"]
            arrays = read_arrays(g)
            meta = {k: (json.loads(v) if k in ("spec", "report") else v)
                    for k, v in g.attrs.items()}
    except NetworkFileError as e:
        if str(e).startswith(str(path)):
            raise
        raise NetworkFileError(f"{path}: {e}") from e
    except (OSError, KeyError, ValueError) as e:
        raise NetworkFileError(f"{path}: not a readable dnet_jax HDF5 file ({e})") from e
    return arrays, meta


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path next to ``path``; rename it to ``path`` only on success.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "out.txt")
        >>> with atomic_path(path) as tmp:
        ...     _ = open(tmp, "w").write("done")
        ...     os.path.exists(path)                  # nothing at path until the block succeeds
        False
        >>> open(path).read()
        'done'
    """
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=os.path.basename(path), dir=folder)
    os.close(fd)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 -> the usual permissions
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def _version(package: str) -> str:
    """An installed package's version, read without importing it."""
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def provenance() -> dict:
    """Versions and creation time (UTC, ISO 8601) stored with every file written.

    Examples:
        >>> sorted(provenance())
        ['created', 'dnet_jax_version', 'jax_version']
    """
    return {"dnet_jax_version": __version__, "jax_version": _version("jax"),
            "created": datetime.datetime.now(datetime.timezone.utc).isoformat()}


def spec_dict(spec) -> dict:
    """A `NetworkSpec` (or any eqx.Module of plain fields, or a dict) as a JSON-able dict.
    Fields the class names in ``quiet_defaults`` are left out at those values (fields added
    after specs were first saved: earlier files and sweep point ids stay valid).

    Examples:
        >>> from dnet_jax.generate import NetworkSpec
        >>> d = spec_dict(NetworkSpec(n_matrix=400))
        >>> d["n_matrix"], d["network"], "phi_m" in d, spec_dict(None)
        (400, 'double', False, {})
        >>> spec_dict(NetworkSpec(n_matrix=400, phi_m=1.05))["phi_m"]
        1.05
    """
    if spec is None:
        return {}
    if isinstance(spec, dict):
        return dict(spec)
    quiet = dict(getattr(type(spec), "quiet_defaults", ()))
    # a settings object in parts (a protocol) is saved in its saved (flat) form
    fields = (spec.saved() if hasattr(spec, "saved") else spec.flat() if hasattr(spec, "flat")
              else {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)})
    return {k: v for k, v in fields.items() if not (k in quiet and v == quiet[k])}
