"""The Network pytree: padding, stacking, masks, coordination."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax import energy
from dnet_jax.network import MATRIX, SACRIFICIAL, coordination, make_network, pad, stack, unpad


def test_padding_changes_nothing_physical(double_net):
    p = pad(double_net, double_net.n_nodes + 7, double_net.n_bonds + 13)
    s = jnp.concatenate([double_net.positions, jnp.zeros((7, 2))])
    box = energy.strained_box(double_net.box, 0.02)
    s = s + 1e-3 * jax.random.normal(jax.random.PRNGKey(1), s.shape)
    e0 = energy.total_energy(double_net, s[:-7], box)
    np.testing.assert_allclose(energy.total_energy(p, s, box), e0, rtol=1e-14)
    f = energy.real_forces(p, s, box)
    np.testing.assert_allclose(f[:-7], energy.real_forces(double_net, s[:-7], box), atol=1e-15)
    assert float(jnp.max(jnp.abs(f[-7:]))) == 0.0
    st = energy.stress(p, s, box)["total"]
    np.testing.assert_allclose(st, energy.stress(double_net, s[:-7], box)["total"], rtol=1e-13)
    back = unpad(p)
    for f_ in ("positions", "bonds", "l0", "intact", "in_sacrificial"):
        assert np.array_equal(np.asarray(getattr(back, f_)), np.asarray(getattr(double_net, f_)))
    assert coordination(p) == coordination(double_net)


def test_stack_gives_leading_batch_axis(double_net, sacrificial_net):
    st = stack([double_net, sacrificial_net])
    assert st.positions.shape == (2, double_net.n_nodes, 2)
    assert st.bonds.shape == (2, double_net.n_bonds, 2)
    assert int(st.node_valid[1].sum()) == sacrificial_net.n_nodes
    assert int(st.bond_valid[1].sum()) == sacrificial_net.n_bonds


def test_masks_and_kinds(double_net):
    assert double_net.only_kind(SACRIFICIAL).active.sum() == (double_net.kind == SACRIFICIAL).sum()
    assert double_net.only_kind(MATRIX).active.sum() == (double_net.kind == MATRIX).sum()
    broken = double_net.with_intact(double_net.intact.at[0].set(False))
    assert broken.intact.shape == double_net.intact.shape and not bool(broken.intact[0])
    assert bool(double_net.intact[0])  # immutable: the original is unchanged


def test_coordination_counts_by_hand():
    # 4 nodes, a square of sacrificial bonds plus one matrix diagonal
    pos = np.array([[0.1, 0.1], [0.4, 0.1], [0.4, 0.4], [0.1, 0.4]])
    bonds = np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2]])
    kind = np.array([0, 0, 0, 0, 1])
    net = make_network(pos, 10 * np.eye(2), bonds, 1.0, 1.0, 0.5, kind, dtype=jnp.float64)
    c = coordination(net)
    assert c["z_s"] == 2.0 and c["rattlers_s"] == 4 and c["n_nodes_s"] == 4
    assert c["n_nodes_m"] == 2 and c["z_m"] == 1.0  # matrix nodes: those touched by matrix bonds


def test_make_network_rejects_bad_input():
    pos = np.zeros((3, 2))
    with pytest.raises(ValueError, match="endpoints"):
        make_network(pos, np.eye(2), [[0, 5]], 1.0, 1.0, 0.5, 0)
    with pytest.raises(ValueError, match="mu"):
        make_network(pos, np.eye(2), [[0, 1]], 1.0, -1.0, 0.5, 0)
    with pytest.raises(ValueError, match="kind"):
        make_network(pos, np.eye(2), [[0, 1]], 1.0, 1.0, 0.5, 3)
