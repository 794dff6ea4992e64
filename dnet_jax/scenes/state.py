"""What a stretch run carries from event to event (`StretchState`, and `initial_state`, where a
run starts) and what it records at each (`Event`): immutable pytrees, the same in a single
run, a vmapped batch and a run file (`dnet_jax.records.runfile.FIELDS` are `Event`'s fields).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..network import Network


class StretchState(eqx.Module):
    """Where a stretch run stands: the network (with its intact mask), the relaxed fractional
    positions ``(n, 2)``, the strain of that equilibrium, and whether the run has stopped (a
    stopped member of a vmapped batch takes zero-length steps that cost a few force
    evaluations and change nothing), each bond's ``strain / lam`` when it broke (NaN while
    intact) and the non-affine velocity ``ds/deps`` ``(n, 2)`` of the last plain step (after a
    break: zero, or with ``warm_start="chord"`` the chord to the crossing before the cascade;
    used by ``warm_start="extrapolate"`` and ``"chord"``).

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(StretchState)]
        ['network', 'positions', 'eps', 'done', 'break_ratio', 'velocity']
    """

    network: Network
    positions: Float[Array, "n 2"]
    eps: Float[Array, ""]
    done: Bool[Array, ""]
    break_ratio: Float[Array, " b"]
    velocity: Float[Array, "n 2"]

    def unpad(self) -> "StretchState":
        """The state without the padding of `network.pad` (host-side; one member of a
        batch, e.g. ``tree_map(lambda x: x[i], states)``)."""
        from ..network import unpad

        net = unpad(self.network)
        n, b = net.n_nodes, net.n_bonds
        return StretchState(net, self.positions[:n], self.eps, self.done,
                            self.break_ratio[:b], self.velocity[:n])


class Event(eqx.Module):
    """One recorded equilibrium (after a plain step, or after a break and its cascade).

    Attributes:
        eps: strain of the equilibrium.
        broke: whether a bond broke at this strain (a cascade of at least one bond).
        sigma_before: ``Sigma_yy`` (total, sacrificial, matrix) just before the first break.
        stress: stress tensors after the event, ``(3, 2, 2)``: total, sacrificial, matrix.
        energy: spring energy after the event.
        n_broken: bonds broken in this event, ``(2,)``: sacrificial, matrix.
        n_intact: intact bonds after the event, ``(2,)``: sacrificial, matrix.
        relaxations: relaxations used (trial step, root-finding probes, cascade rounds).
        fire_steps: minimiser steps used in total (FIRE steps, or Newton iterations plus the
            FIRE steps of any fallback).
        converged: every relaxation of the event met ``force_tol``.
        bracket: width of the final strain bracket of the root finding (0 if none was needed).
        n_over: bonds over threshold at ``eps`` before the cascade (1 after a root finding
            that isolated a single break; 0 for a plain step).
        solves, factorizations: sparse solves and Cholesky factorisations (Newton; 0 for FIRE).
        psd_retry: Newton only: CHOLMOD rejected a factor somewhere in the event, which was
            recomputed with a safer one (:func:`advance_host`).
        energy_before: spring energy at ``eps`` just before the first break (``energy`` for a
            plain step): what the event's breaks release is ``energy_before - energy``.
        conjugate_before: the work-conjugate stress there (`Loading.conjugate`, per unit
            reference area): with the one after the last event it integrates the work done
            along the step.

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(Event)][:5]
        ['eps', 'broke', 'sigma_before', 'stress', 'energy']
    """

    eps: Float[Array, ""]
    broke: Bool[Array, ""]
    sigma_before: Float[Array, " 3"]
    stress: Float[Array, "3 2 2"]
    energy: Float[Array, ""]
    n_broken: Int[Array, " 2"]
    n_intact: Int[Array, " 2"]
    relaxations: Int[Array, ""]
    fire_steps: Int[Array, ""]
    converged: Bool[Array, ""]
    bracket: Float[Array, ""]
    n_over: Int[Array, ""]
    solves: Int[Array, ""]
    factorizations: Int[Array, ""]
    psd_retry: Bool[Array, ""]
    energy_before: Float[Array, ""]
    conjugate_before: Float[Array, ""]


def initial_state(net: Network, eps: float = 0.0) -> StretchState:
    """A stretch state at strain ``eps`` from the network's own (relaxed) positions.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> s = initial_state(ring, 0.1)
        >>> round(float(s.eps), 12), s.positions.shape, bool(s.done)
        (0.1, (3, 2), False)
    """
    return StretchState(net, net.positions, jnp.asarray(eps, net.positions.dtype),
                        jnp.zeros((), bool), jnp.full(net.l0.shape, jnp.nan, net.l0.dtype),
                        jnp.zeros_like(net.positions))
