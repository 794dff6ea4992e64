"""Network generation: determinism, stress-free start, pinning, dilution, input checks."""

from types import SimpleNamespace

import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import energy, generate
from dnet_jax.network import MATRIX, SACRIFICIAL, coordination
from dnet_jax.topology import BOND_FIELDS, NODE_FIELDS, renumber_arrays, spatial_order

from conftest import SMALL

FIELDS = ("positions", "box", "bonds", "l0", "mu", "lam", "kind", "intact", "in_sacrificial",
          "in_matrix")


EXACT = ("box", "bonds", "mu", "lam", "kind", "intact", "in_sacrificial", "in_matrix")


def test_same_seed_gives_the_stored_networks(double_built, double_net, sacrificial_net):
    """Seed 11 gives the networks stored in dnet_jax/data (`toy`; the other tests' fixtures):
    the same bonds, kinds and parameters exactly, positions and rest lengths to 1e-12 (box
    side 6.6). Bit for bit holds on one machine (test_determinism.py); the files were written on an
    Intel Xeon, and XLA's kernels for another CPU round differently (7.8e-16 in positions on
    an AMD EPYC)."""
    single = generate.build(generate.NetworkSpec(network="single-s", seed=11, **SMALL))[0]
    for again, stored in ((double_built[0], double_net), (single, sacrificial_net)):
        for f in EXACT:
            assert np.array_equal(np.asarray(getattr(again, f)), np.asarray(getattr(stored, f))), f
        for f in ("positions", "l0"):
            np.testing.assert_allclose(np.asarray(getattr(again, f)),
                                       np.asarray(getattr(stored, f)), rtol=0, atol=1e-12)


def test_bond_parameters_do_not_enter_the_geometry(double_built):
    """The stored double network with other bond parameters set afterwards is, bit for bit,
    the network generated with them: sweeps over mu_m, lam_m (and mu_s, lam_s) share a
    packing. (The same size as the fixture, so its packings' compiled code serves.)"""
    spec = generate.NetworkSpec(network="double", seed=11, **{**SMALL, "mu_m": 0.5,
                                                              "lam_m": 1.5, "lam_s": 0.4})
    again = generate.build(spec)[0]
    shared = generate.with_bond_parameters(double_built[0], spec)
    for f in FIELDS:
        assert np.array_equal(np.asarray(getattr(again, f)), np.asarray(getattr(shared, f))), f
    for kind, mu, lam in ((MATRIX, 0.5, 1.5), (SACRIFICIAL, 1.0, 0.4)):
        assert set(np.asarray(shared.mu[shared.kind == kind]).tolist()) == {mu}
        assert set(np.asarray(shared.lam[shared.kind == kind]).tolist()) == {lam}


@pytest.mark.slow
def test_different_seed_differs(double_net):
    other = generate.build(generate.NetworkSpec(network="double", seed=12, **SMALL))[0]
    assert not np.array_equal(np.asarray(other.positions[:10]),
                              np.asarray(double_net.positions[:10]))


def test_sizes_radii_and_effective_M(double_built):
    net, rep = double_built
    n_s, n_m = rep["N_S"], rep["N_M"]
    assert n_s == 2 * round(400 / 9 / 2) == 44 and n_m == 400
    np.testing.assert_allclose(rep["L"], np.sqrt(n_s))
    # area fraction exactly 1 for both packings
    for n, r in ((n_s, rep["R_s"]), (n_m, rep["R_m"])):
        np.testing.assert_allclose(n / 2 * np.pi * r**2 * (1 + 1.4**2), rep["L"] ** 2, rtol=1e-14)
    np.testing.assert_allclose(rep["M_effective"], rep["R_s"] / rep["R_m"], rtol=1e-14)
    assert rep["sacrificial_packing"]["max_force"] < 1e-10
    assert rep["matrix_packing"]["max_force"] < 1e-10
    assert net.n_nodes == n_m
    assert int(net.in_sacrificial.sum()) == n_s and bool(net.in_matrix.all())


def test_stress_free_start_and_kinds(double_net):
    s = energy.bond_strains(double_net, double_net.positions, double_net.box)
    assert float(jnp.max(jnp.abs(s))) < 1e-12
    kind = np.asarray(double_net.kind)
    bonds = np.asarray(double_net.bonds)
    # sacrificial bonds join sacrificial nodes only; parameters follow the kind
    assert np.all(bonds[kind == SACRIFICIAL] < 44)
    np.testing.assert_array_equal(np.asarray(double_net.mu)[kind == MATRIX], 0.2)
    np.testing.assert_array_equal(np.asarray(double_net.lam)[kind == SACRIFICIAL], 0.5)
    # no duplicate bonds, no self bonds
    assert len({tuple(b) for b in bonds[kind == MATRIX]}) == int((kind == MATRIX).sum())
    assert np.all(bonds[:, 0] != bonds[:, 1])


def test_sacrificial_nodes_are_pinned_exactly(double_net, sacrificial_net):
    """The double network's sacrificial part is the single sacrificial network of that seed."""
    np.testing.assert_array_equal(np.asarray(double_net.positions[:44]),
                                  np.asarray(sacrificial_net.positions))
    sel = np.asarray(double_net.kind) == SACRIFICIAL
    np.testing.assert_array_equal(np.asarray(double_net.bonds)[sel],
                                  np.asarray(sacrificial_net.bonds))


def test_coordination_is_plausible(double_net):
    c = coordination(double_net)
    # paper: z_s = 5.42, z_m = 5.33 (at unstated M); far above isostatic 4
    assert 4.5 < c["z_s"] < 6.0 and 4.5 < c["z_m"] < 6.0


def test_single_matrix_network():
    net, rep = generate.build(generate.NetworkSpec(network="single-m", seed=3, **SMALL))
    assert net.n_nodes == 400 and bool(jnp.all(net.kind == MATRIX))
    assert not bool(net.in_sacrificial.any())
    np.testing.assert_allclose(np.asarray(net.box), rep["L"] * np.eye(2))


def test_double_networks_own_matrix_alone(double_built):
    """``double-m`` is the double network of the same seed without its sacrificial bonds: the
    same nodes and the same matrix bonds exactly (undiluted and diluted), no sacrificial
    member, so its failure is the double network's own matrix's (`eps*_D / eps*_M`)."""
    for z_m in (None, 3.5):
        spec = dict(seed=11, z_m=z_m, **SMALL)
        double = double_built[0] if z_m is None else generate.build(
            generate.NetworkSpec(network="double", **spec))[0]
        own = generate.build(generate.NetworkSpec(network="double-m", **spec))[0]
        m = np.asarray(double.kind) == MATRIX
        assert bool(jnp.all(own.kind == MATRIX)) and not bool(own.in_sacrificial.any())
        # numbered along the Morton curve without the double network's sacrificial block
        # first: the double network's matrix alone, renumbered so, is it exactly
        arrays = {f: np.asarray(getattr(double, f)) for f in (*NODE_FIELDS, *BOND_FIELDS,
                                                               "bonds", "box")}
        arrays = {k: (v[m] if k in BOND_FIELDS or k == "bonds" else v)
                  for k, v in arrays.items()}
        arrays["in_sacrificial"] = np.zeros_like(arrays["in_sacrificial"])
        mine = renumber_arrays(arrays, *spatial_order(SimpleNamespace(**arrays)))
        for f in ("positions", "bonds", "l0", "mu", "lam"):
            np.testing.assert_array_equal(np.asarray(getattr(own, f)), mine[f], err_msg=f)


def test_dilution_hits_target_exactly_and_is_seeded(double_net):
    spec = generate.NetworkSpec(network="double", seed=11, z_m=3.5, **SMALL)
    net = generate.build(spec)[0]
    c = coordination(net)
    assert int((net.kind == MATRIX).sum()) == round(3.5 * 400 / 2)
    assert abs(c["z_m"] - 3.5) < 1e-12
    # sacrificial part untouched; the kept matrix bonds are a subset of the undiluted ones
    full = {tuple(b) for b in np.asarray(double_net.bonds)}
    assert {tuple(b) for b in np.asarray(net.bonds)} <= full
    again = generate.build(spec)[0]
    np.testing.assert_array_equal(np.asarray(again.bonds), np.asarray(net.bonds))


def test_denser_matrix_packing_raises_z_m(double_net):
    """phi_m = 1.05: larger matrix disks in the same box overlap more (z_m up by about 0.2 at
    M = 3, docs/coordination.md); the sacrificial network is untouched."""
    net = generate.build(generate.NetworkSpec(network="double", seed=11, phi_m=1.05,
                                              **SMALL))[0]
    dz = coordination(net)["z_m"] - coordination(double_net)["z_m"]
    assert 0.05 < dz < 0.5
    sel = np.asarray(net.kind) == SACRIFICIAL
    np.testing.assert_array_equal(np.asarray(net.bonds)[sel],
                                  np.asarray(double_net.bonds)[np.asarray(double_net.kind)
                                                               == SACRIFICIAL])


def test_ids_of_default_specs_did_not_change():
    """phi_m is left out of a saved spec at its default: a sweep point's id (a hash of its spec)
    is what it was before the field existed (the literal: computed by the code before)."""
    from dnet_jax.io.hdf5 import spec_dict
    from dnet_jax.sweep.grid import geometry_id, point_id

    d = spec_dict(generate.NetworkSpec(n_matrix=400, seed=3))
    assert "phi_m" not in d
    assert (point_id(d, {"d_eps": 1e-3}), geometry_id(d)) == ("940907ff01fc", "25c61688475f")
    assert generate.NetworkSpec(**spec_dict(generate.NetworkSpec(phi_m=1.05))).phi_m == 1.05


@pytest.mark.parametrize("kwargs, word", [
    (dict(M=1.0), "M must"), (dict(M=float("nan")), "M must"), (dict(mu_m=-0.1), "mu_m"),
    (dict(lam_s=0.0), "lam_s"), (dict(n_matrix=100, M=3.0), "n_matrix"),
    (dict(network="triple"), "network"), (dict(seed=-1), "seed"), (dict(z_m=-1.0), "z_m"),
    (dict(phi_m=0.5), "phi_m"), (dict(network="single-s", phi_m=1.05), "phi_m"),
])
def test_bad_input_names_the_parameter(kwargs, word):
    with pytest.raises(ValueError, match=word):
        generate.NetworkSpec(**kwargs)


@pytest.mark.slow
def test_M_just_above_one_is_allowed():
    """1 < M < sqrt(2) gives N_S > N_M / 2: still a valid double network."""
    net, rep = generate.build(generate.NetworkSpec(network="double", n_matrix=400, M=1.2, seed=1))
    assert rep["N_S"] == 278 and net.n_nodes == 400
    assert int((net.kind == SACRIFICIAL).sum()) > 0 and int((net.kind == MATRIX).sum()) > 0


def test_a_rectangular_box_packs_like_the_square():
    """``aspect = 4``: a 16 x 4 box of the same area (N_S = 64), packings relaxed to the same
    tolerance, the same coordination as the square to a few per cent (finite-size noise of
    576 disks), every bond well inside half the height (its fixed image is unambiguous); the
    square's spec saves no ``aspect`` (files and sweep point ids unchanged)."""
    import numpy as np

    from dnet_jax.generate import NetworkSpec, build
    from dnet_jax.io import spec_dict

    square, _ = build(NetworkSpec(n_matrix=576, seed=2))
    strip, report = build(NetworkSpec(n_matrix=576, seed=2, aspect=4.0))
    np.testing.assert_allclose(np.asarray(strip.box), np.diag([16.0, 4.0]))
    assert report["sacrificial_packing"]["max_force"] < 1e-10
    assert report["matrix_packing"]["max_force"] < 1e-10
    z = lambda net, kind: 2 * int(np.sum(np.asarray(net.kind) == kind)) / (
        64 if kind == 0 else 576)
    for kind in (0, 1):
        assert abs(z(strip, kind) / z(square, kind) - 1) < 0.05
    assert float(np.max(np.asarray(strip.l0))) < 0.4 * 4.0
    assert "aspect" not in spec_dict(NetworkSpec(n_matrix=576))
    assert spec_dict(NetworkSpec(n_matrix=576, aspect=4.0))["aspect"] == 4.0
