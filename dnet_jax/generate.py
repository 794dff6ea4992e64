"""Disk packings and the single and double spring networks built from them (Walker & Fielding).

Recipe (``docs/model.md``):

1. ``N_S = round(N_M / M**2)``, made even; box side ``L = sqrt(N_S)`` (the length unit is about
   one sacrificial bond length).
2. Sacrificial packing: ``N_S`` bidisperse disks (radii ``R_s``, ``1.4 R_s``, equal numbers) at
   uniformly random positions, radius set for area fraction exactly 1.0, relaxed with the soft
   repulsion ``V = (1/2)(1 - r/sigma)**2`` (``r < sigma = R_i + R_j``; jax-md ``soft_sphere``,
   ``alpha = 2``) by FIRE with a cell-list neighbour list, to ``max |F| < packing_tol``.
3. One spring per overlapping pair, rest length = its relaxed length (stress-free start).
4. Matrix packing: ``N_M`` disks of radii ``R_m``, ``1.4 R_m`` in the same box, the first ``N_S``
   pinned exactly on the sacrificial nodes (each of the size class of its sacrificial disk), the
   rest relaxed around them; matrix springs join every overlapping pair, pinned or free. The
   effective ``M = R_s / R_m = sqrt(N_M / N_S)``.
5. Optional reduced matrix connectivity: seeded random removal of matrix bonds down to a target
   mean coordination ``z_m = 2 B_m / N_M``.

The matrix's coordination falls with the share of pinned disks, ``1 / M**2``: pinned disks
cannot move to balance their contacts. Measured at ``N_M = 64**2`` (``docs/coordination.md``):
``z_m = 5.42`` unpinned, 5.34 at ``M = 5``, 5.14 at ``M = 3``, 4.73 at ``M = 2`` (about
``5.42 - 2.6 / M**2``); the pinned disks' size class does not move it. The area fraction of
the matrix packing does (``phi_m``, default 1.0, the paper's): ``phi_m = 1.05`` gives
``z_m = 5.35`` at ``M = 3``.

Rattlers are kept. The same seed gives the bitwise-same network on the same machine and jax.
"""

from __future__ import annotations

import functools
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from ._jax_md import energy as jmd_energy
from ._jax_md import partition, space

from .network import MATRIX, SACRIFICIAL, Network, make_network
from .relax import FireSettings, fire_minimizer

NETWORK_TYPES = ("double", "single-s", "single-m")
SIZE_RATIO = 1.4
"""Radius ratio of the two disk sizes of every packing (the paper's ``R`` and ``1.4 R``)."""
PACKING_TOL = 1e-10
"""Default rms-force tolerance of a packing's FIRE relaxation (`NetworkSpec.packing_tol`)."""
PACKING_MAX_STEPS = 1_000_000
"""FIRE step limit of a packing's relaxation."""


def _require(ok: bool, msg: str):
    if not ok:
        raise ValueError(msg)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


class NetworkSpec(eqx.Module):
    """What to generate; saved with every network. All lengths in sacrificial bond lengths.

    Attributes:
        network: ``"double"``, ``"single-s"`` (sacrificial alone, the paper's M = 0) or
            ``"single-m"`` (an independent, unpinned matrix packing in the same box).
        n_matrix: number of matrix disks N_M (the paper: 320**2).
        M: ratio R_s / R_m > 1; sets ``N_S = round(N_M / M**2)`` (even).
        mu_s, lam_s, mu_m, lam_m: bond stiffness and breaking strain of each network.
        seed: PRNG seed (an int); everything random derives from it.
        z_m: optional target matrix coordination for dilution (None: no dilution).
        packing_tol: FIRE stop on ``max |F|`` of the disk packings.
        phi_m: area fraction of the matrix packing (the paper's and the default: 1.0, like
            the sacrificial one's); its disks' radius scales as ``sqrt(phi_m)``. In
            ``[0.9, 1.5]``: well above jamming (about 0.84), where a packing is rigid. Left out
            of saved specs (`io.spec_dict`) at its default, so the files and sweep point ids
            made before it existed stay valid.

    Examples:
        >>> spec = NetworkSpec(n_matrix=400, M=3.0, seed=1)
        >>> spec.network, spec.mu_m, spec.lam_m
        ('double', 0.2, 3.0)
        >>> NetworkSpec(M=0.5)
        Traceback (most recent call last):
        ...
        ValueError: M must be a finite number > 1, got 0.5
    """

    network: str = eqx.field(static=True, default="double")
    n_matrix: int = eqx.field(static=True, default=64**2)
    M: float = eqx.field(static=True, default=3.0)
    mu_s: float = eqx.field(static=True, default=1.0)
    lam_s: float = eqx.field(static=True, default=0.5)
    mu_m: float = eqx.field(static=True, default=0.2)
    lam_m: float = eqx.field(static=True, default=3.0)
    seed: int = eqx.field(static=True, default=0)
    z_m: float | None = eqx.field(static=True, default=None)
    packing_tol: float = eqx.field(static=True, default=PACKING_TOL)
    phi_m: float = eqx.field(static=True, default=1.0)

    #: fields left out of a saved spec at these values (`io.spec_dict`): added after specs
    #: were first saved, so that earlier files and sweep point ids stay as they were
    quiet_defaults = (("phi_m", 1.0),)

    def __check_init__(self):
        _require(self.network in NETWORK_TYPES,
                 f"network must be one of {NETWORK_TYPES}, got {self.network!r}")
        _require(isinstance(self.n_matrix, int) and not isinstance(self.n_matrix, bool),
                 f"n_matrix must be an integer, got {self.n_matrix!r}")
        _require(_finite(self.M) and self.M > 1.0, f"M must be a finite number > 1, got {self.M}")
        for name in ("mu_s", "mu_m"):
            v = getattr(self, name)
            _require(_finite(v) and v > 0, f"{name} must be a finite number > 0, got {v}")
        for name in ("lam_s", "lam_m"):
            v = getattr(self, name)
            _require(_finite(v) and v > 0, f"{name} must be a finite number > 0, got {v}")
        _require(isinstance(self.seed, int) and self.seed >= 0,
                 f"seed must be an integer >= 0, got {self.seed!r}")
        n_s = self.n_sacrificial
        _require(n_s >= 16, f"n_matrix / M**2 must give at least 16 sacrificial disks "
                 f"(n_matrix >= {math.ceil(15 * self.M**2)} at M = {self.M}); got N_S = {n_s}")
        _require(self.n_matrix > n_s,
                 f"n_matrix must exceed N_S = round(n_matrix / M**2) = {n_s}, got {self.n_matrix}")
        if self.z_m is not None:
            _require(self.network != "single-s", "z_m (matrix dilution) needs a matrix network")
            _require(_finite(self.z_m) and 0 < self.z_m,
                     f"z_m must be a finite number > 0, got {self.z_m}")
        _require(_finite(self.packing_tol) and 0 < self.packing_tol < 1e-3,
                 f"packing_tol must lie in (0, 1e-3), got {self.packing_tol}")
        _require(_finite(self.phi_m) and 0.9 <= self.phi_m <= 1.5,
                 f"phi_m must lie in [0.9, 1.5], got {self.phi_m}")
        _require(self.phi_m == 1.0 or self.network != "single-s",
                 "phi_m (the matrix packing's area fraction) needs a matrix network")

    @property
    def n_sacrificial(self) -> int:
        return 2 * int(round(self.n_matrix / self.M**2 / 2))

    @property
    def box_side(self) -> float:
        return math.sqrt(self.n_sacrificial)


def disk_radius(n: int, side: float) -> float:
    """Small radius R of ``n`` bidisperse disks (R, 1.4 R, equal numbers) at area fraction 1.

    Examples:
        >>> import numpy as np
        >>> R = disk_radius(100, 10.0)             # 50 disks of R and 50 of 1.4 R fill 10 x 10
        >>> round(R, 6), round(float(50 * np.pi * (R**2 + (1.4 * R)**2)), 9)
        (0.463761, 100.0)
    """
    return side / math.sqrt(math.pi * (n / 2) * (1.0 + SIZE_RATIO**2))


def _sigma_matrix(radius: float) -> np.ndarray:
    r = np.array([radius, SIZE_RATIO * radius])
    return r[:, None] + r[None, :]


def relax_packing(positions, species, radius: float, side: float, pinned=None,
                  tol: float = PACKING_TOL, max_steps: int = PACKING_MAX_STEPS):
    """Relax soft bidisperse disks in a periodic square box with FIRE and a neighbour list.

    The FIRE loop is compiled once per ``(radius, side, tol, max_steps)`` and number of disks
    (species and pinning are arguments, not constants), so every seed of a sweep's size reuses
    it.

    Args:
        positions: real start positions, shape ``(n, 2)`` in ``[0, side)``.
        species: size class 0 (radius R) or 1 (1.4 R), shape ``(n,)``.
        radius: small radius R.
        side: box side.
        pinned: optional boolean mask, shape ``(n,)``; pinned disks do not move.
        tol: stop at ``max_i |F_i| < tol``.

    Returns:
        ``(positions, report)``: relaxed positions (numpy, float64) and a dict with the final
        ``max_force`` and FIRE ``steps``.

    Examples:
        >>> import numpy as np
        >>> spec = NetworkSpec(network="single-s", n_matrix=576)    # N_S = 64 disks
        >>> n, side = spec.n_sacrificial, spec.box_side
        >>> start = np.random.default_rng(0).uniform(0, side, (n, 2))
        >>> x, report = relax_packing(start, _species(n), disk_radius(n, side), side)
        >>> bool(report["max_force"] < PACKING_TOL), x.shape
        (True, (64, 2))
    """
    _require(jax.config.jax_enable_x64, "disk packings need float64: enable jax_enable_x64 "
             "(jax.config.update('jax_enable_x64', True)) before generating networks")
    n = positions.shape[0]
    allocate, init, run = _packing_program(float(radius), float(side), float(tol),
                                           int(max_steps))
    species = jnp.asarray(species)
    free = jnp.ones(n, bool) if pinned is None else ~jnp.asarray(pinned, bool)
    x = jnp.asarray(positions)
    nbrs = allocate(x)
    state = init(x, nbrs, species, free)
    steps = jnp.zeros((), jnp.int32)
    while True:
        state, nbrs, steps, fmax = run(state, nbrs, steps, species, free)
        if bool(nbrs.did_buffer_overflow):
            # A new capacity is a new static shape: re-allocate (run then compiles for it).
            nbrs = allocate(state.position)
            state = init(state.position, nbrs, species, free)
            continue
        if float(fmax) < tol or int(steps) >= max_steps:
            break
    if float(fmax) >= tol:
        raise RuntimeError(f"disk packing did not reach max|F| < {tol} in {max_steps} FIRE "
                           f"steps (max|F| = {float(fmax):.3g})")
    return np.asarray(state.position), {"max_force": float(fmax), "steps": int(steps)}


@functools.lru_cache(maxsize=32)
def _packing_program(radius: float, side: float, tol: float, max_steps: int):
    """``(allocate, init, run)`` of one packing size: the jax-md neighbour list, FIRE's
    initial state and a jitted loop of up to ``_PACKING_CHUNK`` FIRE steps (it stops early at
    ``tol`` or when the neighbour list overflows)."""
    sigma = _sigma_matrix(radius)
    displacement, shift = space.periodic(side)
    neighbor_fn, pair_energy = jmd_energy.soft_sphere_neighbor_list(
        displacement, side, species=None, sigma=jnp.asarray(sigma),
        epsilon=1.0, alpha=2.0, dr_threshold=0.4 * radius, format=partition.OrderedSparse,
        capacity_multiplier=1.5)

    def force(x, neighbor, species, free):
        f = -jax.grad(pair_energy)(x, neighbor=neighbor, species=species)
        return jnp.where(free[:, None], f, 0.0)

    # Time steps scale with the contact time sqrt(m / k) ~ sigma = 2R (mass 1, k = 1/sigma**2).
    settings = FireSettings(force_tol=0.5, max_steps=max_steps, dt_start=0.1 * 2 * radius,
                            dt_max=0.4 * 2 * radius)
    fire_init, apply, unscale = fire_minimizer(force, shift, settings)

    @jax.jit
    def init(x, nbrs, species, free):
        return fire_init(x, neighbor=nbrs, species=species, free=free)

    @jax.jit
    def run(state, nbrs, steps, species, free):
        def fmax(st):
            return jnp.max(jnp.linalg.norm(unscale(st.force), axis=-1))

        def cond(c):
            st, nb, k = c
            return ((fmax(st) >= tol) & (k < steps + _PACKING_CHUNK)
                    & jnp.logical_not(nb.did_buffer_overflow))

        def body(c):
            st, nb, k = c
            st = apply(st, neighbor=nb, species=species, free=free)
            return st, nb.update(st.position), k + 1

        st, nb, k = jax.lax.while_loop(cond, body, (state, nbrs, steps))
        return st, nb, k, fmax(st)

    update = jax.jit(neighbor_fn.update)
    templates = {}  # n -> a neighbour list at the sizes for n disks, to rebuild from

    def allocate(x):
        # jax-md sizes the neighbour and cell lists from the positions it is given, and those
        # sizes are static shapes. Rounded up to sizes that depend on n only, every seed of a
        # size runs one compiled loop (and a process loads it from a persistent compilation
        # cache); larger sizes are used only for positions that need them, so the result
        # depends on the positions alone, not on what ran before. The list is rebuilt by a
        # jitted update from a template (a reference position half a box away forces it).
        n = x.shape[0]
        if n in templates:
            nb = update(x, templates[n].set(reference_position=x + 0.5 * side))
            if not bool(nb.did_buffer_overflow):
                return nb
        nb = neighbor_fn.allocate(x)
        # jax-md stores cell_size as an array in a static field; a float keeps the pytree's
        # metadata hashable, so jitted steps can compare it.
        nb = nb.set(cell_size=None if nb.cell_size is None else float(nb.cell_size))
        if nb.cell_list_fn is None:
            return nb
        per_cell = n / max(1, int(side // nb.cell_size)) ** 2
        occupancy = math.ceil(_PAIRS_PER_DISK * n)
        capacity = math.ceil(1.5 * (per_cell + 4 * math.sqrt(per_cell) + 2))
        canonical = nb.max_occupancy <= occupancy and nb.cell_list_capacity <= capacity
        nb = nb.set(idx=jnp.full((2, max(occupancy, nb.max_occupancy)), n, nb.idx.dtype),
                    max_occupancy=max(occupancy, nb.max_occupancy),
                    cell_list_capacity=max(capacity, nb.cell_list_capacity),
                    cell_list_fn=templates[n].cell_list_fn if n in templates
                    else nb.cell_list_fn)
        nb = update(x, nb.set(reference_position=x + 0.5 * side))
        if canonical and n not in templates:
            templates[n] = nb
        return nb

    return allocate, init, run


_PACKING_CHUNK = 2000
_PAIRS_PER_DISK = 6.0
"""Neighbour-list capacity per disk of a packing (random starts have about 3.5 pairs per
disk within the list's cutoff; jax-md's own estimate is used where it is larger)."""


def overlapping_pairs(positions, species, radius: float, side: float):
    """Bonds of a relaxed packing: every pair with ``r < R_i + R_j`` (host side, a periodic
    k-d tree: scipy's ``cKDTree`` with ``boxsize``).

    Returns ``(pairs, lengths)``: int array ``(b, 2)`` with ``i < j`` and their lengths, sorted
    by ``(i, j)``.

    Examples:
        >>> import numpy as np
        >>> pos = np.array([[1.0, 5.0], [2.5, 5.0], [7.0, 5.0]])     # in a 10 x 10 box
        >>> pairs, lengths = overlapping_pairs(pos, np.array([0, 0, 0]), radius=1.0, side=10.0)
        >>> pairs.tolist(), lengths.round(12).tolist()    # 1.5 < 2 R; the third is far away
        ([[0, 1]], [1.5])
    """
    from scipy.spatial import cKDTree

    sigma = _sigma_matrix(radius)
    positions = np.asarray(positions, np.float64)
    tree = cKDTree(np.mod(positions, side), boxsize=side)
    ij = tree.query_pairs(float(sigma.max()), output_type="ndarray")
    i, j = ij[:, 0], ij[:, 1]
    d = positions[j] - positions[i]
    d -= side * np.round(d / side)
    r = np.linalg.norm(d, axis=-1)
    contact = r < sigma[species[i], species[j]]
    i, j, r = i[contact], j[contact], r[contact]
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    order = np.lexsort((hi, lo))
    return np.stack([lo, hi], axis=1)[order], r[order]


def _species(n: int) -> np.ndarray:
    s = np.zeros(n, np.int64)
    s[n // 2:] = 1
    return s


def _random_positions(key, n: int, side: float) -> np.ndarray:
    return np.array(jax.random.uniform(key, (n, 2), jnp.float64, 0.0, side))


def _keys(seed: int):
    k_s, k_m, k_z = jax.random.split(jax.random.PRNGKey(seed), 3)
    return k_s, k_m, k_z


def dilute(pairs_kind: np.ndarray, n_nodes: int, z_target: float, key) -> np.ndarray:
    """Which bonds to keep (a boolean mask over all pairs, shape ``(b,)``): every
    non-matrix pair, and a seeded random choice of the matrix pairs (``pairs_kind ==
    MATRIX``) such that ``2 B_m / n_nodes`` is ``z_target``.

    Examples:
        >>> import jax, numpy as np
        >>> kinds = np.full(100, MATRIX)             # 100 matrix bonds among 40 nodes: z = 5
        >>> keep = dilute(kinds, 40, 4.0, jax.random.PRNGKey(0))
        >>> keep.shape, int(keep.sum()), 2 * int(keep.sum()) / 40
        ((100,), 80, 4.0)
    """
    matrix = np.flatnonzero(pairs_kind == MATRIX)
    n_keep = int(round(z_target * n_nodes / 2))
    _require(n_keep < matrix.size, f"z_m must be below the undiluted matrix coordination "
             f"{2 * matrix.size / n_nodes:.3f}, got {z_target}")
    perm = np.asarray(jax.random.permutation(key, matrix.size))
    drop = np.sort(matrix[perm[n_keep:]])
    keep = np.ones(pairs_kind.size, bool)
    keep[drop] = False
    return keep


def build(spec: NetworkSpec) -> tuple[Network, dict]:
    """Generate the network a `NetworkSpec` describes.

    Returns:
        ``(network, report)``; ``report`` holds ``N_S``, ``N_M``, ``L``, the radii, the effective
        ``M = sqrt(N_M / N_S)`` and the packings' final residuals and FIRE steps.

    Examples:
        >>> net, report = build(NetworkSpec(network="single-s", n_matrix=576))   # N_S = 64
        >>> net.n_nodes, report["N_S"], round(report["L"], 12)
        (64, 64, 8.0)
    """
    k_s, k_m, k_z = _keys(spec.seed)
    n_s, n_m, side = spec.n_sacrificial, spec.n_matrix, spec.box_side
    r_s, r_m = disk_radius(n_s, side), disk_radius(n_m, side) * math.sqrt(spec.phi_m)
    report = {"N_S": n_s, "N_M": n_m, "L": side, "R_s": r_s, "R_m": r_m,
              "M_effective": math.sqrt(n_m / n_s)}
    parts = []  # (pairs, lengths, kind)

    if spec.network in ("double", "single-s"):
        sp_s = _species(n_s)
        x_s, rep = relax_packing(_random_positions(k_s, n_s, side), sp_s, r_s, side,
                                 tol=spec.packing_tol)
        report["sacrificial_packing"] = rep
        pairs, lengths = overlapping_pairs(x_s, sp_s, r_s, side)
        parts.append((pairs, lengths, SACRIFICIAL))
        positions = x_s

    if spec.network in ("double", "single-m"):
        n_pin = n_s if spec.network == "double" else 0
        sp_m = np.empty(n_m, np.int64)
        n_small_free = n_m // 2 - (n_pin // 2)
        sp_m[n_pin:] = 1
        sp_m[n_pin:n_pin + n_small_free] = 0
        x0 = _random_positions(k_m, n_m, side)
        pinned = np.zeros(n_m, bool)
        if n_pin:
            sp_m[:n_pin] = sp_s
            x0[:n_pin] = x_s
            pinned[:n_pin] = True
        x_m, rep = relax_packing(x0, sp_m, r_m, side, pinned=pinned if n_pin else None,
                                 tol=spec.packing_tol)
        if n_pin:
            _require(np.array_equal(x_m[:n_pin], x_s), "pinned nodes moved")  # exactness check
        report["matrix_packing"] = rep
        pairs, lengths = overlapping_pairs(x_m, sp_m, r_m, side)
        parts.append((pairs, lengths, MATRIX))
        positions = x_m

    pairs = np.concatenate([p for p, _, _ in parts])
    lengths = np.concatenate([l for _, l, _ in parts])
    kind = np.concatenate([np.full(len(p), k) for p, _, k in parts])
    if spec.z_m is not None:
        keep = dilute(kind, n_m, spec.z_m, k_z)
        pairs, lengths, kind = pairs[keep], lengths[keep], kind[keep]
    mu, lam = _bond_parameters(kind, spec)
    n = positions.shape[0]
    in_s = np.zeros(n, bool)
    in_s[: n_s if spec.network != "single-m" else 0] = True
    in_m = np.full(n, spec.network != "single-s")
    net = make_network(positions / side, side * np.eye(2), pairs, lengths, mu, lam, kind,
                       in_sacrificial=in_s, in_matrix=in_m, dtype=jnp.float64)
    return net, report


BOND_PARAMETERS = ("mu_s", "lam_s", "mu_m", "lam_m")
"""Spec fields that set bond values only: the packing, bonds and rest lengths do not depend
on them (:func:`with_bond_parameters`)."""


def _bond_parameters(kind, spec):
    kind = np.asarray(kind)
    return (np.where(kind == SACRIFICIAL, spec.mu_s, spec.mu_m),
            np.where(kind == SACRIFICIAL, spec.lam_s, spec.lam_m))


def with_bond_parameters(net: Network, spec: NetworkSpec) -> Network:
    """``net`` with the stiffnesses and thresholds of ``spec`` (``BOND_PARAMETERS``): for a
    network built from a spec that differs from ``spec`` in those fields only, this is
    ``build(spec)[0]``, bit for bit, without packing again (sweeps over ``mu_m`` or ``lam_m``
    share one packing).

    Examples:
        >>> net, _ = build(NetworkSpec(network="single-s", n_matrix=576, seed=1))
        >>> soft = with_bond_parameters(net, NetworkSpec(network="single-s", n_matrix=576,
        ...                                               seed=1, mu_s=0.5))
        >>> float(soft.mu[0]), float(net.mu[0])
        (0.5, 1.0)
    """
    mu, lam = _bond_parameters(net.kind, spec)
    return net.with_params(mu=jnp.asarray(mu, net.mu.dtype), lam=jnp.asarray(lam, net.lam.dtype))


def double_network(seed: int = 0, **kwargs) -> Network:
    """A double network (see `NetworkSpec` for the keywords).

    Examples:
        >>> net = double_network(seed=0, n_matrix=144)    # N_S = 144 / 3**2 = 16
        >>> net.n_nodes, int(net.in_sacrificial.sum())
        (144, 16)
    """
    return build(NetworkSpec(network="double", seed=seed, **kwargs))[0]


def sacrificial_network(seed: int = 0, **kwargs) -> Network:
    """A single sacrificial network, the paper's M = 0 (same box and seed as the double one).

    Examples:
        >>> sacrificial_network(seed=0, n_matrix=576).n_nodes     # N_S = N_M / M**2 = 64
        64
    """
    return build(NetworkSpec(network="single-s", seed=seed, **kwargs))[0]


def matrix_network(seed: int = 0, **kwargs) -> Network:
    """A single, unpinned matrix network in the same box as the double network.

    Examples:
        >>> net = matrix_network(seed=0, n_matrix=576)
        >>> net.n_nodes, int((net.kind == 1).all())          # matrix bonds only
        (576, 1)
    """
    return build(NetworkSpec(network="single-m", seed=seed, **kwargs))[0]
