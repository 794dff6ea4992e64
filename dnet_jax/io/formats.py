"""The other formats a network travels in: BinV2 (the authors' binary format: read and write)
and LAMMPS data (write). `dnet_jax.io` re-exports both and reads or writes any format by
extension (`io.read_any`, `io.write_any`).

BinV2 (little-endian, packed): header ``N, B`` (uint64), ``Lx, Ly, shear`` (float64); ``N`` node
positions ``x, y`` (float64, absolute, in ``[0, L)``); ``B`` bond records ``i, j`` (uint64),
``connected`` (uint8), ``matrix`` (uint8), ``l0, mu, lam`` (float64). Springs are normalised
(tension ``mu (l - l0) / l0``) and the bond vector is the minimum image, as here.

LAMMPS data: what `write_lammps_data` writes (atoms, bonds, and a bond type per bond), for
visualisation and for other simulation codes.
"""

from __future__ import annotations

import json
import os

import h5py
import jax.numpy as jnp
import numpy as np

from .. import __version__
from .files import NATIVE_EXTENSIONS
from .hdf5 import (NetworkFileError, atomic_path, in_spatial_order, load_network,
                   write_network_group)
from ..network import MATRIX, SACRIFICIAL, Network, make_network, validate


_HEADER = np.dtype([("N", "<u8"), ("B", "<u8"), ("Lx", "<f8"), ("Ly", "<f8"), ("shear", "<f8")])
_NODE = np.dtype([("x", "<f8"), ("y", "<f8")])
_BOND = np.dtype([("i", "<u8"), ("j", "<u8"), ("connected", "u1"), ("matrix", "u1"),
                  ("l0", "<f8"), ("mu", "<f8"), ("lam", "<f8")])
assert _HEADER.itemsize == 40 and _NODE.itemsize == 16 and _BOND.itemsize == 42


def read_binv2(path: str) -> Network:
    """Import a BinV2 network. Its box (``Lx``, ``Ly``) becomes the zero-strain box.

    Raises `NetworkFileError` if the file is truncated or inconsistent, or has a non-zero shear.

    Examples:
        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "short.bin")
        >>> _ = open(path, "wb").write(b"BinV2")
        >>> read_binv2(path)
        Traceback (most recent call last):
        ...
        dnet_jax.io.NetworkFileError: ...short.bin...
    """
    raw = open(path, "rb").read()
    if len(raw) < _HEADER.itemsize:
        raise NetworkFileError(f"{path}: too short for a BinV2 header ({len(raw)} bytes)")
    h = np.frombuffer(raw, _HEADER, count=1)[0]
    n, b = int(h["N"]), int(h["B"])
    expected = _HEADER.itemsize + n * _NODE.itemsize + b * _BOND.itemsize
    if len(raw) != expected:
        raise NetworkFileError(f"{path}: BinV2 size mismatch: header says N={n}, B={b} "
                               f"({expected} bytes), file has {len(raw)} bytes")
    lx, ly, shear = float(h["Lx"]), float(h["Ly"]), float(h["shear"])
    if not (np.isfinite([lx, ly]).all() and lx > 0 and ly > 0):
        raise NetworkFileError(f"{path}: box sides must be finite and > 0, got {lx}, {ly}")
    if shear != 0.0:
        raise NetworkFileError(f"{path}: sheared boxes are not supported (shear = {shear})")
    nodes = np.frombuffer(raw, _NODE, count=n, offset=_HEADER.itemsize)
    bonds = np.frombuffer(raw, _BOND, count=b, offset=_HEADER.itemsize + n * _NODE.itemsize)
    pos = np.stack([nodes["x"] / lx, nodes["y"] / ly], axis=1)
    pairs = np.stack([bonds["i"], bonds["j"]], axis=1).astype(np.int64)
    kind = np.where(bonds["matrix"] == 1, MATRIX, SACRIFICIAL)
    try:
        return validate(make_network(pos, np.diag([lx, ly]), pairs, bonds["l0"], bonds["mu"],
                                     bonds["lam"], kind, intact=bonds["connected"] == 1,
                                     dtype=jnp.float64))
    except ValueError as e:
        raise NetworkFileError(f"{path}: {e}") from e


def write_binv2(path: str, net: Network, positions=None):
    """Export a network (valid entries only) to BinV2, atomically.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "net.bin")
        >>> write_binv2(path, net)
        >>> back = read_binv2(path)
        >>> back.n_bonds, np.asarray(back.box).tolist()
        (1, [[2.0, 0.0], [0.0, 2.0]])
    """
    box = np.asarray(net.box)
    if abs(box[0, 1]) > 0 or abs(box[1, 0]) > 0:
        raise ValueError("BinV2 export needs a rectangular box")
    nv, bv = np.asarray(net.node_valid), np.asarray(net.bond_valid)
    s = np.asarray(net.positions if positions is None else positions)[nv]
    header = np.zeros(1, _HEADER)
    header["N"], header["B"] = nv.sum(), bv.sum()
    header["Lx"], header["Ly"], header["shear"] = box[0, 0], box[1, 1], 0.0
    nodes = np.zeros(int(nv.sum()), _NODE)
    nodes["x"] = np.mod(s[:, 0], 1.0) * box[0, 0]
    nodes["y"] = np.mod(s[:, 1], 1.0) * box[1, 1]
    bonds = np.zeros(int(bv.sum()), _BOND)
    pairs = np.asarray(net.bonds)[bv]
    bonds["i"], bonds["j"] = pairs[:, 0], pairs[:, 1]
    bonds["connected"] = np.asarray(net.intact)[bv]
    bonds["matrix"] = np.asarray(net.kind)[bv] == MATRIX
    for k in ("l0", "mu", "lam"):
        bonds[k] = np.asarray(getattr(net, k))[bv]
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(header.tobytes() + nodes.tobytes() + bonds.tobytes())


# --- LAMMPS ----------------------------------------------------------------------------------

def write_lammps_data(path: str, net: Network, positions=None):
    """Export intact bonds as a LAMMPS data file (``atom_style bond``, ``bond_style harmonic``).

    One bond type per bond with ``K = mu / (2 l0)`` (LAMMPS' harmonic is ``K (r - r0)**2``) and
    ``r0 = l0``; atom type 1 (sacrificial node) or 2 (matrix-only node), mass 1. A 2D run needs
    ``dimension 2`` and ``boundary p p p`` in the input script.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "net.data")
        >>> write_lammps_data(path, net)
        >>> [line for line in open(path).read().splitlines() if line.endswith(("atoms", "bonds"))]
        ['2 atoms', '1 bonds']
    """
    box = np.asarray(net.box)
    if abs(box[0, 1]) > 0 or abs(box[1, 0]) > 0:
        raise ValueError("LAMMPS export needs a rectangular box")
    nv = np.asarray(net.node_valid)
    s = np.mod(np.asarray(net.positions if positions is None else positions)[nv], 1.0)
    r = s * np.diag(box)
    active = np.asarray(net.active)
    pairs = np.asarray(net.bonds)[active]
    l0, mu = np.asarray(net.l0)[active], np.asarray(net.mu)[active]
    types = np.where(np.asarray(net.in_sacrificial)[nv], 1, 2)
    g = lambda x: repr(float(x))  # shortest round-trip decimal
    lines = ["LAMMPS data file written by dnet_jax " + __version__, "",
             f"{len(r)} atoms", f"{len(pairs)} bonds", "2 atom types", f"{len(pairs)} bond types",
             "", f"0.0 {g(box[0, 0])} xlo xhi", f"0.0 {g(box[1, 1])} ylo yhi", "-0.5 0.5 zlo zhi",
             "", "Masses", "", "1 1.0", "2 1.0", "", "Bond Coeffs # harmonic", ""]
    lines += [f"{b + 1} {g(mu[b] / (2 * l0[b]))} {g(l0[b])}" for b in range(len(pairs))]
    lines += ["", "Atoms # bond", ""]
    lines += [f"{i + 1} 1 {types[i]} {g(r[i, 0])} {g(r[i, 1])} 0.0" for i in range(len(r))]
    lines += ["", "Bonds", ""]
    lines += [f"{b + 1} {b + 1} {pairs[b, 0] + 1} {pairs[b, 1] + 1}" for b in range(len(pairs))]
    with atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write("\n".join(lines) + "\n")


# --- any format by extension ------------------------------------------------------------

def read_any(path: str) -> tuple[Network, dict]:
    """Read ``.h5``/``.hdf5`` (native) or ``.bin`` (BinV2) by extension.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import os, tempfile
        >>> path = os.path.join(tempfile.mkdtemp(), "net.bin")
        >>> write_any(path, net)
        >>> back, meta = read_any(path)
        >>> back.n_nodes, back.n_bonds
        (2, 1)
    """
    ext = os.path.splitext(path)[1].lower()
    if not os.path.exists(path):
        raise NetworkFileError(f"{path}: no such file")
    if ext in NATIVE_EXTENSIONS:
        return load_network(path)
    if ext == ".bin":
        return in_spatial_order(read_binv2(path), {"source": "BinV2",
                                                   "path": os.path.abspath(path)})
    raise NetworkFileError(f"{path}: unknown extension {ext!r} (expected .h5, .hdf5 or .bin)")


def write_any(path: str, net: Network, meta: dict | None = None):
    """Write ``.h5`` (native), ``.bin`` (BinV2) or ``.data`` (LAMMPS, export only).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> import os, tempfile
        >>> folder = tempfile.mkdtemp()
        >>> for name in ("net.h5", "net.bin"):
        ...     write_any(os.path.join(folder, name), net)
        >>> back, meta = read_any(os.path.join(folder, "net.bin"))
        >>> back.n_bonds, np.allclose(back.positions, net.positions)
        (1, True)
    """
    ext = os.path.splitext(path)[1].lower()
    meta = meta or {}
    if ext in (".h5", ".hdf5"):
        with atomic_path(path) as tmp:
            with h5py.File(tmp, "w") as f:
                g = f.create_group("network")
                write_network_group(g, net, None, meta.get("report"))
                g.attrs["spec"] = json.dumps(meta.get("spec", {}))
                if "source" in meta:
                    g.attrs["source"] = json.dumps({"source": meta["source"],
                                                    "path": meta.get("path")})
    elif ext == ".bin":
        write_binv2(path, net)
    elif ext == ".data":
        write_lammps_data(path, net)
    else:
        raise ValueError(f"unknown output extension {ext!r} (expected .h5, .bin or .data)")
