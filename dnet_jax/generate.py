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

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .network import MATRIX, SACRIFICIAL, Network, make_network, spatially_ordered
from .packing import (PACKING_MAX_STEPS, PACKING_TOL, SIZE_RATIO, _random_positions,  # noqa: F401
                      _species, disk_radius, overlapping_pairs, relax_packing)
from .topology import NETWORK_TYPES  # noqa: F401 (re-exported)


def _require(ok: bool, msg: str):
    if not ok:
        raise ValueError(msg)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


class NetworkSpec(eqx.Module):
    """What to generate; saved with every network. All lengths in sacrificial bond lengths.

    Attributes:
        network: ``"double"``, ``"single-s"`` (sacrificial alone, the paper's M = 0),
            ``"single-m"`` (an independent, unpinned matrix packing in the same box) or
            ``"double-m"`` (the double network's own matrix bonds alone: the packing pinned
            to the sacrificial nodes, the sacrificial bonds left out; `build` of the same
            seed gives the double network's matrix bonds exactly).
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
        aspect: the box's width over its height, ``L_x / L_y``, in ``[1/16, 16]`` (default 1,
            the paper's square; a strip for the notched test is several times wider than high);
            the area stays ``N_S``. Left out of saved specs at its default, as ``phi_m``.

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
    aspect: float = eqx.field(static=True, default=1.0)

    #: fields left out of a saved spec at these values (`io.spec_dict`): added after specs
    #: were first saved, so that earlier files and sweep point ids stay as they were
    quiet_defaults = (("phi_m", 1.0), ("aspect", 1.0))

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
        _require(_finite(self.aspect) and 1 / 16 <= self.aspect <= 16,
                 f"aspect (L_x / L_y) must lie in [1/16, 16], got {self.aspect}")

    @property
    def n_sacrificial(self) -> int:
        return 2 * int(round(self.n_matrix / self.M**2 / 2))

    @property
    def box_side(self) -> float:
        """The side of the square box (``aspect = 1``), ``sqrt(N_S)``."""
        return math.sqrt(self.n_sacrificial)

    @property
    def box_sides(self):
        """The box: ``box_side`` (a float) for a square, ``(L_x, L_y)`` with ``L_x L_y = N_S``
        and ``L_x / L_y = aspect`` otherwise.

        Examples:
            >>> NetworkSpec(n_matrix=576).box_sides, NetworkSpec(n_matrix=576, aspect=4).box_sides
            (8.0, (16.0, 4.0))
        """
        if self.aspect == 1.0:
            return self.box_side
        return (math.sqrt(self.n_sacrificial * self.aspect),
                math.sqrt(self.n_sacrificial / self.aspect))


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
    n_s, n_m, side = spec.n_sacrificial, spec.n_matrix, spec.box_sides
    r_s, r_m = disk_radius(n_s, side), disk_radius(n_m, side) * math.sqrt(spec.phi_m)
    report = {"N_S": n_s, "N_M": n_m, "L": side, "R_s": r_s, "R_m": r_m,
              "M_effective": math.sqrt(n_m / n_s)}
    parts = []  # (pairs, lengths, kind)

    pinned_matrix = spec.network in ("double", "double-m")
    if spec.network in ("double", "single-s", "double-m"):
        sp_s = _species(n_s)
        x_s, rep = relax_packing(_random_positions(k_s, n_s, side), sp_s, r_s, side,
                                 tol=spec.packing_tol)
        report["sacrificial_packing"] = rep
        pairs, lengths = overlapping_pairs(x_s, sp_s, r_s, side)
        parts.append((pairs, lengths, SACRIFICIAL))
        positions = x_s

    if spec.network in ("double", "single-m", "double-m"):
        n_pin = n_s if pinned_matrix else 0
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
    if spec.network == "double-m":  # after the dilution: the double network's own matrix bonds
        keep = kind == MATRIX
        pairs, lengths, kind = pairs[keep], lengths[keep], kind[keep]
    mu, lam = _bond_parameters(kind, spec)
    n = positions.shape[0]
    in_s = np.zeros(n, bool)
    in_s[: n_s if spec.network in ("double", "single-s") else 0] = True
    in_m = np.full(n, spec.network != "single-s")
    sides = np.broadcast_to(np.asarray(side, np.float64), (2,))
    net = make_network(positions / sides, np.diag(sides), pairs, lengths, mu, lam, kind,
                       in_sacrificial=in_s, in_matrix=in_m, dtype=jnp.float64)
    # numbered along a Morton curve (the sacrificial block first): the FIRE step's sweeps walk
    # memory in order (`network.spatially_ordered`, docs/paper_size.md)
    return spatially_ordered(net), report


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
