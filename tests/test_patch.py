"""Cascade rounds relaxed in a patch first (`breaking.patch`): the quasistatic rule's breaks,
fewer full relaxations, and the settings checked."""

import jax
import numpy as np
import pytest

from dnet_jax import energy
from dnet_jax.breaking import quasistatic_cascade
from dnet_jax.breaking.patch import patch_cascade
from dnet_jax.minimise import FireSettings
from dnet_jax.scenes import StretchProtocol

FIRE = FireSettings(force_tol=1e-8)


@pytest.fixture(scope="module")
def cascading(double_net):
    """The stored double network relaxed at eps = 1.0; a jump from there to 1.05 starts a
    cascade of 34 rounds (the same state for every test here)."""
    box = energy.strained_box(double_net.box, 1.05)
    start = jax.jit(FIRE.relax)(double_net, energy.strained_box(double_net.box, 1.0))
    return double_net, box, start.positions


def _run(rule, net, box, s, **kw):
    return jax.jit(lambda s: rule(net, s, box, FIRE, **kw))(s)


def test_patches_break_the_quasistatic_bonds_with_fewer_full_relaxations(cascading):
    net, box, s = cascading
    ref = _run(quasistatic_cascade, net, box, s)
    assert int(ref.rounds) >= 3
    # measured: 15 of the 34 rounds kept their patch state (radius 6 holds about half of this
    # small network); a smaller patch, or a larger margin, keeps fewer
    out = _run(patch_cascade, net, box, s, radius=6.0, margin=0.02)
    np.testing.assert_array_equal(out.network.intact, ref.network.intact)
    assert bool(out.completed) and int(out.rounds) == int(ref.rounds)
    assert 0 < int(out.patches) < int(out.rounds)       # the last round is always in full
    # it ends on a full equilibrium: the same state up to a rigid translation (a zero mode of
    # the periodic network, which FIRE leaves where the path took it), to the tolerance's
    # error (force 1e-8 over stiffness ~0.1: 1e-7 in a bond's strain)
    a = energy.bond_strains(net, out.relax.positions, box)[np.asarray(out.network.active)]
    b = energy.bond_strains(net, ref.relax.positions, box)[np.asarray(ref.network.active)]
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(out.relax.energy, ref.relax.energy, rtol=1e-8)
    # break ratios are each bond's strain / lam when it broke: above 1 in both
    broke = ~np.asarray(ref.network.intact) & np.asarray(net.intact)
    assert np.all(np.asarray(out.break_ratio)[broke] > 1.0)


def test_a_patch_too_small_to_decide_falls_back_to_full_relaxations(cascading):
    net, box, s = cascading
    ref = _run(quasistatic_cascade, net, box, s)
    out = _run(patch_cascade, net, box, s, radius=0.3, margin=0.05)    # the bond's ends only
    np.testing.assert_array_equal(out.network.intact, ref.network.intact)
    assert int(out.patches) == 0


def test_patch_settings_are_checked_and_saved_only_when_used():
    with pytest.raises(ValueError, match="patch_radius is for the quasistatic cascade"):
        StretchProtocol(cascade="all", patch_radius=4.0)
    with pytest.raises(ValueError, match="patch_radius must lie in"):
        StretchProtocol(patch_radius=-1.0)
    with pytest.raises(ValueError, match="patch_margin must lie in"):
        StretchProtocol(patch_radius=4.0, patch_margin=0.0)
    with pytest.raises(ValueError, match="relaxes patches by FIRE"):
        StretchProtocol(minimiser="newton", patch_radius=4.0)
    from dnet_jax.io.files import spec_dict

    assert "patch_radius" not in spec_dict(StretchProtocol())       # old ids stay
    assert spec_dict(StretchProtocol(patch_radius=4.0))["patch_radius"] == 4.0
    p = StretchProtocol(patch_radius=4.0, patch_margin=0.1)
    assert StretchProtocol.from_saved(p.saved()) == p
