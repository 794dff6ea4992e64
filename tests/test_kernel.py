"""The event kernel both ways: a loading that goes up and down (`advance_warm`'s ``target``).

Analytic chains: along y a chain's bonds all have strain ``eps`` under the uniaxial stretch, so
its stress on the way down must retrace the way up; along x they have strain
``1 / (1 + eps) - 1``, which grows as the stretch is *undone* past zero, so a bond crosses its
threshold on a backward path, at a strain known in closed form.
"""

import jax.numpy as jnp
import numpy as np
import pytest

from dnet_jax.network import make_network
from dnet_jax.scenes import StretchProtocol, initial_state
from dnet_jax.scenes.advance import advance_warm_jit as step

from test_breaking import chain

PROTO = StretchProtocol(d_eps=1e-2, force_tol=1e-9, max_strain=0.2)


def drive(state, protocol, target, n):
    """``n`` events towards ``target``; the events."""
    events = []
    for _ in range(n):
        state, ev, _ = step(state, protocol, None, target)
        events.append(ev)
    return state, events


def chain_along_x(n=6, lam=(0.1, 0.1, 0.05, 0.1, 0.1, 0.1)):
    pos = np.stack([(np.arange(n) + 0.5) / n, np.full(n, 0.5)], axis=1)
    bonds = np.stack([np.arange(n), (np.arange(n) + 1) % n], axis=1)
    return make_network(pos, n * np.eye(2), bonds, 1.0, 1.0, np.asarray(lam), 0,
                        dtype=jnp.float64)


def test_unloading_retraces_the_elastic_branch():
    """Up to 0.04 and back to 0 in steps of 0.01: the strains are the grid's on the way down,
    and the stress at each is the analytic ``6 eps (1 + eps) / 36`` of the way up (the chain
    is an affine equilibrium; 1e-12 is round-off of a few steps)."""
    net = chain(lam=(0.5,) * 6)
    state, up = drive(initial_state(net), PROTO, 0.04, 4)
    state, down = drive(state, PROTO, 0.0, 4)
    eps_down = [float(e.eps) for e in down]
    np.testing.assert_allclose(eps_down, [0.03, 0.02, 0.01, 0.0], atol=1e-12)
    sigma = lambda e: 6 * e * (1 + e) / 36
    for ev in up + down:
        np.testing.assert_allclose(float(ev.stress[0, 1, 1]), sigma(float(ev.eps)), atol=1e-12)
        assert bool(ev.converged) and not bool(ev.broke)
    # at its target the kernel takes no step
    assert float(drive(state, PROTO, state.eps, 1)[1][0].eps) == float(state.eps)


def test_a_crossing_on_a_backward_path_is_located_to_root_tol():
    """A chain along x, its weak bond at lam = 0.05: undoing the stretch past zero strains it by
    ``1 / (1 + eps) - 1``, which reaches 0.05 at ``eps = 1 / 1.05 - 1 = -0.0476...``. With
    ``locate="every"`` the kernel brackets that crossing from above and breaks the bond within
    ``root_tol`` below it (the bracket's no-crossing end lies above the strain)."""
    net = chain_along_x()
    protocol = PROTO.replace(locate="every", root_tol=1e-9)
    state, events = drive(initial_state(net), protocol, -0.2, 6)
    broke = [e for e in events if bool(e.broke)]
    assert len(broke) == 1
    crossing = 1 / 1.05 - 1
    assert crossing - 1e-9 <= float(broke[0].eps) <= crossing + 1e-15
    assert float(broke[0].bracket) <= 1e-9
    assert not bool(state.network.intact[2]) and int(state.network.intact.sum()) == 5
    # the grid strains before it are those of the backward path
    np.testing.assert_allclose([float(e.eps) for e in events[:4]],
                               [-0.01, -0.02, -0.03, -0.04], atol=1e-12)


def test_protocols_in_parts_save_as_before_and_keep_their_point_ids():
    """A protocol holds its parts (stepping, cascade, minimiser object, stop, loading) and
    saves its flat form, as files did before it had parts: the sweep point ids of these
    protocols are those the flat protocol of the landed code gave (computed with it, commit
    55262ac), so existing sweep directories resume."""
    from dnet_jax.generate import NetworkSpec
    from dnet_jax.io.hdf5 import spec_dict
    from dnet_jax.minimise.newton import NewtonSettings
    from dnet_jax.minimise.fire import FireSettings
    from dnet_jax.scenes import preset
    from dnet_jax.scenes.parts import Cascade, Stepping, StopSettings
    from dnet_jax.sweep.grid import point_id

    spec = spec_dict(NetworkSpec(n_matrix=400, M=3.0, mu_m=0.2, lam_m=3.0, seed=1))
    landed = {
        "79e142c1435a": preset("strict"), "b91dd37abae9": preset("fast"),
        "15ca0928fa17": preset("accurate"), "05ed4a052edf": preset("newton"),
        "a3923467e754": StretchProtocol(cascade="overdamped", overdamped_scheme="rkc",
                                        fire_alpha=0.2),
        "15eab444b19e": preset("newton", factor="tensile", cholmod="simplicial", renew_cg=5,
                               cascade_factor_limit=0)}
    for pid, protocol in landed.items():
        assert point_id(spec, spec_dict(protocol)) == pid
        assert StretchProtocol(**spec_dict(protocol)) == protocol  # the saved form reads back
    # built from parts, the same protocol as from flat keywords
    parts = StretchProtocol(
        stepping=Stepping(root_method="secant", warm_start="extrapolate", locate="every",
                          max_skip=50),
        minimiser=NewtonSettings(force_tol=1e-8, compression=1.0, refactor_exact=True),
        cascade=Cascade(), stop=StopSettings())
    assert parts == preset("newton")
    assert type(preset("fast").minimiser) is FireSettings
    # settings the flat form cannot hold are refused when saved, not dropped
    odd = StretchProtocol(minimiser=FireSettings(dt_max=0.2))
    with pytest.raises(ValueError, match="dt_max"):
        spec_dict(odd)
    # Newton's fields with the FIRE minimiser mean nothing: refused, not ignored
    with pytest.raises(ValueError, match="Newton minimiser"):
        StretchProtocol(factor="tensile")


def test_a_clamped_strip_relaxes_between_its_clamps_and_breaks_where_series_springs_do():
    """A chain of five springs in series along y (stiffnesses 1, 2, 1, 4, 1; the bond across
    the cell's y boundary cut by `strip_network`), its end nodes clamped, stretched by the
    `ClampedStrip` loading (the cell's height grows, its width stays): the clamps move apart to
    ``5 (1 + eps)``, every bond carries the same tension ``T = 5 eps / sum(1 / mu)``, so bond
    strains are ``T / mu`` (a non-affine relaxation) and ``Sigma_yy = 5 T / 36``. The weak bond
    (lam = 0.05, mu = 1) breaks where ``T = 0.05``: ``eps = 0.0375``, located to root_tol."""
    from dnet_jax import energy
    from dnet_jax.loading import ClampedStrip, strip_network

    lam = (0.5, 0.5, 0.05, 0.5, 0.5, 0.5)
    net = chain(lam=lam)
    net = strip_network(net.with_params(mu=jnp.array([1.0, 2.0, 1.0, 4.0, 1.0, 1.0])))
    assert np.asarray(net.bond_valid).tolist() == [True] * 5 + [False]
    loading = ClampedStrip(clamp=0.05)
    assert np.asarray(loading.held(net)).tolist() == [True, False, False, False, False, True]
    protocol = StretchProtocol(d_eps=1e-2, force_tol=1e-11, max_strain=0.2, locate="every",
                               root_tol=1e-9, loading=loading)
    state, events = drive(initial_state(net), protocol, 0.2, 3)
    inv = 1.0 + 0.5 + 1.0 + 0.25 + 1.0
    for ev in events[:3]:
        eps = float(ev.eps)
        if bool(ev.broke):
            break
        tension = 5 * eps / inv
        np.testing.assert_allclose(float(ev.stress[0, 1, 1]), 5 * tension / 36, rtol=1e-9)
    s = state.positions
    box = loading.box(net.box, state.eps)
    np.testing.assert_allclose(np.asarray(s)[[0, 5]], np.asarray(net.positions)[[0, 5]],
                               atol=0)  # the clamps hold their nodes
    strains = np.asarray(energy.bond_strains(net, s, box))[:5]
    np.testing.assert_allclose(strains, 5 * float(state.eps) / inv / np.array([1, 2, 1, 4, 1]),
                               rtol=1e-8)
    # on to the break: the weak bond goes at eps = 0.05 * inv / 5
    state, more = drive(state, protocol, 0.2, 3)
    broke = [e for e in more if bool(e.broke)]
    assert broke and abs(float(broke[0].eps) - 0.05 * inv / 5) <= 1e-9
    assert not bool(state.network.intact[2])
    assert np.asarray(state.network.node_valid).all()  # held nodes are nodes again
    # the loading is saved with its clamp and read back; Newton cannot hold nodes
    from dnet_jax.io import spec_dict

    saved = spec_dict(protocol)
    assert saved["loading"] == {"name": "clamped_strip", "clamp": 0.05}
    assert StretchProtocol(**saved) == protocol
    with pytest.raises(ValueError, match="holds nodes in place"):
        StretchProtocol(minimiser="newton", loading=loading)
