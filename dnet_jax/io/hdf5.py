"""Reading and writing networks: HDF5 (native, here), BinV2 (the authors' binary format) and
LAMMPS data (`dnet_jax.io.formats`, re-exported here), and any of them by extension (`read_any`,
`write_any`).

HDF5 layout (``schema`` attribute = :data:`SCHEMA`)::

    /network/{positions, box, bonds, l0, mu, lam, kind, intact, bond_valid, node_valid,
              in_sacrificial, in_matrix}          datasets, stored bit-exactly
    /network.attrs: schema, dnet_jax_version, jax_version, created, spec (JSON), report (JSON),
                    node_order ("morton": numbered along a Morton curve, as generation numbers;
                    "file": some other order, renumbered when read: `in_spatial_order`)

Writes go to a temporary file in the same folder that is renamed into place on success, so a
failed or interrupted write never leaves a half-written file under the requested name
(`files.atomic_path`). The arrays are read and checked in `files` (numpy alone); this module
makes the `Network` of them.
"""

from __future__ import annotations

import json

import h5py
import jax.numpy as jnp
import numpy as np

from ..network import Network, is_spatially_ordered, spatially_ordered
from .files import (_FIELDS, SCHEMA, NetworkFileError, atomic_path,  # noqa: F401 (re-exported)
                    load_arrays, provenance, read_arrays, spec_dict)


def write_network_group(group: h5py.Group, net: Network, spec=None, report=None):
    """Write ``net`` (and its generation spec and report) into an open HDF5 group.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import h5py, os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "group.h5")
        >>> with h5py.File(path, "w") as f:
        ...     write_network_group(f.create_group("net"), net)
        >>> with h5py.File(path, "r") as f:
        ...     back = read_network_group(f["net"])
        >>> back.n_bonds, bool(np.array_equal(back.l0, net.l0))
        (1, True)
    """
    for name in _FIELDS:
        group.create_dataset(name, data=np.asarray(getattr(net, name)))
    group.attrs["schema"] = SCHEMA
    for k, v in provenance().items():
        group.attrs[k] = v
    group.attrs["spec"] = json.dumps(spec_dict(spec))
    group.attrs["report"] = json.dumps(report or {})
    group.attrs["node_order"] = "morton" if is_spatially_ordered(net) else "file"


def read_network_group(group: h5py.Group) -> Network:
    """The network stored in an open HDF5 group (:func:`write_network_group`'s layout).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import h5py, os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "net.h5")
        >>> save_network(path, net)
        >>> with h5py.File(path, "r") as f:
        ...     read_network_group(f["network"]).n_bonds
        1
    """
    arrays = read_arrays(group)
    return Network(**{f: jnp.asarray(v) for f, v in arrays.items()})


def save_network(path: str, net: Network, spec=None, report=None):
    """Save a network to HDF5 atomically (see the module docstring for the layout).

    The file is built in memory and then written with one plain write, so a write that fails
    (a full disk, a file-size limit) is an ``OSError`` that leaves any previous file at
    ``path`` intact and no temporary file (HDF5 itself can crash the process when its own
    writes fail).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "net.h5")
        >>> save_network(path, net)
        >>> back, meta = load_network(path)
        >>> back.n_bonds, bool(np.array_equal(back.positions, net.positions))
        (1, True)
    """
    import io as _io

    buf = _io.BytesIO()
    with h5py.File(buf, "w") as f:
        write_network_group(f.create_group("network"), net, spec, report)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as out:
            out.write(buf.getbuffer())


def load_network(path: str) -> tuple[Network, dict]:
    """Load a network from HDF5. Returns ``(network, meta)`` with ``spec``, ``report`` and
    provenance. Raises `NetworkFileError` on a truncated, foreign or corrupt file, and on a
    well-formed file whose network is not valid (`network.validate`).

    Examples:
        >>> import os, tempfile
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.1, 0.1], [0.4, 0.1]], np.eye(2), [[0, 1]], 0.3, 1.0, 0.5, 0)
        >>> path = os.path.join(tempfile.mkdtemp(), "net.h5")
        >>> save_network(path, net)
        >>> back, meta = load_network(path)
        >>> bool(np.array_equal(back.positions, net.positions)), back.n_bonds
        (True, 1)
        >>> load_network(os.path.join(tempfile.mkdtemp(), "missing.h5"))
        Traceback (most recent call last):
        ...
        dnet_jax.io.NetworkFileError: ...
    """
    arrays, meta = load_arrays(path)
    return in_spatial_order(Network(**{f: jnp.asarray(v) for f, v in arrays.items()}), meta)


def in_spatial_order(net: Network, meta: dict) -> tuple[Network, dict]:
    """``(net, meta)`` of a network read from a network file, numbered along a Morton curve
    (`network.spatially_ordered`): a file in another order (written before dnet_jax 0.3.0, or
    converted from BinV2) is renumbered, and ``meta["node_order"]`` says so (``"morton,
    renumbered on reading"``). The network is the same (each bond keeps its ends, image and
    parameters), so every result is the same up to round-off of reordered sums; bond and node
    indices are those of the new numbering. Run files keep the numbering they ran in.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.network import make_network
        >>> net = make_network([[0.6, 0.1], [0.1, 0.1]], 2.0 * np.eye(2), [[0, 1]],
        ...                    l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> out, meta = in_spatial_order(net, {})
        >>> np.asarray(out.bonds).tolist(), meta["node_order"]
        ([[1, 0]], 'morton, renumbered on reading')
        >>> in_spatial_order(out, {})[1]["node_order"]
        'morton'
    """
    if meta.get("node_order") == "morton":
        return net, meta
    out = spatially_ordered(net)
    return out, {**meta, "node_order": "morton" if out is net else
                 "morton, renumbered on reading"}


# --- propagator results ---------------------------------------------------------------------

PROPAGATOR_SCHEMA = "dnet_jax.propagator/1"


def propagator_settings_dict(settings) -> dict:
    """The settings as a JSON-able dict (the CG settings flattened with a ``cg_`` prefix).

    Examples:
        >>> from dnet_jax.response.propagator import PropagatorSettings
        >>> d = propagator_settings_dict(PropagatorSettings())
        >>> d["eps0"], "cg_rtol" in d, "cg" in d
        (0.001, True, False)
    """
    out = {k: getattr(settings, k) for k in settings.__dataclass_fields__ if k != "cg"}
    out.update({f"cg_{k}": getattr(settings.cg, k) for k in settings.cg.__dataclass_fields__})
    return out


def write_propagator(path: str, result: dict, settings, source: str = ""):
    """Write a `propagator.propagator` result (with its `propagator.PropagatorSettings`) to
    HDF5 (schema ``dnet_jax.propagator/1``): the maps, their standard errors, the y = 0
    profiles, the origin bonds, the settings and provenance. Written to a temporary file and
    renamed, so no half-written file is ever left.

    Examples:
        >>> import os, tempfile, h5py
        >>> from dnet_jax import toy
        >>> from dnet_jax.response.propagator import PropagatorSettings, propagator
        >>> ring = toy.ring()      # a ring of 3 along y, one weak
        >>> settings = PropagatorSettings(n_origins=3, half_width=1)

        >>> path = os.path.join(tempfile.mkdtemp(), "prop.h5")
        >>> write_propagator(path, propagator(ring, settings), settings, source="toy ring")
        >>> with h5py.File(path) as f:
        ...     f.attrs["schema"], f.attrs["source"], f["dsigma_sb"].shape
        ('dnet_jax.propagator/1', 'toy ring', (3, 3))
    """
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["schema"] = PROPAGATOR_SCHEMA
            f.attrs["settings"] = json.dumps(propagator_settings_dict(settings))
            f.attrs["source"] = source
            for k, v in provenance().items():
                f.attrs[k] = v
            for k, v in result.items():
                if isinstance(v, np.ndarray):
                    f.create_dataset(k, data=v)
                else:
                    f.attrs[k] = v
