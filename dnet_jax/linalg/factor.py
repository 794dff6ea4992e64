"""Sparse factors of the tangent stiffness, corrected for broken bonds without refactorising.

The Newton relaxer (:mod:`dnet_jax.minimise.newton`) preconditions conjugate gradients with a sparse
Cholesky factor of the tangent ``K0`` (:mod:`dnet_jax.linalg.tangent`) taken at one state. A cascade
breaks bonds one after another; each broken bond removes its block from the tangent, and a
factor that still contains it preconditions badly: every bond broken since the factorisation
adds two outlying eigenvalues that CG has to find (measured at N_M = 48^2, eps = 0.8: 2, 5 and
7 CG iterations for the first Newton step after breaking 1, 3 and 8 bonds, against 1 with a
fresh factor). Refactorising costs about 50 solves. The removal is a low-rank change instead:
a bond's block ``(e_i - e_j)(e_i - e_j)^T (x) A`` with ``A = k e e^T + (f / l)(I - e e^T)``
(positive semidefinite for a stretched bond, and bonds break stretched) is ``c1 c1^T + c2 c2^T``
with ``c_m = sqrt(w_m) (e_i - e_j) (x) v_m`` from the eigenpairs of ``A``. With
``C = [c_1 ... c_r]`` and ``W = K0^-1 C`` (one solve per column, once), Woodbury's identity

    (K0 - C C^T)^-1 r = y + W (I - C^T W)^-1 W^T r,    y = K0^-1 r

applies the factor of the tangent *without* those bonds at the price of one solve plus two
products with the ``(2 n, r)`` matrix ``W``: the first Newton step after a break is then exact
at the old state (1 CG iteration in the measurement above). :class:`Preconditioner` holds the
factor, the state it was taken at and up to ``rank`` such columns (``rank // 2`` bonds);
:func:`remove_broken` adds the columns of bonds broken since, and says when they no longer fit
(the relaxer then refactorises).

The factorisation itself is CHOLMOD through ``sparsax`` (an XLA FFI call inside ``jit``; the
symbolic analysis of the fixed pattern is cached). A factor is an opaque token, valid inside the
jitted computation that made it; float64 only.

Examples:
    Break the middle bond of a stretched 4-bond periodic chain (rest length 1, so ``f / l`` and
    ``k`` are both positive): the corrected preconditioner is the inverse of the factor of the
    tangent without that bond (with the shift of the original factor).

    >>> import jax, numpy as np
    >>> jax.config.update("jax_enable_x64", True)
    >>> import dnet_jax as dn
    >>> from dnet_jax.linalg import factor
    >>> from dnet_jax.linalg import tangent
    >>> pos = np.array([[0.5, 0.125], [0.45, 0.375], [0.55, 0.625], [0.5, 0.875]])
    >>> net = dn.network.make_network(pos, 4.4 * np.eye(2), [[0, 1], [1, 2], [2, 3], [3, 0]],
    ...                               1.0, 1.0, 10.0, 0)
    >>> pc = factor.build(net, net.positions, net.box, shift=1e-3, rank=4)
    >>> broken = net.with_intact(net.intact.at[1].set(False))
    >>> pc, solves, overflow = factor.remove_broken(pc, broken, net.box)
    >>> int(pc.used), int(solves), bool(overflow)
    (2, 2, False)
    >>> scale = float(np.mean(tangent.diagonal(net, net.positions, net.box, psd=True)))
    >>> k = tangent.dense(*tangent.coo_pattern(broken), tangent.tangent_values(
    ...     broken, net.positions, net.box, shift=1e-3 * scale), 8)   # same shift as pc
    >>> r = np.arange(8.0)
    >>> bool(np.allclose(factor.apply(pc, r.reshape(4, 2)).reshape(-1), np.linalg.solve(k, r)))
    True
"""

from __future__ import annotations

import os

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from . import tangent
from ..network import Network

CHOLMOD_MODES = ("by_size", "simplicial", "supernodal", "auto")
_cholmod_mode = {"current": "auto"}

SUPERNODAL_FROM_NODES = 10_000
"""Node count from which ``"by_size"`` picks supernodal CHOLMOD (N_M = 100^2).

Simplicial factors are faster at 48^2 and 64^2, supernodal ones at 128^2; the crossover,
interpolated in log N_M between them, lies near 100^2 (the measurements: docs/engine.md)."""


def cholmod_for(mode: str, n_nodes: int) -> str:
    """The CHOLMOD kind ``mode`` stands for on a network of ``n_nodes`` nodes.

    ``"by_size"`` (the protocol's default) is ``"simplicial"`` below
    :data:`SUPERNODAL_FROM_NODES` nodes and ``"supernodal"`` from there on: a simplicial
    factorisation grows faster with size than a supernodal one, its triangular solves stay
    faster, and the engine does tens of solves per factorisation. Any other mode is returned as
    it is.

    Examples:
        >>> cholmod_for("by_size", 64 * 64), cholmod_for("by_size", 128 * 128)
        ('simplicial', 'supernodal')
        >>> cholmod_for("supernodal", 100)
        'supernodal'
    """
    if mode not in CHOLMOD_MODES:
        raise ValueError(f"cholmod must be one of {list(CHOLMOD_MODES)}, got {mode!r}")
    if mode != "by_size":
        return mode
    return "supernodal" if n_nodes >= SUPERNODAL_FROM_NODES else "simplicial"


def use_cholmod(mode: str = "simplicial", n_nodes: int | None = None) -> str:
    """Choose CHOLMOD's factorisation kind for this process (host side, before jitted calls);
    returns the kind chosen.

    ``mode`` is one of :data:`CHOLMOD_MODES`; ``"by_size"`` needs ``n_nodes`` and is resolved
    by :func:`cholmod_for`; ``"auto"`` leaves the choice to CHOLMOD. sparsax's setting is
    global and clears its cache, so it is changed only when it differs.

    Examples:
        >>> use_cholmod("simplicial"), use_cholmod("by_size", n_nodes=100)
        ('simplicial', 'simplicial')
    """
    import sparsax

    if mode == "by_size" and n_nodes is None:
        raise ValueError('cholmod="by_size" needs n_nodes')
    mode = cholmod_for(mode, n_nodes or 0)
    if _cholmod_mode["current"] != mode:
        sparsax.set_options(supernodal=mode)
        _cholmod_mode["current"] = mode
    return mode


FACTOR_MEMORY_MB = 2048
"""Resident memory above which :func:`release_factors` frees CHOLMOD's factors."""


def release_factors(limit_mb: float = FACTOR_MEMORY_MB) -> bool:
    """Free every CHOLMOD factor (``sparsax.clear_cache``) once the process holds more than
    ``limit_mb`` of resident memory; returns whether it did. Host side, between jitted calls.

    sparsax keeps the numeric factor behind every token it has handed out (a token holds a
    strong reference), so a long run would accumulate one factor per factorisation (about
    7 MB each at N_M = 64^2). Clearing also drops the cached symbolic analysis, which the
    next factorisation redoes (one ordering), so it is done only when memory calls for it.

    Examples:
        >>> release_factors(limit_mb=1e9)            # far below the limit: nothing freed
        False
    """
    import sparsax

    try:
        with open("/proc/self/statm") as f:
            rss_mb = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):  # not Linux: clear every time
        rss_mb = float("inf")
    if rss_mb > limit_mb:
        sparsax.clear_cache()
        return True
    return False


def factorise(net: Network, positions, box, shift: float = 1e-8, compression=0.0):
    """CHOLMOD factor (a sparsax token) of ``K(compression) + shift * mean(diag K+) * I``.

    ``compression`` weights the compressed bonds' negative geometric term (0: the tensile part
    ``K+``, positive definite for every state and mask after the shift; 1: the exact tangent,
    rejected by CHOLMOD, which raises, at an unstable state). Valid inside the jitted
    computation that made it.

    Examples:
        The factor is a sparsax token, valid in the jitted computation that made it: solve with
        it there (:func:`apply` on a `Preconditioner`, or ``sparsax.solve_factor``).

        >>> import jax, numpy as np, sparsax
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest: k = mu / l0 = 5 / 3
        >>> pull = np.array([0.0, -1.0, 0.0, 1.0])      # unit forces apart along y, flattened

        >>> @jax.jit
        ... def extension(f):
        ...     u = sparsax.solve_factor(factorise(net, net.positions, net.box), f)
        ...     return u[3] - u[1]
        >>> round(float(extension(pull)), 6)            # T / k = 0.6
        0.6
    """
    import sparsax

    if positions.dtype != jnp.float64:
        raise ValueError("the Newton minimiser needs float64 (CHOLMOD is double precision); "
                         f"got {positions.dtype}")
    rows, cols = tangent.coo_pattern(net)
    diag = tangent.diagonal(net, positions, box, psd=True)
    valid = jnp.repeat(net.node_valid, 2)
    scale = jnp.sum(jnp.where(valid, diag, 0.0)) / jnp.maximum(jnp.sum(valid), 1)
    scale = jnp.where(scale > 0, scale, 1.0)
    vals = tangent.tangent_values(net, positions, box, shift=shift * scale,
                                  compression=compression)
    return sparsax.factor(rows, cols, vals, 2 * net.n_nodes)


class Preconditioner(eqx.Module):
    """A factor of the tangent at one state, with Woodbury columns for bonds broken since.

    Attributes:
        token: the sparsax factor token, ``(2,)`` int64.
        positions: fractional positions the factor was taken at, ``(n, 2)``.
        intact: the bonds the factorised matrix contains, ``(b,)``.
        compression: weight of the compressed geometric term in the factor, ``()``.
        dofs: degrees of freedom of each correction column, ``(rank, 4)`` int32.
        cols: the column values there, ``(rank, 4)`` (zeros in unused slots).
        w: ``(K0^-1 C)^T``, shape ``(rank, 2 n)`` (rows: contiguous products).
        s_inv: ``(I - C^T W)^-1``, shape ``(rank, rank)``.
        used: columns in use, ``()`` int32.
        valid: whether ``token`` is a factor (False: :func:`empty`, a placeholder of the same
            shapes, so that jitted code takes "no factor yet" without recompiling).

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(Preconditioner)][:4]
        ['token', 'positions', 'intact', 'compression']
    """

    token: Array
    positions: Float[Array, "n 2"]
    intact: Bool[Array, " b"]
    compression: Float[Array, ""]
    dofs: Int[Array, "r 4"]
    cols: Float[Array, "r 4"]
    w: Float[Array, "r m"]
    s_inv: Float[Array, "r r"]
    used: Int[Array, ""]
    valid: Bool[Array, ""]


def build(net: Network, positions, box, shift: float = 1e-8, compression=0.0,
          rank: int = 0) -> Preconditioner:
    """Factorise the tangent at ``positions`` (:func:`factorise`), with room for ``rank``
    Woodbury columns (``rank // 2`` broken bonds).

    Examples:
        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest: k = mu / l0 = 5 / 3
        >>> pull = np.array([[0.0, -1.0], [0.0, 1.0]])     # unit forces apart along y

        >>> @jax.jit
        ... def extension(f):
        ...     u = apply(build(net, net.positions, net.box), f)
        ...     return u[1, 1] - u[0, 1]
        >>> round(float(extension(pull)), 6)            # T / k = 0.6
        0.6
    """
    return wrap(factorise(net, positions, box, shift, compression), net, positions,
                compression, rank)


def wrap(token, net: Network, positions, compression=0.0, rank: int = 0,
         valid=True) -> Preconditioner:
    """A :class:`Preconditioner` around a factor ``token`` taken at ``positions`` (no
    corrections yet).

    Examples:
        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest: k = mu / l0 = 5 / 3

        >>> @jax.jit
        ... def made():
        ...     pc = wrap(factorise(net, net.positions, net.box), net, net.positions, rank=2)
        ...     return pc.valid, pc.used, pc.w.shape[0]
        >>> [int(x) for x in made()]                    # a factor, no column in use, room for 2
        [1, 0, 2]
    """
    dt = positions.dtype
    return Preconditioner(
        token=token, positions=positions,
        intact=net.intact, compression=jnp.asarray(compression, dt),
        dofs=jnp.zeros((rank, 4), jnp.int32), cols=jnp.zeros((rank, 4), dt),
        w=jnp.zeros((rank, 2 * net.n_nodes), dt), s_inv=jnp.eye(rank, dtype=dt),
        used=jnp.zeros((), jnp.int32), valid=jnp.asarray(valid))


def empty(net: Network, positions, rank: int = 0) -> Preconditioner:
    """A placeholder with no factor (``valid = False``), shaped like :func:`build`'s.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> pc = empty(net, net.positions, rank=4)   # the shapes of a factor, without one
        >>> bool(pc.valid), pc.w.shape
        (False, (4, 4))
    """
    return wrap(jnp.zeros((2,), jnp.int64), net, positions, 0.0, rank, valid=False)


def apply(pc: Preconditioner, r):
    """``(K0 - C C^T)^-1 r`` for ``r`` of shape ``(n, 2)``: the inverse of the factorised
    tangent without the bonds broken since (one solve).

    Examples:
        Solving the ring's tangent for a unit pull on the middle bond: the two other bonds
        are in series with it, so the middle bond stretches by T / k_series = 1 / 1 * 2 / 3.

        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()       # a ring of 3 along y, at rest, k = 1

        >>> @jax.jit
        ... def stretch_of_middle(f):
        ...     u = apply(build(ring, ring.positions, ring.box), f)
        ...     return u[2, 1] - u[1, 1]
        >>> pull = np.array([[0.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
        >>> round(float(stretch_of_middle(pull)), 6)
        0.666667
    """
    import sparsax

    flat = r.reshape(-1)
    y = sparsax.solve_factor(pc.token, flat)
    if pc.w.shape[0] == 0:
        return y.reshape(r.shape)
    # skipped while no column is in use (as after every factorisation)
    y = jax.lax.cond(pc.used > 0, lambda y: y + (pc.s_inv @ (pc.w @ flat)) @ pc.w,
                     lambda y: y, y)
    return y.reshape(r.shape)


def remove_broken(pc: Preconditioner, net: Network, box):
    """Add the Woodbury columns of the bonds that ``pc`` contains and ``net`` has broken.

    Returns ``(pc, solves, overflow)``: ``overflow`` when they do not fit in the free columns
    or ``pc`` holds no factor (``pc`` is then returned unchanged and should be replaced by a
    new factor).

    Examples:
        The factor of the intact ring, corrected by Woodbury columns for its broken middle bond,
        solves as a fresh factor of the broken ring would: the two bonds left in series give
        twice the stretch of the chain under a unit pull on its ends (k = 1 each, so 2).

        >>> import jax, numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()       # a ring of 3 along y, at rest, k = 1
        >>> broken = ring.with_intact(ring.intact.at[1].set(False))

        >>> @jax.jit
        ... def after_break(f):
        ...     pc = build(ring, ring.positions, ring.box, rank=2)
        ...     pc, solves, overflow = remove_broken(pc, broken, ring.box)
        ...     u = apply(pc, f)
        ...     return u[2, 1] - u[1, 1], overflow
        >>> gap, overflow = after_break(np.array([[0.0, 0.0], [0.0, -1.0], [0.0, 1.0]]))
        >>> round(float(gap), 6), bool(overflow)
        (2.0, False)
    """
    rank = pc.w.shape[0]
    new = pc.intact & ~net.intact
    count = jnp.sum(new).astype(jnp.int32)
    zero = jnp.zeros((), jnp.int32)
    if rank < 2:
        return pc, zero, (count > 0) | ~pc.valid
    overflow = (pc.used + 2 * count > rank) | ~pc.valid
    which = jnp.nonzero(new, size=rank // 2, fill_value=0)[0]
    blocks = tangent.bond_blocks(net.with_intact(pc.intact), pc.positions, box,
                                 compression=pc.compression)[which]
    lam, vec = jnp.linalg.eigh(blocks)                                  # (k, 2), (k, 2, 2)
    amp = vec * jnp.sqrt(jnp.maximum(lam, 0.0))[:, None, :]             # columns v_m sqrt(w_m)
    i, j = net.bonds[which, 0], net.bonds[which, 1]
    dofs = jnp.stack([2 * i, 2 * i + 1, 2 * j, 2 * j + 1], axis=1)      # (k, 4)
    cols = jnp.concatenate([amp, -amp], axis=1)                         # (k, 4, 2): rows dofs

    import sparsax

    def add(m, p):
        slot = (p.used + 2 * m).astype(jnp.int32)
        zero = jnp.zeros((), jnp.int32)
        dense = jnp.zeros((2 * net.n_nodes, 2), p.w.dtype).at[dofs[m]].set(cols[m])
        w_new = sparsax.solve_factor(p.token, dense).T                  # (2, 2n)
        return eqx.tree_at(
            lambda q: (q.dofs, q.cols, q.w),
            p, (jax.lax.dynamic_update_slice(p.dofs, jnp.stack([dofs[m]] * 2), (slot, zero)),
                jax.lax.dynamic_update_slice(p.cols, cols[m].T, (slot, zero)),
                jax.lax.dynamic_update_slice(p.w, w_new, (slot, zero))))

    def update(p):
        p = jax.lax.fori_loop(jnp.zeros((), jnp.int32), count, add, p)
        ctw = jnp.einsum("ra,kra->rk", p.cols, p.w[:, p.dofs])          # C^T W, (rank, rank)
        s = jnp.eye(rank, dtype=p.w.dtype) - 0.5 * (ctw + ctw.T)
        return eqx.tree_at(lambda q: (q.s_inv, q.used, q.intact),
                           p, (jnp.linalg.inv(s), p.used + 2 * count, net.intact & p.intact))

    go = ~overflow & (count > 0)
    pc = jax.lax.cond(go, update, lambda p: p, pc)
    return pc, jnp.where(go, 2 * count, 0), overflow
