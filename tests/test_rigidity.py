"""Rigidity (`dnet_jax.analysis.rigidity`): the load-bearing modulus against an independent
relaxation
and a cut across the box; rigid clusters on cases worked out by hand (a bowtie, a periodic
triangular lattice and its floppy remains), each cluster rigid on its own and maximal (the
union of two clusters that meet is two), and the relation between the two tests on randomly
damaged networks: load-bearing implies a rigid cluster across the box, not the converse."""

import numpy as np
import pytest

from dnet_jax.analysis.observables import percolates
from dnet_jax.energy import stress_yy
from dnet_jax.network import SACRIFICIAL, make_network, reference_separations
from dnet_jax.minimise.fire import FireSettings, relax_jit
from dnet_jax.analysis.rigid_clusters import rigid_clusters
from dnet_jax.analysis.rigidity import load_bearing


def test_load_bearing_is_the_uniaxial_modulus_of_a_relaxed_stretch(sacrificial_net):
    """The least-squares modulus equals Sigma_yy / eps of the network relaxed (by FIRE,
    another path: energy minimisation of the full nonlinear springs) in a box stretched by
    eps = 1e-5 along y with x fixed: to 1e-4 relative (the nonlinear correction is O(eps);
    FIRE's residual rms force 1e-12 moves Sigma by far less)."""
    g = load_bearing(sacrificial_net)
    eps = 1e-5
    box = np.diag([1.0, 1.0 + eps]) @ np.asarray(sacrificial_net.box)
    res = relax_jit(sacrificial_net, box, None, FireSettings(force_tol=1e-12))
    assert bool(res.converged)
    sigma = float(stress_yy(sacrificial_net, res.positions, box)[0])
    assert g > 0.1
    assert sigma / eps == pytest.approx(g, rel=1e-4)


def test_a_cut_across_the_box_leaves_no_load_bearing_path(sacrificial_net):
    """Every sacrificial bond that crosses the line y = 1/2 (in fractional zero-strain
    positions) cut: no path is left along y, by connectivity or by rigidity; the same cut
    along x leaves the modulus along y > 0 (the remaining strip along x does not matter)."""
    s = np.asarray(sacrificial_net.positions)
    b = np.asarray(sacrificial_net.bonds)
    d = np.asarray(reference_separations(sacrificial_net))

    def crossing(axis):
        a = s[b[:, 0], axis]
        return ((a < 0.5) & (a + d[:, axis] >= 0.5)) | ((a >= 0.5) & (a + d[:, axis] < 0.5))

    cut_y = np.asarray(sacrificial_net.intact) & ~crossing(1)
    assert not percolates(sacrificial_net.with_intact(cut_y))
    assert load_bearing(sacrificial_net, cut_y) == 0.0
    cut_x = np.asarray(sacrificial_net.intact) & ~crossing(0)
    assert load_bearing(sacrificial_net, cut_x) > 0.0


def _damaged(net, fraction, seed):
    """``net``'s intact mask with ``fraction`` of its bonds cut at random (seeded)."""
    rng = np.random.default_rng(seed)
    intact = np.ones(net.n_bonds, bool)
    intact[rng.choice(net.n_bonds, int(fraction * net.n_bonds), replace=False)] = False
    return intact


def test_bowtie_is_two_clusters_joined_by_a_hinge():
    """Two triangles that share one node (in a box far larger than them): two rigid clusters
    of three bonds; floppy beyond the translations: the hinge and the rotation (10 degrees of
    freedom, 6 independent bonds, 2 translations); no redundant bond; it wraps nothing."""
    pos = np.array([[0.3, 0.3], [0.4, 0.3], [0.35, 0.38], [0.5, 0.32], [0.45, 0.4]])
    net = make_network(pos, 10.0 * np.eye(2), [[0, 1], [1, 2], [2, 0], [1, 3], [3, 4], [4, 1]],
                       l0=1.0, mu=1.0, lam=0.5, kind=0)
    rc = rigid_clusters(net)
    assert rc.sizes.tolist() == [3, 3]
    assert sorted(rc.label.tolist()) == [0, 0, 0, 1, 1, 1]
    assert rc.label[0] == rc.label[1] == rc.label[2] != rc.label[3]
    assert (rc.n_floppy, rc.n_self_stress) == (2, 0)
    assert not rc.wraps.any()


def test_triangular_lattice_is_one_cluster_until_its_diagonals_go(lattice):
    """The periodic triangular lattice (16 nodes, 48 bonds, z = 6): one rigid cluster that
    wraps both ways, 18 self-stresses (48 - (32 - 2)), no floppy mode; it bears load. With
    every bond of one diagonal direction cut it is a sheared square lattice of straight lines
    (rigid to first order along themselves, the non-generic case) crossing at hinges: 4 rows
    of 4 bonds, which wrap x, and 2 slanted lines of 8 (each row shifts them by half a
    spacing: they close after two turns in y), which wrap both ways and bear the load along
    y; 6 self-stresses (one per line) and 4 floppy modes (32 bonds, rank 26, 2 translations;
    the shears at the hinges)."""
    rc = rigid_clusters(lattice)
    assert rc.sizes.tolist() == [48]
    assert rc.wraps.tolist() == [[True, True]]
    assert (rc.n_self_stress, rc.n_floppy) == (18, 0)
    assert rc.margin == np.inf
    assert load_bearing(lattice) > 0
    d = np.asarray(reference_separations(lattice))
    keep = ~((d[:, 0] * d[:, 1] > 1e-12))         # cut the bonds of one diagonal direction
    rc = rigid_clusters(lattice, keep)
    assert int(keep.sum()) == 32
    assert rc.sizes.tolist() == [8, 8, 4, 4, 4, 4]
    assert rc.wraps.tolist() == [[True, True]] * 2 + [[True, False]] * 4
    assert (rc.n_self_stress, rc.n_floppy) == (6, 4)
    assert load_bearing(lattice, keep) > 0


def test_clusters_partition_the_bonds_and_each_is_rigid_and_maximal(sacrificial_net):
    """On the stored sacrificial network with 35 % of its bonds cut at random (4 seeds): the
    clusters partition the intact bonds; each one of two bonds or more, alone, is one rigid
    cluster again (a second decomposition, of a smaller matrix); two clusters that share a
    node, together, are still two (maximality); and free and fixed pairs are told apart by
    a factor of at least 1e4 (the margin: free pairs at 1e-4 and up, fixed ones at roundoff,
    1e-15)."""
    bonds = np.asarray(sacrificial_net.bonds)
    for seed in range(4):
        intact = _damaged(sacrificial_net, 0.35, seed)
        rc = rigid_clusters(sacrificial_net, intact)
        assert rc.sizes.sum() == intact.sum()
        assert np.all((rc.label >= 0) == intact)
        assert rc.margin > 1e4
        for c in np.flatnonzero(rc.sizes >= 2):
            alone = rigid_clusters(sacrificial_net, rc.label == c)
            assert alone.sizes.tolist() == [rc.sizes[c]]
        pairs = 0
        for a in range(rc.sizes.size):
            for c in range(a + 1, rc.sizes.size):
                if np.intersect1d(bonds[rc.label == a], bonds[rc.label == c]).size:
                    both = rigid_clusters(sacrificial_net, (rc.label == a) | (rc.label == c))
                    assert sorted(both.sizes.tolist()) == sorted([rc.sizes[a], rc.sizes[c]])
                    pairs += 1
        assert pairs > 0


def test_load_bearing_needs_a_rigid_cluster_across_but_not_conversely(sacrificial_net):
    """30 random damage states at each of 10 % to 50 % cut: wherever the bonds bear load
    along y, a rigid cluster wraps the box along y and there is a state of self-stress; at
    30 % cut some states have a rigid cluster across y that bears nothing (isostatic with the
    box held fixed: it follows a change of the box's height), so the two tests differ."""
    differ = 0
    for fraction in (0.1, 0.2, 0.3, 0.4, 0.5):
        for seed in range(30):
            intact = _damaged(sacrificial_net, fraction, seed)
            rc, g = rigid_clusters(sacrificial_net, intact), load_bearing(sacrificial_net, intact)
            if g > 0:
                assert rc.spans_y and rc.n_self_stress > 0
            differ += rc.spans_y and g == 0
            if not rc.spans_y:
                # nothing rigid across y: the connectivity test may still say it percolates
                assert g == 0
    assert differ > 0


def _dense_modulus(net, intact):
    """The uniaxial modulus by a dense SVD least-squares solve of the same problem, as
    `load_bearing` states it, and its relaxed energy over the affine one."""
    from dnet_jax.analysis import rigidity

    sel = rigidity.selected_bonds(net, intact, SACRIFICIAL)
    k = np.asarray(net.mu)[sel] / np.asarray(net.l0)[sel]
    a, d, used = rigidity.compatibility_matrix(net, sel, np.sqrt(k))
    b = np.sqrt(k) * d[:, 1] ** 2 / np.linalg.norm(d, axis=1)
    dense = rigidity.dense_columns(a, used)
    e = b - dense @ np.linalg.lstsq(dense, b, rcond=None)[0]
    return np.sum(e**2) / abs(np.linalg.det(np.asarray(net.box))), np.sum(e**2) / np.sum(b**2)


def test_the_sparse_and_the_dense_solve_give_one_modulus(sacrificial_net, monkeypatch):
    """The modulus by the sparse solve alone (``CONFIRM = 0``: no dense check) against a
    dense SVD solve on 40 randomly damaged states of the stored sacrificial network: both
    floppy (the dense one below 1e-12 of the affine energy, the sparse one at round-off,
    below 1e-18: far under ``FLOPPY``) or equal to 1e-8 relative (the refinement solves the
    normal equations to 1e-12; the softest load-bearing state here is at 1e-3 of its affine
    energy)."""
    from dnet_jax.analysis import rigidity

    monkeypatch.setattr(rigidity, "CONFIRM", 0.0)
    both = 0
    for seed in range(40):
        intact = _damaged(sacrificial_net, 0.1 + 0.01 * seed, seed)
        g_sparse = load_bearing(sacrificial_net, intact)
        g_dense, ratio = _dense_modulus(sacrificial_net, intact)
        if ratio < 1e-12:
            assert g_sparse == 0.0
            monkeypatch.setattr(rigidity, "FLOPPY", 1e-18)
            assert load_bearing(sacrificial_net, intact) == 0.0
            monkeypatch.setattr(rigidity, "FLOPPY", 1e-10)
        else:
            assert ratio > 1e-4
            assert g_sparse == pytest.approx(g_dense, rel=1e-8)
            both += 1
    assert 0 < both < 40


def test_too_many_nodes_names_the_limit(sacrificial_net):
    with pytest.raises(ValueError, match="max_nodes = 10"):
        rigid_clusters(sacrificial_net, max_nodes=10)
