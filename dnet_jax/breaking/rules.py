"""Bond breaking: over-threshold detection and the quasistatic cascade rule.

A bond breaks once its strain ``(l - l0) / l0`` exceeds its threshold ``lam`` (``lam_s`` or
``lam_m``); compression never breaks a bond, and broken bonds stay broken. Breaking flips the
``intact`` mask, so shapes never change and jitted code never recompiles.

The *quasistatic* cascade (the paper's rule, docs/model.md, protocol step 3): while any intact bond
is over its threshold, break the most strained one (largest ``strain / lam``; ties go to the
lowest index) and relax fully with FIRE. Everything runs inside one jitted ``lax.while_loop``.
With ``coarse_tol`` a round relaxes to that looser force first and breaks the next bond from
there where it is clear by a margin; the cascade's last state is always fully relaxed.
The *all* rule (:func:`all_cascade`) breaks every over-threshold bond at once before each
relaxation: faster, and never fewer breaks. The *overdamped* rule (`overdamped_cascade`, in
`dnet_jax.breaking.overdamped`, re-exported here) is the one of the authors' code: overdamped
dynamics
after the first break, testing and breaking bonds at every time step. ``CASCADE_RULES`` names
the three; they are the building blocks of the stretch-to-failure protocol.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..energy import bond_strains
from ..network import SACRIFICIAL, Network
from ..minimise.fire import FireSettings, Minimiser, RelaxResult
from ..minimise.result import unrelaxed


def load_ratio(net: Network, positions, box) -> Float[Array, " b"]:
    """``strain / lam`` for active bonds and ``-inf`` for broken or padding ones, shape ``(b,)``.

    A bond is over its threshold where this exceeds 1.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> from dnet_jax.loading import strained_box
        >>> box = strained_box(net.box, 0.6)
        >>> np.asarray(load_ratio(net, net.positions, box)).round(12).tolist()
        [1.2]
        >>> broken = net.with_intact(net.intact & False)
        >>> np.asarray(load_ratio(broken, net.positions, net.box)).tolist()
        [-inf]
    """
    return jnp.where(net.active, bond_strains(net, positions, box) / net.lam, -jnp.inf)


def over_threshold(net: Network, positions, box) -> Bool[Array, " b"]:
    """Active bonds whose strain exceeds their threshold, shape ``(b,)``.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> from dnet_jax.loading import strained_box
        >>> [np.asarray(over_threshold(net, net.positions, strained_box(net.box, e))).tolist()
        ...  for e in (0.4, 0.6)]                      # threshold lam = 0.5
        [[False], [True]]
    """
    return load_ratio(net, positions, box) > 1.0


def most_strained(net: Network, positions, box):
    """``(index, over, ratio)``: the active bond with the largest ``strain / lam``, whether that
    ratio exceeds 1, and the ratio.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.loading import strained_box
        >>> i, over, ratio = most_strained(ring, ring.positions, strained_box(ring.box, 0.3))
        >>> int(i), bool(over), round(float(ratio), 12)     # the weak bond: 0.3 / 0.2
        (1, True, 1.5)
    """
    r = load_ratio(net, positions, box)
    i = jnp.argmax(r)
    return i, r[i] > 1.0, r[i]


class CascadeResult(eqx.Module):
    """Outcome of a cascade run to completion.

    Attributes:
        network: the network with its new intact mask.
        relax: the last relaxation (positions, energy, forces, converged).
        n_broken: bonds broken in this cascade, ``(2,)``: sacrificial, matrix.
        rounds: break-and-relax rounds.
        fire_steps: minimiser steps (FIRE steps or Newton iterations) summed over the rounds.
        solves, factorizations: sparse solves and factorisations (Newton; 0 for FIRE).
        completed: True when no intact bond is over threshold and every relaxation converged
            (False if ``max_rounds`` ran out or a relaxation did not converge).
        break_ratio: ``strain / lam`` of each bond when it broke (NaN if it has not), ``(b,)``.
        warm: what the minimiser ended with (its ``relax_warm`` state; None for FIRE), for
            the relaxations that follow.

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(CascadeResult)][:4]
        ['network', 'relax', 'n_broken', 'rounds']
    """

    network: Network
    relax: RelaxResult
    n_broken: Int[Array, " 2"]
    rounds: Int[Array, ""]
    fire_steps: Int[Array, ""]
    completed: Bool[Array, ""]
    break_ratio: Float[Array, " b"]
    solves: Int[Array, ""]
    factorizations: Int[Array, ""]
    warm: object = None


class _Rounds(eqx.Module):
    """The carry of a relaxing cascade's break-and-relax rounds (`_cascade`)."""

    network: Network  # with the bonds broken so far
    relax: RelaxResult  # the last relaxation
    broken: Array  # bonds broken, (2,): sacrificial, matrix
    rounds: Array  # break-and-relax rounds
    steps: Array  # minimiser steps
    ok: Array  # every relaxation converged
    ratios: Array  # strain / lam of each bond when it broke, (b,)
    warm: object  # the minimiser's warm start
    work: Array  # solves and factorisations, (2,)
    fresh: Array  # the next pass is the first relaxation, of the given state


def _cascade(net: Network, positions, box, settings: Minimiser, max_rounds: int, break_ratio,
             warm, unfinished, breaking, fallback: Minimiser | None = None,
             factor_limit: int = 0, coarse: Minimiser | None = None, decided=None):
    """The loop both relaxing rules share: relax, then while ``unfinished(net, positions)``
    break bonds (``breaking(net, positions) -> (broken bonds (b,), their ratios (b,))``) and
    relax again. With a ``fallback`` minimiser and ``factor_limit > 0``, the relaxations after
    the cascade's first ``factor_limit`` factorisations run on ``fallback`` (FIRE, which passes
    the Newton ``warm`` through untouched): each factor is held until the jitted call returns.

    The first relaxation (of the given state, as it is) runs as the loop's first pass, so that
    the minimiser appears once in the compiled program: a Newton relaxation is a large
    program, and each call site would be compiled on its own.

    With a ``coarse`` minimiser (FIRE at a looser force tolerance) each round relaxes by it
    first and stops there when ``decided(net, positions)`` (the next bond to break is over its
    threshold by a margin that the rest of the relaxation cannot undo); otherwise the
    relaxation goes on from the coarse state to the full tolerance. A round whose relaxation
    finds nothing more to break always ends at the full tolerance, so the cascade's last
    state, the one recorded, is fully relaxed.
    """
    warm = settings.prepare(net, positions, box) if warm is None else warm
    ratios0 = jnp.full(net.l0.shape, jnp.nan) if break_ratio is None else break_ratio
    zero = jnp.zeros((), jnp.int32)

    def cond(c):
        return c.fresh | (unfinished(c.network, c.relax.positions) & (c.rounds < max_rounds)
                          & c.ok)

    def body(c):
        n, r, broken, k, steps, ok = c.network, c.relax, c.broken, c.rounds, c.steps, c.ok
        ratios, warm, work, fresh = c.ratios, c.warm, c.work, c.fresh
        over, ratio = breaking(n, r.positions)
        over = over & ~fresh  # the first pass relaxes the given state
        n = n.with_intact(n.intact & ~over)
        broken = broken + jnp.stack([jnp.sum(over & (n.kind == SACRIFICIAL)),
                                     jnp.sum(over & (n.kind != SACRIFICIAL))]).astype(jnp.int32)
        if coarse is not None:
            rc, warm = coarse.relax_warm(n, box, r.positions, warm)
            # stop at the coarse state only where it converged, a bond is clear to break (so
            # the cascade goes on: it never ends on a coarse state) and a round is left
            sure = (rc.converged & decided(n, rc.positions)
                    & (k + (~fresh).astype(jnp.int32) < max_rounds))
            r, warm = jax.lax.cond(sure, lambda: (rc, warm),
                                   lambda: settings.relax_warm(n, box, rc.positions, warm))
            taken = rc.steps + jnp.where(sure, 0, r.steps)
        elif fallback is None or factor_limit <= 0:
            r, warm = settings.relax_warm(n, box, r.positions, warm)
            taken = r.steps
        else:
            r, warm = jax.lax.cond(work[1] < factor_limit,
                                   lambda: settings.relax_warm(n, box, r.positions, warm),
                                   lambda: fallback.relax_warm(n, box, r.positions, warm))
            taken = r.steps
        return _Rounds(n, r, broken, k + (~fresh).astype(jnp.int32), steps + taken,
                       (ok | fresh) & r.converged, jnp.where(over, ratio, ratios), warm,
                       work + work_counts(r), jnp.zeros((), bool))

    init = _Rounds(net, unrelaxed(positions), jnp.zeros(2, jnp.int32), zero, zero,
                   jnp.ones((), bool), ratios0, warm, jnp.zeros(2, jnp.int32), jnp.ones((), bool))
    c = jax.lax.while_loop(cond, body, init)
    n, r, broken, k, steps, ok = c.network, c.relax, c.broken, c.rounds, c.steps, c.ok
    ratios, warm, work = c.ratios, c.warm, c.work
    done = ok & ~unfinished(n, r.positions)
    return CascadeResult(network=n, relax=r, n_broken=broken, rounds=k, fire_steps=steps,
                         completed=done, break_ratio=ratios, solves=work[0],
                         factorizations=work[1], warm=warm)


def quasistatic_cascade(net: Network, positions, box, settings: Minimiser = FireSettings(),
                        max_rounds: int = 1_000_000, break_ratio=None, warm=None,
                        fallback: Minimiser | None = None, factor_limit: int = 0,
                        coarse_tol: float = 0.0, coarse_margin: float = 0.01
                        ) -> CascadeResult:
    """Break the most strained over-threshold bond and relax, until none is over threshold.

    ``positions`` should be a relaxed state in ``box`` (it is relaxed first); ``settings`` is
    any minimiser (`relax.FireSettings`, `newton.NewtonSettings`); ``warm`` what it starts from
    (its ``prepare``; made here when ``None``); ``break_ratio`` (``(b,)``, NaN for unbroken
    bonds) is carried over from earlier cascades; after ``factor_limit`` factorisations (if
    above 0) the relaxations run on ``fallback`` instead. Jit-compatible and vmappable.

    ``coarse_tol > 0`` (FIRE only) relaxes each round to that rms force first and breaks the
    next bond from there when the most strained bond is over its threshold by more than
    ``coarse_margin`` in ``strain / lam`` and ahead of the next by as much (the rest of the
    relaxation moves ``strain / lam`` by far less: about 1e-5 typically and 1.5e-3 at most
    between 1e-5 and 1e-6 at ``N_M = 320**2``, docs/paper_size.md); otherwise the round
    relaxes on to ``settings.force_tol``. The bonds broken from a coarse state record its
    ratio. Under ``jax.vmap`` (batched runs) the coarse-or-full choice becomes a select that
    runs both relaxations: there it costs more than it saves.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.loading import strained_box
        >>> from dnet_jax.minimise.fire import FireSettings
        >>> c = quasistatic_cascade(ring, ring.positions, strained_box(ring.box, 0.3),
        ...                         FireSettings(force_tol=1e-10))
        >>> np.asarray(c.network.intact).tolist(), np.asarray(c.n_broken).tolist()
        ([True, False, True], [1, 0])
        >>> bool(c.completed), round(float(c.relax.energy), 12)   # the open chain carries nothing
        (True, 0.0)
    """
    def unfinished(n, s):
        return most_strained(n, s, box)[1]

    def breaking(n, s):
        i, _, ratio = most_strained(n, s, box)
        one = jnp.zeros(n.l0.shape, bool).at[i].set(True)
        return one, jnp.full(n.l0.shape, ratio)

    coarse, decided = None, None
    if coarse_tol > 0:
        if not isinstance(settings, FireSettings) or fallback is not None:
            raise ValueError(f"coarse_tol needs a FIRE cascade (cascade_minimiser='fire' or "
                             f"the FIRE minimiser), got {type(settings).__name__}"
                             f"{' with a fallback' if fallback is not None else ''}")
        if not settings.force_tol < coarse_tol < 1:
            raise ValueError(f"coarse_tol must lie in (force_tol = {settings.force_tol}, 1), "
                             f"got {coarse_tol}")
        if isinstance(coarse_margin, (int, float)) and not 0 < coarse_margin < 1:
            raise ValueError(f"coarse_margin must lie in (0, 1), got {coarse_margin}")
        coarse = dataclasses.replace(settings, force_tol=coarse_tol)

        def decided(n, s):
            q = load_ratio(n, s, box)
            if q.shape[0] < 2:
                return q[0] > 1.0 + coarse_margin
            top = jax.lax.top_k(q, 2)[0]
            return (top[0] > 1.0 + coarse_margin) & (top[0] - top[1] > coarse_margin)

    return _cascade(net, positions, box, settings, max_rounds, break_ratio, warm, unfinished,
                    breaking, fallback, factor_limit, coarse, decided)


def work_counts(r: RelaxResult):
    """``(solves, factorizations)`` of a relaxation as one int32 array.

    Examples:
        >>> from dnet_jax.minimise.fire import relax_result
        >>> r = relax_result(None, 0.0, 0.0, 0.0, steps=5, converged=True, solves=12,
        ...                  factorizations=2)
        >>> work_counts(r).tolist()
        [12, 2]
    """
    return jnp.stack([r.solves, r.factorizations]).astype(jnp.int32)


def all_cascade(net: Network, positions, box, settings: Minimiser = FireSettings(),
                max_rounds: int = 1_000_000, break_ratio=None, warm=None,
                fallback: Minimiser | None = None, factor_limit: int = 0) -> CascadeResult:
    """The faster ``all`` rule: break every over-threshold bond at once, relax, repeat.

    Fewer relaxations than the quasistatic rule, at the price of breaking bonds that the
    quasistatic rule would have unloaded first (it can only break more). Same arguments and
    result type as :func:`quasistatic_cascade`.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> from dnet_jax.loading import strained_box
        >>> from dnet_jax.minimise.fire import FireSettings
        >>> c = all_cascade(ring, ring.positions, strained_box(ring.box, 0.6),
        ...                 FireSettings(force_tol=1e-10))   # every bond over: all break at once
        >>> np.asarray(c.network.intact).tolist(), int(c.rounds)
        ([False, False, False], 1)
    """
    def unfinished(n, s):
        return jnp.any(over_threshold(n, s, box))

    def breaking(n, s):
        ratio = load_ratio(n, s, box)
        return ratio > 1.0, ratio

    return _cascade(net, positions, box, settings, max_rounds, break_ratio, warm, unfinished,
                    breaking, fallback, factor_limit)
