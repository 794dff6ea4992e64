"""Networks with wrong contents are refused on load, naming the file, the field and the first
offending index: a well-formed HDF5 or BinV2 file whose arrays say something impossible (NaN
positions, bond indices out of range, non-positive rest lengths or stiffnesses, self and
duplicate bonds, mismatched lengths, wrong dtypes, a missing dataset, an unknown schema)."""

import shutil

import h5py
import numpy as np
import pytest

from dnet_jax import io, network
from dnet_jax.cli import main

from conftest import NETWORK_FILES


def test_generated_and_stored_networks_are_valid(double_net, sacrificial_net):
    assert network.validate(double_net) is double_net
    network.validate(sacrificial_net)
    io.load_network(NETWORK_FILES["double"])  # validated on load


def _set(field, value):
    def edit(g):
        v = g[field][()]
        v = value(v) if callable(value) else value
        del g[field]
        g[field] = v
    return edit


def _pair_of(g):  # a matrix bond's nodes, to join them again
    k = int(np.flatnonzero(g["kind"][()] == 1)[0])
    return k, g["bonds"][k]


def _edit_bonds(g, row, pair):
    v = g["bonds"][()]
    v[row] = pair
    del g["bonds"]
    g["bonds"] = v


H5_CASES = {
    "nan position": (lambda g: _set("positions", lambda v: np.where(np.arange(len(v))[:, None] == 5, np.nan, v))(g), "positions", "index 5"),  # noqa: E501
    "outside the box": (_set("positions", lambda v: v + np.where(np.arange(len(v))[:, None] == 7, 2.0, 0.0)), "positions", "index 7"),  # noqa: E501
    "index out of range": (lambda g: _edit_bonds(g, 3, [0, 10**6]), "bonds", "index 3"),
    "self bond": (lambda g: _edit_bonds(g, 4, [9, 9]), "bonds", "index 4"),
    "negative l0": (_set("l0", lambda v: np.where(np.arange(len(v)) == 2, -1.0, v)), "l0", "index 2"),  # noqa: E501
    "zero mu": (_set("mu", lambda v: np.where(np.arange(len(v)) == 6, 0.0, v)), "mu", "index 6"),
    "inf lam": (_set("lam", lambda v: np.where(np.arange(len(v)) == 1, np.inf, v)), "lam", "index 1"),  # noqa: E501
    "bad kind": (_set("kind", lambda v: np.where(np.arange(len(v)) == 8, 5, v)), "kind", "index 8"),  # noqa: E501
    "short l0": (_set("l0", lambda v: v[:-1]), "l0", "shape"),
    "float bonds": (_set("bonds", lambda v: v.astype(float)), "bonds", "dtype"),
    "box of zero area": (_set("box", np.zeros((2, 2))), "box", "positive area"),
    "missing dataset": (lambda g: g.__delitem__("mu"), "lacks", "mu"),
    "unknown schema": (lambda g: g.attrs.__setitem__("schema", "dnet_jax.network/99"), "schema", "99"),  # noqa: E501
}


@pytest.mark.parametrize("case", list(H5_CASES))
def test_hdf5_with_wrong_contents_is_refused(case, tmp_path, capsys):
    edit, field, where = H5_CASES[case]
    path = tmp_path / "bad.h5"
    shutil.copy(NETWORK_FILES["double"], path)
    with h5py.File(path, "a") as f:
        edit(f["network"])
    with pytest.raises(io.NetworkFileError) as e:
        io.load_network(str(path))
    msg = str(e.value)
    assert str(path) in msg and field in msg and where in msg, msg
    assert main(["info", str(path)]) == 2  # the CLI: one line, exit 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and str(path) in err


def test_duplicate_bond_of_one_kind_is_refused_of_two_kinds_kept(tmp_path):
    path = tmp_path / "dup.h5"
    shutil.copy(NETWORK_FILES["double"], path)
    with h5py.File(path, "a") as f:
        g = f["network"]
        k, pair = _pair_of(g)
        s = int(np.flatnonzero(g["kind"][()] == 0)[0])
        _edit_bonds(g, s, pair[::-1])  # a sacrificial bond on a matrix bond's nodes: allowed
    io.load_network(str(path))
    with h5py.File(path, "a") as f:
        g = f["network"]
        m2 = int(np.flatnonzero(g["kind"][()] == 1)[1])
        _edit_bonds(g, m2, pair)  # a second matrix bond on them: refused
    with pytest.raises(io.NetworkFileError, match=rf"bond {m2} joins nodes .* again \(bond {k}"):
        io.load_network(str(path))


@pytest.mark.parametrize("case", ["nan position", "self bond", "duplicate", "negative l0"])
def test_binv2_with_wrong_contents_is_refused(case, tmp_path, double_net):
    path = tmp_path / "net.bin"
    io.write_binv2(str(path), double_net)
    raw = bytearray(path.read_bytes())
    n = int(np.frombuffer(raw, io._HEADER, count=1)[0]["N"])
    nodes = np.frombuffer(raw, io._NODE, count=n, offset=io._HEADER.itemsize)
    off = io._HEADER.itemsize + n * io._NODE.itemsize
    bonds = np.frombuffer(raw, io._BOND, offset=off)
    nodes, bonds = nodes.copy(), bonds.copy()
    if case == "nan position":
        nodes["x"][3] = np.nan
    elif case == "self bond":
        bonds["j"][2] = bonds["i"][2]
    elif case == "duplicate":
        bonds[1] = bonds[0]
    else:
        bonds["l0"][4] = -0.5
    path.write_bytes(bytes(raw[:io._HEADER.itemsize]) + nodes.tobytes() + bonds.tobytes())
    with pytest.raises(io.NetworkFileError, match=str(path)):
        io.read_binv2(str(path))
