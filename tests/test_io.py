"""HDF5 round trip, BinV2 import/export, LAMMPS export and bad files."""

import h5py
import numpy as np
import pytest

from dnet_jax import io, response
from dnet_jax.network import MATRIX

FIELDS = ("positions", "box", "bonds", "l0", "mu", "lam", "kind", "intact", "bond_valid",
          "node_valid", "in_sacrificial", "in_matrix")


def test_hdf5_round_trip_is_bit_exact(tmp_path, double_built):
    net, rep = double_built
    net = net.with_intact(net.intact.at[3].set(False))
    from dnet_jax.generate import NetworkSpec
    spec = NetworkSpec(network="double", n_matrix=400, M=3.0, seed=11)
    p = tmp_path / "net.h5"
    io.save_network(str(p), net, spec, rep)
    back, meta = io.load_network(str(p))
    for f in FIELDS:
        a, b = np.asarray(getattr(net, f)), np.asarray(getattr(back, f))
        assert a.dtype == b.dtype and np.array_equal(a, b), f
    assert meta["schema"] == io.SCHEMA and meta["spec"]["seed"] == 11
    assert meta["report"]["N_S"] == rep["N_S"] and "dnet_jax_version" in meta


def test_truncated_and_foreign_files_give_clear_errors(tmp_path, double_net):
    p = tmp_path / "net.h5"
    io.save_network(str(p), double_net)
    raw = p.read_bytes()
    (tmp_path / "cut.h5").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(io.NetworkFileError, match="not a readable"):
        io.load_network(str(tmp_path / "cut.h5"))
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(io.NetworkFileError, match="no /network"):
        io.load_network(str(tmp_path / "other.h5"))
    (tmp_path / "text.h5").write_text("hello")
    with pytest.raises(io.NetworkFileError):
        io.load_network(str(tmp_path / "text.h5"))


def test_failed_write_leaves_no_file(tmp_path, double_net):
    p = tmp_path / "bad.h5"
    with pytest.raises(Exception):
        io.save_network(str(p), double_net, spec=object())  # not serialisable
    assert not p.exists() and not list(tmp_path.iterdir())


def test_binv2_layout_and_round_trip(tmp_path, double_net):
    net = double_net.with_intact(double_net.intact.at[7].set(False))
    p = tmp_path / "net.bin"
    io.write_binv2(str(p), net)
    n, b = net.n_nodes, net.n_bonds
    raw = p.read_bytes()
    assert len(raw) == 40 + 16 * n + 42 * b
    hdr = np.frombuffer(raw[:16], "<u8")
    assert tuple(hdr) == (n, b)
    lx, ly, shear = np.frombuffer(raw[16:40], "<f8")
    assert lx == ly == float(net.box[0, 0]) and shear == 0.0
    first = raw[40 + 16 * n: 40 + 16 * n + 42]
    i, j = np.frombuffer(first[:16], "<u8")
    assert (i, j) == tuple(np.asarray(net.bonds[0]))
    assert first[16] == 1 and first[17] == int(net.kind[0] == MATRIX)
    np.testing.assert_array_equal(np.frombuffer(first[18:], "<f8"),
                                  [net.l0[0], net.mu[0], net.lam[0]])
    back = io.read_binv2(str(p))
    for f in ("bonds", "l0", "mu", "lam", "kind", "intact", "in_sacrificial"):
        np.testing.assert_array_equal(np.asarray(getattr(back, f)), np.asarray(getattr(net, f)))
    np.testing.assert_allclose(back.positions, net.positions, rtol=0, atol=1e-15)
    m0, m1 = response.moduli_jit(net), response.moduli_jit(back)
    np.testing.assert_allclose(m1.G, m0.G, rtol=1e-10)


def test_binv2_bad_files(tmp_path, double_net):
    p = tmp_path / "net.bin"
    io.write_binv2(str(p), double_net)
    raw = p.read_bytes()
    (tmp_path / "cut.bin").write_bytes(raw[:-5])
    with pytest.raises(io.NetworkFileError, match="size mismatch"):
        io.read_binv2(str(tmp_path / "cut.bin"))
    (tmp_path / "tiny.bin").write_bytes(raw[:10])
    with pytest.raises(io.NetworkFileError, match="too short"):
        io.read_binv2(str(tmp_path / "tiny.bin"))


def test_lammps_export(tmp_path, double_net):
    net = double_net.with_intact(double_net.intact.at[0].set(False))
    p = tmp_path / "net.data"
    io.write_lammps_data(str(p), net)
    text = p.read_text().splitlines()
    n_bonds = int(net.active.sum())
    assert f"{net.n_nodes} atoms" in text and f"{n_bonds} bonds" in text
    coeffs = text[text.index("Bond Coeffs # harmonic") + 2:][:n_bonds]
    k, r0 = map(float, coeffs[0].split()[1:])
    active = np.flatnonzero(np.asarray(net.active))
    np.testing.assert_allclose(k, float(net.mu[active[0]] / (2 * net.l0[active[0]])), rtol=1e-15)
    np.testing.assert_allclose(r0, float(net.l0[active[0]]), rtol=1e-15)
    bonds = text[text.index("Bonds") + 2:]
    assert len(bonds) == n_bonds
    assert bonds[0].split()[2:] == [str(int(x) + 1) for x in np.asarray(net.bonds[active[0]])]


def test_a_write_that_fails_midway_leaves_the_old_file(tmp_path):
    """A network written over an existing file when the file-size limit is hit midway
    (RLIMIT_FSIZE, as on a full disk; set for this call only): the write fails with an
    OSError, the old file is intact and no temporary file is left."""
    import os
    import resource
    import shutil
    import signal

    from conftest import NETWORK_FILES

    path = tmp_path / "net.h5"
    shutil.copy(NETWORK_FILES["single-s"], path)
    before = path.read_bytes()
    net, _ = io.load_network(NETWORK_FILES["double"])
    limits = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a failed write, not a kill
    try:
        resource.setrlimit(resource.RLIMIT_FSIZE, (20000, limits[1]))
        with pytest.raises(OSError):
            io.save_network(str(path), net)
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, limits)
        signal.signal(signal.SIGXFSZ, handler)
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["net.h5"]
