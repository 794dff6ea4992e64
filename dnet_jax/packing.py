"""Disk packings: bidisperse soft disks in a periodic square box, relaxed by FIRE with a cell-list
neighbour list (jax-md), optionally around pinned disks, and the pairs that overlap.

A packing of ``n`` disks of radii ``R`` and ``SIZE_RATIO R`` (equal numbers) fills the box at
area fraction 1 with ``R = disk_radius(n, side)`` (``sqrt(phi)`` times that at area fraction
``phi``); the soft repulsion ``V = (1/2)(1 - r/sigma)**2``
(``r < sigma = R_i + R_j``; jax-md ``soft_sphere``, ``alpha = 2``) is relaxed to
``max |F| < tol`` (`relax_packing`), and every overlapping pair is a spring of the network
(`overlapping_pairs`). `dnet_jax.generate` builds the networks from these pieces.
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
from .minimise.fire import FireSettings, fire_minimizer

SIZE_RATIO = 1.4
"""Radius ratio of the two disk sizes of every packing (the paper's ``R`` and ``1.4 R``)."""
PACKING_TOL = 1e-10
"""Default rms-force tolerance of a packing's FIRE relaxation (`NetworkSpec.packing_tol`)."""
PACKING_MAX_STEPS = 1_000_000
"""FIRE step limit of a packing's relaxation."""



class _Packing(eqx.Module):
    """The packing loop's carry: FIRE's state, the neighbour list, the steps so far."""

    state: object
    neighbors: object
    steps: object

def _require(ok: bool, msg: str):
    if not ok:
        raise ValueError(msg)


def box_area(side) -> float:
    """The area of a periodic box of side ``side`` (a float: a square) or sides ``(L_x, L_y)``.

    Examples:
        >>> box_area(10.0), box_area((20.0, 5.0))
        (100.0, 100.0)
    """
    return float(side) ** 2 if np.ndim(side) == 0 else float(np.prod(side))


def _box(side):
    """``side`` as jax-md and numpy take it: a float for a square (its historical path, bit for
    bit), an array ``(L_x, L_y)`` for a rectangle."""
    return float(side) if np.ndim(side) == 0 else np.asarray(side, np.float64)


def disk_radius(n: int, side) -> float:
    """Small radius R of ``n`` bidisperse disks (R, 1.4 R, equal numbers) at area fraction 1 in
    a box of side ``side`` (or sides ``(L_x, L_y)``).

    Examples:
        >>> import numpy as np
        >>> R = disk_radius(100, 10.0)             # 50 disks of R and 50 of 1.4 R fill 10 x 10
        >>> round(R, 6), round(float(50 * np.pi * (R**2 + (1.4 * R)**2)), 9)
        (0.463761, 100.0)
        >>> disk_radius(100, (20.0, 5.0)) == R    # the same area
        True
    """
    if np.ndim(side) == 0:
        return side / math.sqrt(math.pi * (n / 2) * (1.0 + SIZE_RATIO**2))
    return math.sqrt(box_area(side)) / math.sqrt(math.pi * (n / 2) * (1.0 + SIZE_RATIO**2))


def _sigma_matrix(radius: float) -> np.ndarray:
    r = np.array([radius, SIZE_RATIO * radius])
    return r[:, None] + r[None, :]


def relax_packing(positions, species, radius: float, side, pinned=None,
                  tol: float = PACKING_TOL, max_steps: int = PACKING_MAX_STEPS):
    """Relax soft bidisperse disks in a periodic box (square, or rectangular with ``side =
    (L_x, L_y)``) with FIRE and a neighbour list.

    The FIRE loop is compiled once per ``(radius, side, tol, max_steps)`` and number of disks
    (species and pinning are arguments, not constants), so every seed of a sweep's size reuses
    it.

    Args:
        positions: real start positions, shape ``(n, 2)`` in ``[0, side)``.
        species: size class 0 (radius R) or 1 (1.4 R), shape ``(n,)``.
        radius: small radius R.
        side: box side (a float), or sides ``(L_x, L_y)``.
        pinned: optional boolean mask, shape ``(n,)``; pinned disks do not move.
        tol: stop at ``max_i |F_i| < tol``.

    Returns:
        ``(positions, report)``: relaxed positions (numpy, float64) and a dict with the final
        ``max_force`` and FIRE ``steps``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax.generate import NetworkSpec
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
    key = float(side) if np.ndim(side) == 0 else tuple(float(v) for v in side)
    allocate, init, run = _packing_program(float(radius), key, float(tol), int(max_steps))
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
def _packing_program(radius: float, side, tol: float, max_steps: int):
    """``(allocate, init, run)`` of one packing size: the jax-md neighbour list, FIRE's
    initial state and a jitted loop of up to ``_PACKING_CHUNK`` FIRE steps (it stops early at
    ``tol`` or when the neighbour list overflows)."""
    sigma = _sigma_matrix(radius)
    side = _box(side)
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
            return ((fmax(c.state) >= tol) & (c.steps < steps + _PACKING_CHUNK)
                    & jnp.logical_not(c.neighbors.did_buffer_overflow))

        def body(c):
            st = apply(c.state, neighbor=c.neighbors, species=species, free=free)
            return _Packing(st, c.neighbors.update(st.position), c.steps + 1)

        c = jax.lax.while_loop(cond, body, _Packing(state, nbrs, steps))
        st, nb, k = c.state, c.neighbors, c.steps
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
        per_cell = n / (max(1, int(side // nb.cell_size)) ** 2 if np.ndim(side) == 0
                        else max(1, int(np.prod(side // nb.cell_size))))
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
    side = _box(side)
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


def _random_positions(key, n: int, side) -> np.ndarray:
    if np.ndim(side) == 0:
        return np.array(jax.random.uniform(key, (n, 2), jnp.float64, 0.0, side))
    return np.array(jax.random.uniform(key, (n, 2), jnp.float64)) * np.asarray(side)
