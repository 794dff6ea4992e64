"""The stress propagator (paper Fig. 3, ``docs/model.md``): how the stress that one broken
sacrificial bond carried is redistributed over the network.

At a small pre-strain ``eps0`` (the linear regime) the network is relaxed to force balance.
An *origin* is an intact sacrificial bond under tension within ``max_angle`` of the stretch axis
y. Removing it leaves a force dipole on its nodes; the relaxed response changes every other
bond's Kirkwood contribution ``delta Sigma_yy`` and every other sacrificial bond's stress
``delta sigma_sb``. Each change is normalised by the origin's ``sigma_sb`` before removal (the
Kirkwood term is taken per bond, ``T l e_y**2``, without the ``1/A`` of the box average, so the
map does not shrink with system size; its unit is the sacrificial bond length), and
bond midpoints are binned into origin-centred squares of side 1 (the typical sacrificial bond
length), averaged over the bonds in each square and then over origins.

By default the response is linear, in the limit ``eps0 -> 0``: the stress-free Hessian is
shared by all origins and Sherman-Morrison turns each removal into one solve with it: one sparse
LU factorisation (`bond_removal.removal_propagators_direct`, the default) or a CG vmapped over
right-hand sides (`bond_removal.removal_propagators`, differentiable). ``nonlinear=True``
deletes each origin at ``eps0`` and relaxes with FIRE instead; it agrees to ``O(eps0)`` and is
the check on the linear answer. Origins are chosen from the linear state at ``eps0`` in both
modes, so the two use the same bonds.

This module is the library (origins, the binning into squares, the linear and nonlinear
changes, the averaged maps); `scenes.propagator` measures it on a network and writes it
(`io.write_propagator`); `surrogate` builds its differentiable toughness surrogate from the
same pieces.
"""

from __future__ import annotations

import warnings

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..energy import area, bond_stress_contributions, bond_tensions, bond_vectors
from ..loading import UNIAXIAL
from ..network import SACRIFICIAL, Network
from ..minimise.fire import FireSettings, relax
from .bond_removal import removal_propagators, removal_propagators_direct, stiffness_lu
from .linear import CGSettings, affine_force, newton_polish, strain_response


class PropagatorSettings(eqx.Module):
    """Settings of a propagator measurement.

    Attributes:
        eps0: pre-strain (linear regime; the changes scale with it and are normalised away).
        n_origins: number of origin bonds, drawn without replacement (all if fewer qualify).
        max_angle: largest angle (degrees) between an origin bond and the y axis.
        half_width: the maps cover squares ``-half_width .. half_width`` in x and y.
        seed: seed of the origin draw.
        nonlinear: delete each origin and relax with FIRE instead of linear response.
        batch: origins per vmapped CG solve (memory against speed).
        solver: ``"direct"`` (one sparse LU factorisation of the stress-free Hessian, SciPy,
            host-side: fast) or ``"cg"`` (vmapped CG in JAX: jittable and differentiable).
        cg: CG settings of the linear solves; force_tol: FIRE tolerance of the relaxations.

    Examples:
        >>> s = PropagatorSettings(n_origins=50)
        >>> s.eps0, s.n_origins, s.max_angle, s.solver
        (0.001, 50, 20.0, 'direct')
    """

    eps0: float = eqx.field(static=True, default=1e-3)
    n_origins: int = eqx.field(static=True, default=200)
    max_angle: float = eqx.field(static=True, default=20.0)
    half_width: int = eqx.field(static=True, default=6)
    seed: int = eqx.field(static=True, default=0)
    nonlinear: bool = eqx.field(static=True, default=False)
    batch: int = eqx.field(static=True, default=50)
    solver: str = eqx.field(static=True, default="direct")
    cg: CGSettings = CGSettings()
    force_tol: float = eqx.field(static=True, default=1e-11)

    def __check_init__(self):
        checks = [(0 < self.eps0 <= 0.05, f"eps0 must lie in (0, 0.05], got {self.eps0}"),
                  (self.n_origins >= 1, f"n_origins must be >= 1, got {self.n_origins}"),
                  (0 < self.max_angle <= 90,
                   f"max_angle must lie in (0, 90], got {self.max_angle}"),
                  (self.half_width >= 1, f"half_width must be >= 1, got {self.half_width}"),
                  (self.batch >= 1, f"batch must be >= 1, got {self.batch}"),
                  (self.solver in ("direct", "cg"),
                   f"solver must be 'direct' or 'cg', got {self.solver!r}")]
        for ok, msg in checks:
            if not ok:
                raise ValueError(msg)


def prestrained_state(net: Network, eps0: float, force_tol: float = 1e-11):
    """Relax ``net`` at strain ``eps0`` (FIRE, then Newton to round-off); returns
    ``(positions, box)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> positions, box = prestrained_state(ring, 1e-3)
        >>> np.asarray(box).round(6).tolist()              # diag(L / (1 + eps0), L (1 + eps0))
        [[2.997003, 0.0], [0.0, 3.003]]
    """
    box = UNIAXIAL.box(net.box, eps0)
    r = jax.jit(relax)(net, box, None, FireSettings(force_tol=force_tol, max_steps=1_000_000))
    s, _ = newton_polish(net, r.positions, box)
    return s, box


def origin_candidates(net: Network, positions, box, max_angle: float = 20.0) -> np.ndarray:
    """Indices of intact sacrificial bonds under tension within ``max_angle`` degrees of y.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.loading import strained_box
        >>> origin_candidates(ring, ring.positions, strained_box(ring.box, 0.01)).tolist()
        [0, 1, 2]
        >>> origin_candidates(ring, ring.positions, ring.box).tolist()     # no tension: none
        []
    """
    d = np.asarray(bond_vectors(net, positions, box))
    t = np.asarray(bond_tensions(net, positions, box))
    cos = np.abs(d[:, 1]) / np.maximum(np.linalg.norm(d, axis=1), 1e-300)
    ok = (np.asarray(net.active) & (np.asarray(net.kind) == SACRIFICIAL) & (t > 0)
          & (cos >= np.cos(np.deg2rad(max_angle))))
    return np.flatnonzero(ok)


def linear_prestrain(net: Network, eps0: float, settings: CGSettings = CGSettings()):
    """``(positions, box)`` at strain ``eps0`` to first order (the zero-strain state plus
    ``eps0`` times the non-affine strain response): cheap, and enough to tell which bonds a
    small stretch puts under tension.

    Examples:
        The ring's affine stretch is its equilibrium, so to first order every bond strains by
        ``eps0`` exactly:

        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.energy import bond_strains
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> s, box = linear_prestrain(ring, 1e-3)
        >>> np.asarray(bond_strains(ring, s, box)).round(12).tolist(), round(float(box[1, 1]), 12)
        ([0.001, 0.001, 0.001], 3.003)
    """
    du = strain_response(net, None, 0.0, settings).x
    return _displaced(net, eps0 * du), UNIAXIAL.box(net.box, eps0)


def _displaced(net, u):
    """Fractional positions of the zero-strain state moved by the real displacement ``u``."""
    return net.positions + jnp.linalg.solve(net.box, jnp.asarray(u).T).T


def linear_prestrain_direct(net: Network, eps0: float, lu=None):
    """:func:`linear_prestrain` with the sparse factorisation ``lu`` of the stress-free
    stiffness matrix (`bond_removal.stiffness_lu`; host-side).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.energy import bond_strains
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> s, box = linear_prestrain_direct(ring, 1e-3)      # the same by a sparse LU
        >>> np.asarray(bond_strains(ring, s, box)).round(12).tolist()
        [0.001, 0.001, 0.001]
    """
    lu = stiffness_lu(net) if lu is None else lu
    du = lu.solve(np.asarray(affine_force(net)).reshape(-1))
    return _displaced(net, eps0 * du.reshape(-1, 2)), UNIAXIAL.box(net.box, eps0)


def _changes_linear(net, origins, settings, lu=None):
    """Normalised changes ``(o, b)`` of sigma_sb and of the per-bond ``T l e_y^2`` in the
    eps0 -> 0 limit: solves with the common stress-free Hessian (sparse LU or batched CG)."""
    d = np.asarray(bond_vectors(net, net.positions, net.box))
    l = np.linalg.norm(d, axis=1)
    ey2 = (d[:, 1] / np.where(l > 0, l, 1.0)) ** 2
    if settings.solver == "direct":
        dt, ok = removal_propagators_direct(net, origins, lu), True
    else:
        solve = jax.jit(lambda o: removal_propagators(net, o, settings.cg))
        dts, oks = [], []
        for k in range(0, len(origins), settings.batch):
            dt, sol = solve(jnp.asarray(origins[k:k + settings.batch]))
            dts.append(np.asarray(dt))
            oks.append(np.asarray(sol.converged))
        dt, ok = np.concatenate(dts), bool(np.all(np.concatenate(oks)))
    return dt * (l * ey2)[None, :], dt, ok


def _changes_nonlinear(net, origins, settings):
    """The same from deleting each origin at eps0 and relaxing with FIRE, divided by its
    tension before removal."""
    s, box = prestrained_state(net, settings.eps0, settings.force_tol)
    fire = FireSettings(force_tol=settings.force_tol, max_steps=1_000_000)
    a = float(area(box))
    c_old = UNIAXIAL.reported(bond_stress_contributions(net, s, box)) * a
    t_old = bond_tensions(net, s, box)

    @jax.jit
    def one(b):
        removed = net.with_intact(net.intact.at[b].set(False))
        r = relax(removed, box, s, fire)
        dc = UNIAXIAL.reported(bond_stress_contributions(removed, r.positions, box)) * a - c_old
        dt = bond_tensions(removed, r.positions, box) - t_old
        return dc / t_old[b], dt / t_old[b], r.converged

    res = [one(int(b)) for b in origins]
    return (np.stack([np.asarray(r[0]) for r in res]), np.stack([np.asarray(r[1]) for r in res]),
            all(bool(r[2]) for r in res))


def square_indices(net: Network, positions, box, origins, half_width: int):
    """Grid-square indices ``(ix, iy)``, shape ``(o, b)`` each, of every bond's midpoint
    relative to each origin's midpoint (minimum image, real units, squares of side 1,
    ``0 .. 2 half_width``; the origin's square is ``(half_width, half_width)``).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.loading import strained_box
        >>> ix, iy = square_indices(ring, ring.positions, ring.box, np.array([0]), half_width=2)
        >>> ix.tolist(), iy.tolist()      # the origin's square (2, 2); the others one up, one down
        ([[2, 2, 2]], [[2, 3, 1]])
    """
    sf = np.asarray(positions)
    b = np.asarray(net.bonds)
    d = sf[b[:, 1]] - sf[b[:, 0]]
    mid = sf[b[:, 0]] + 0.5 * (d - np.round(d))
    rel = mid[None, :, :] - mid[np.asarray(origins)][:, None, :]
    rel = (rel - np.round(rel)) @ np.asarray(box).T
    return (np.rint(rel[..., 0]).astype(int) + half_width,
            np.rint(rel[..., 1]).astype(int) + half_width)


def choose_origins(net: Network, positions, box, settings: PropagatorSettings) -> np.ndarray:
    """``settings.n_origins`` origin bonds drawn (seeded, without replacement, sorted) from
    :func:`origin_candidates` at the pre-strained state ``(positions, box)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> positions, box = prestrained_state(ring, 1e-3)
        >>> choose_origins(ring, positions, box, PropagatorSettings(n_origins=2)).tolist()
        [1, 2]
    """
    cand = origin_candidates(net, positions, box, settings.max_angle)
    if cand.size == 0:
        raise ValueError("no origin bond: no tensed sacrificial bond within max_angle of y")
    rng = np.random.default_rng(settings.seed)
    return np.sort(rng.choice(cand, size=min(settings.n_origins, cand.size), replace=False))


def propagator(net: Network, settings: PropagatorSettings = PropagatorSettings(),
               origins=None) -> dict:
    """Measure the stress propagator of ``net`` (a relaxed network at zero strain).

    ``origins`` (bond indices) overrides the seeded draw, e.g. to reuse the same origin bonds
    for networks that differ only in their stiffnesses (a paired comparison).

    Returns a dict of host arrays: ``x`` (square centres, ``(w,)``, ``w = 2 half_width + 1``),
    ``dsigma_yy`` (per-bond ``T l e_y**2``) and ``dsigma_sb`` maps ``(w, w)`` indexed ``[y, x]``
    (origin-averaged,
    normalised by the origin's ``sigma_sb``; the origin bond itself excluded), their standard
    errors over origins, the ``y = 0`` profiles, ``n_origins``, ``origins`` (bond indices),
    ``converged`` and the settings' values.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> out = propagator(ring, PropagatorSettings(n_origins=3, half_width=2))
        >>> out["n_origins"], out["x"].tolist()
        (3, [-2.0, -1.0, 0.0, 1.0, 2.0])
        >>> out["dsigma_sb"][[1, 3], 2].round(6).tolist()   # cut the ring: the others lose it all
        [-1.0, -1.0]
    """
    lu = stiffness_lu(net) if settings.solver == "direct" else None
    s, box = (linear_prestrain_direct(net, settings.eps0, lu) if lu is not None
              else linear_prestrain(net, settings.eps0, settings.cg))
    if origins is None:
        origins = choose_origins(net, s, box, settings)
    origins = np.sort(np.asarray(origins, int))
    # changes normalised by the origin's sigma_sb
    dc, dt, converged = (_changes_nonlinear(net, origins, settings) if settings.nonlinear
                         else _changes_linear(net, origins, settings, lu))
    h = settings.half_width
    w = 2 * h + 1
    ix, iy = square_indices(net, s, box, origins, h)
    inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < w)
    active = np.asarray(net.active)
    not_origin = np.ones((len(origins), net.n_bonds), bool)
    not_origin[np.arange(len(origins)), origins] = False
    sac = np.asarray(net.kind) == SACRIFICIAL
    out = {"x": np.arange(-h, h + 1, dtype=float), "n_origins": int(len(origins)),
           "origins": origins, "converged": converged}
    for name, val, sel in (("dsigma_yy", dc, active), ("dsigma_sb", dt, active & sac)):
        use = inside & sel[None, :] & not_origin
        per = np.full((len(origins), w, w), np.nan)
        for o in range(len(origins)):  # host-side binning (an analysis, O(origins x bonds))
            u = use[o]
            cell = iy[o, u] * w + ix[o, u]
            sums = np.bincount(cell, weights=val[o, u], minlength=w * w)
            counts = np.bincount(cell, minlength=w * w)
            with np.errstate(invalid="ignore", divide="ignore"):
                per[o] = (sums / counts).reshape(w, w)
        n = np.sum(~np.isnan(per), axis=0)
        with warnings.catch_warnings():   # a bin no origin's bonds fall in is NaN, by design
            warnings.simplefilter("ignore", RuntimeWarning)
            mean = np.nanmean(per, axis=0) if len(origins) else per[0]
            sem = (np.nanstd(per, axis=0, ddof=1) / np.sqrt(np.maximum(n, 1))
                   if len(origins) > 1 else np.full((w, w), np.nan))
        out[name], out[f"{name}_sem"] = mean, sem
        out[f"{name}_profile"], out[f"{name}_profile_sem"] = mean[h], sem[h]
    return out


def folded_profile(x, values, sem=None):
    """Mean of a y = 0 profile over ``+x`` and ``-x`` for ``x >= 1``: ``(|x|, value, sem)``.

    Examples:
        >>> import numpy as np
        >>> x = np.arange(-2, 3)
        >>> ax_x, value, sem = folded_profile(x, np.array([0.2, 1.0, 5.0, 1.2, 0.3]))
        >>> ax_x.tolist(), value.round(12).tolist()          # means of +-1 and of +-2
        ([1.0, 2.0], [1.1, 0.25])
    """
    x = np.asarray(x, float)
    v = np.asarray(values, float)
    s = np.zeros_like(v) if sem is None else np.asarray(sem, float)
    pos = x >= 1
    mirror = np.array([int(np.argmin(np.abs(x + xi))) for xi in x[pos]])
    return x[pos], 0.5 * (v[pos] + v[mirror]), 0.5 * np.sqrt(s[pos] ** 2 + s[mirror] ** 2)
