"""Energy, forces and stress: physics invariants and an analytic lattice."""

import jax
import jax.numpy as jnp
import numpy as np
from jax_md import quantity

from dnet_jax import energy
from dnet_jax.network import SACRIFICIAL, unwrap


def test_energy_and_force_zero_at_rest(double_net):
    box = double_net.box
    assert float(energy.total_energy(double_net, double_net.positions, box)) < 1e-20
    f = energy.real_forces(double_net, double_net.positions, box)
    assert float(jnp.max(jnp.abs(f))) < 1e-10
    strains = energy.bond_strains(double_net, double_net.positions, box)
    assert float(jnp.max(jnp.abs(strains))) < 1e-12


def _strained_state(net, eps=0.03, seed=0):
    box = energy.strained_box(net.box, eps)
    noise = 1e-3 * jax.random.normal(jax.random.PRNGKey(seed), net.positions.shape)
    return net.positions + noise, box


def test_force_is_minus_real_gradient(double_net):
    """Central differences of E in *real* displacements; O(h^2) error, h = 1e-6."""
    s, box = _strained_state(double_net)
    f = energy.real_forces(double_net, s, box)
    e = lambda x: energy.total_energy(double_net, x, box)
    inv = jnp.linalg.inv(box)
    h = 1e-6
    for node in [0, 5, 17, 300]:
        for c in range(2):
            dr = jnp.zeros(2).at[c].set(h)
            ds = inv @ dr
            fd = -(e(s.at[node].add(ds)) - e(s.at[node].add(-ds))) / (2 * h)
            assert abs(float(fd) - float(f[node, c])) < 1e-8 * max(1.0, abs(float(fd)))


def test_spring_forces_are_the_autodiff_forces(double_net):
    """The analytic forces FIRE and the overdamped rule use equal -jax.grad of the jax-md
    energy (`real_forces`) to round-off, on a damaged network at large strain (bond
    vectors past their minimum image are the reference image's in both), and the strains
    of the same pass are `bond_strains`. Round-off: forces are O(0.1), sums of about 10
    terms, so 1e-13 absolute is ~100 ulp."""
    s, box = _strained_state(double_net, eps=0.8, seed=2)
    broken = double_net.with_intact(double_net.intact.at[jnp.arange(1, 900, 7)].set(False))
    f, strain = energy.spring_forces(broken, s, box)
    np.testing.assert_allclose(f, energy.real_forces(broken, s, box), rtol=0, atol=1e-13)
    np.testing.assert_allclose(strain, energy.bond_strains(broken, s, box), rtol=0, atol=1e-14)
    # `active` picks the bonds that pull: the forces of the network with the others broken
    mask = broken.active.at[jnp.arange(0, 900, 5)].set(False)
    f_masked, _ = energy.spring_forces(broken, s, box, active=mask)
    np.testing.assert_allclose(f_masked, energy.real_forces(broken.with_intact(mask), s, box),
                               rtol=0, atol=1e-13)
    assert float(jnp.max(jnp.abs(f_masked - f))) > 1e-3  # the mask changed the forces


def test_stress_parts_add_up_and_match_jax_md(double_net):
    s, box = _strained_state(double_net)
    st = energy.stress(double_net, s, box)
    np.testing.assert_allclose(st["sacrificial"] + st["matrix"], st["total"], rtol=1e-14,
                               atol=1e-18)
    jmd = quantity.stress(energy.energy_fn(double_net, box), s, box)
    np.testing.assert_allclose(st["total"], -jmd, rtol=1e-10, atol=1e-14)
    # symmetric, and the sacrificial part equals the stress of the sacrificial bonds alone
    np.testing.assert_allclose(st["total"], st["total"].T, atol=1e-15)
    alone = energy.stress(double_net.only_kind(SACRIFICIAL), s, box)["total"]
    np.testing.assert_allclose(alone, st["sacrificial"], rtol=1e-13)


def test_stress_is_strain_derivative_of_energy(double_net):
    """Constant-area stretch: dE/deps at fixed fractional positions = A (Sigma_yy - Sigma_xx)."""
    s, _ = _strained_state(double_net, eps=0.0)
    eps0 = 0.05
    e = lambda eps: energy.total_energy(double_net, s, energy.strained_box(double_net.box, eps))
    box = energy.strained_box(double_net.box, eps0)
    st = energy.stress(double_net, s, box)["total"]
    a = energy.area(box)
    # d box / d eps = diag(-1/(1+eps)^2, 1)  box0 -> relative rates -1/(1+eps), +1/(1+eps)
    expected = a * (st[1, 1] - st[0, 0]) / (1 + eps0)
    h = 1e-6
    fd = (e(eps0 + h) - e(eps0 - h)) / (2 * h)
    assert abs(float(fd - expected)) < 1e-7 * abs(float(expected))
    assert abs(float(jax.grad(e)(eps0) - expected)) < 1e-10 * abs(float(expected))


def test_energy_expansion_remainder_is_cubic(double_net):
    """E(eps) - [E0 + E' eps + E'' eps^2/2] = O(eps^3) at fixed fractional positions."""
    s, _ = _strained_state(double_net, eps=0.0)
    e = lambda eps: energy.total_energy(double_net, s, energy.strained_box(double_net.box, eps))
    d1, d2 = jax.grad(e)(0.0), jax.grad(jax.grad(e))(0.0)
    rem = [abs(float(e(x) - e(0.0) - d1 * x - 0.5 * d2 * x * x)) for x in (1e-2, 2e-2)]
    assert 6.0 < rem[1] / rem[0] < 10.0  # 8 for a cubic remainder


def test_invariances(double_net):
    s, box = _strained_state(double_net)
    e0 = energy.total_energy(double_net, s, box)
    shift = jnp.array([0.3141, -0.2718])
    assert abs(float(energy.total_energy(double_net, s + shift, box) - e0)) < 1e-12 * float(e0)
    # Each bond keeps its image: moving one node by whole cells is a real motion (its bonds
    # now span the cell), and `unwrap` undoes it exactly (integer shifts of fractional
    # positions below 4 are exact in float64).
    wrapped = s.at[3].add(jnp.array([1.0, -2.0]))
    assert float(energy.total_energy(double_net, wrapped, box)) > 1e3 * float(e0)
    back = unwrap(double_net, wrapped)
    assert abs(float(energy.total_energy(double_net, back, box) - e0)) < 1e-12 * float(e0)


def test_fixed_images_follow_any_motion():
    """A bond of fractional extent 0.3 along x whose end node travels once around the cell
    (to 1.3, 2.3 of the cell: unwrapped) stretches steadily, its length ``(x_j - x_i) L``
    with no flip at half the cell; its energy and force are those of that length."""
    from dnet_jax.network import make_network

    net = make_network([[0.2, 0.5], [0.5, 0.5]], 2.0 * np.eye(2), [[0, 1]], l0=0.6, mu=1.0,
                       lam=0.5, kind=0)
    for x in (0.6, 0.75, 1.3, 2.3):
        moved = net.positions.at[1, 0].set(x)
        l = 2.0 * (x - 0.2)
        np.testing.assert_allclose(float(energy.bond_lengths(net, moved, net.box)[0]), l,
                                   rtol=1e-14)
        np.testing.assert_allclose(float(energy.total_energy(net, moved, net.box)),
                                   0.5 / 0.6 * (l - 0.6) ** 2, rtol=1e-12)
        f = energy.spring_forces(net, moved, net.box)[0]
        np.testing.assert_allclose(np.asarray(f), np.asarray(energy.real_forces(net, moved,
                                                                                net.box)),
                                   atol=1e-12)
        assert float(f[1, 0]) < 0  # the stretched bond pulls its moved end back


def test_broken_bonds_contribute_exactly_zero(double_net):
    s, box = _strained_state(double_net)
    broken = double_net.with_intact(double_net.intact.at[jnp.arange(0, 60, 3)].set(False))
    k = energy.spring_constants(broken)
    assert float(jnp.sum(jnp.where(broken.intact, 0.0, k))) == 0.0
    # energy equals the sum over intact bonds computed independently
    strain = energy.bond_strains(broken, s, box)
    direct = jnp.sum(jnp.where(broken.intact, broken.mu * broken.l0 / 2 * strain**2, 0.0))
    np.testing.assert_allclose(energy.total_energy(broken, s, box), direct, rtol=1e-12)
    c = energy.bond_stress_contributions(broken, s, box)
    assert float(jnp.max(jnp.abs(jnp.where(broken.intact[:, None, None], 0.0, c)))) == 0.0


def test_triangular_lattice_stress_is_analytic(lattice):
    """Affine stretch of a triangular lattice is an equilibrium; Sigma follows bond by bond."""
    eps = 0.02
    box = energy.strained_box(lattice.box, eps)
    f = energy.real_forces(lattice, lattice.positions, box)
    assert float(jnp.max(jnp.abs(f))) < 1e-13
    a, mu = 1.0, 1.0
    sig = np.zeros((2, 2))
    area = float(energy.area(box))
    for ex, ey in [(1.0, 0.0), (0.5, np.sqrt(3) / 2), (-0.5, np.sqrt(3) / 2)]:
        d = np.array([ex * a / (1 + eps), ey * a * (1 + eps)])
        l = np.linalg.norm(d)
        t = mu * (l / a - 1)
        sig += 16 * t / l * np.outer(d, d) / area  # 16 nodes, one bond of each direction each
    np.testing.assert_allclose(energy.stress(lattice, lattice.positions, box)["total"], sig,
                               rtol=1e-12, atol=1e-15)


def test_float32_energy_close_to_float64(double_net):
    s, box = _strained_state(double_net)
    e64 = energy.total_energy(double_net, s, box)
    net32 = double_net.astype(jnp.float32)
    e32 = energy.total_energy(net32, s.astype(jnp.float32), box.astype(jnp.float32))
    assert e32.dtype == jnp.float32
    assert abs(float(e32) - float(e64)) < 1e-4 * float(e64)


def _long_bond():
    """One bond along x in a 2 x 2 box, spanning 0.3 of it at the reference, rest length 1.2:
    its equilibrium spans 0.6 of the box, past the half where the minimum image flips."""
    from dnet_jax.network import make_network
    return make_network([[0.2, 0.5], [0.5, 0.5]], 2.0 * np.eye(2), [[0, 1]], l0=1.2,
                        mu=1.0, lam=5.0, kind=0, dtype=jnp.float64)


def test_a_bond_keeps_its_reference_image_past_half_the_box():
    """The bond vector is the image nearest to the reference state's, so energy and force are
    smooth where the fractional extent passes 1/2 (the minimum image would flip the force
    there): central differences agree with the force on both sides, and FIRE relaxes the
    bond to its rest length 1.2 (with the minimum image it could not converge: the
    N_M = 400 reference double network stalled so after its failure cascade at eps = 2)."""
    from dnet_jax.minimise import fire as relax
    net = _long_bond()
    box, h = net.box, 1e-6
    for x in (0.499, 0.5, 0.501):  # node 1 at fractional x: extent 0.299 .. 0.301 + 0.2
        s = net.positions.at[1, 0].set(x + 0.2)
        f = float(energy.real_forces(net, s, box)[1, 0])
        e = lambda dx: float(energy.total_energy(net, s.at[1, 0].add(dx / 2.0), box))
        assert abs(f + (e(h) - e(-h)) / (2 * h)) < 1e-8   # O(h^2) k l: about 1e-12
        assert f > 0  # compressed (1.0 < 1.2): pushed apart, never pulled through the flip
    r = relax.relax_jit(net, box, net.positions, relax.FireSettings(force_tol=1e-10))
    assert bool(r.converged)
    np.testing.assert_allclose(energy.bond_lengths(net, r.positions, box), [1.2], rtol=1e-9)
