"""Stiffness-versus-toughness design of the matrix network by gradient descent (optax).

The paper's design goals for a double network are (i) stiffness inherited from the sacrificial
network, "significantly greater than that of the matrix" (``G_D = 3.11 G_M`` at its compromise):
a large stiffness gain ``G_D / G_M_alone`` over the matrix network alone; and (ii) toughness,
which it traces to a small stress propagator between sacrificial neighbours. A stiffer matrix
helps (ii) and hurts (i): that is the trade-off. (At fixed ``mu_s`` the absolute ``G_D`` *rises*
with matrix stiffness, so "maximise G_D" alone has no trade-off. The sacrificial share
``G_S / G_D`` of Fig. 4e, f is reported but not optimised: a non-uniform matrix can make the
matrix part of the slope negative and the share exceed 1, which an optimiser exploits.)

The design variables set every matrix bond's stiffness,

    mu_b = exp(log_mu_m + sum_k w_k phi_k(b)),

with ``log_mu_m`` a uniform level and ``w`` the weights of local, isotropic structural
features ``phi`` (:func:`matrix_features`: does the bond touch a sacrificial node; its rest
length).
With ``w = 0`` this is the paper's uniform ``mu_m``; with features it is a spatial field that
depends on local structure only, so a design found on one network applies to any other (and is
verified on fresh seeds, not on the network it was fitted to).

For each bound ``A_max`` on the toughness surrogate (``surrogate.neighbour_amplitude``), Adam
minimises ``-log(G_D / G_M_alone) + penalty * log(A / A_max)**2``. The objectives conflict, so the
bound is
active at the optimum; imposing it as an equality penalty (log: scale-free) converges far better
than a one-sided penalty, whose huge early gradients stall Adam's step size once feasible. Both
terms are linear-response
quantities with implicit gradients (CG solves), so a step costs a few batched CG solves and no
FIRE.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..network import MATRIX, Network
from ..response.linear import CGSettings, moduli
from .surrogate import NeighbourWeights, neighbour_amplitude

FEATURES = ("touches_sacrificial", "rest_length")


def matrix_features(net: Network) -> Float[Array, "b 2"]:
    """Structural features of each bond, shape ``(b, 2)`` (zero for sacrificial bonds): 1 if
    a matrix bond has an end on a sacrificial node (else 0), and its rest length relative to
    the mean matrix rest length, ``l0 / <l0> - 1``.

    Both are isotropic on purpose. An orientation feature (how y-aligned a bond is) lets the
    optimiser make the matrix soft along the stretch only: the matrix alone then has almost
    no modulus in that one direction and any stiffness ratio blows up (observed: gains of
    -160 to +130 on verification networks), a design that is not stiffer in any useful sense.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> ring = toy.ring()      # a ring of 3 along y, one weak

        >>> np.asarray(matrix_features(ring)).tolist()     # no matrix bonds: all zero
        [[0.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    """
    b = np.asarray(net.bonds)
    in_s = np.asarray(net.in_sacrificial)
    m = np.asarray(net.kind) == MATRIX
    l0 = np.asarray(net.l0)
    rel = l0 / (l0[m].mean() if m.any() else 1.0) - 1.0
    phi = np.stack([(in_s[b[:, 0]] | in_s[b[:, 1]]).astype(float), rel], 1)
    return jnp.asarray(np.where(m[:, None], phi, 0.0), net.mu.dtype)


class Design(eqx.Module):
    """Matrix stiffness design: ``mu_b = exp(log_mu_m + features_b . weights)`` on matrix bonds.

    Attributes:
        log_mu_m: log of the uniform matrix stiffness (``mu_s = 1`` is the unit).
        weights: feature weights, shape ``(2,)`` (see :data:`FEATURES`); zeros: uniform matrix.

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.double_network()   # the stored N_M = 400 double network (mu_m = 0.2)

        >>> d = Design.uniform(0.5)                  # the paper's uniform matrix: no field
        >>> {k: round(v, 12) for k, v in d.as_dict().items()}
        {'mu_m': 0.5, 'w_touches_sacrificial': 0.0, 'w_rest_length': 0.0}
        >>> mu = np.asarray(d.apply(net).mu)
        >>> sorted(set(mu.round(12).tolist()))       # sacrificial bonds keep mu_s = 1
        [0.5, 1.0]
    """

    log_mu_m: Float[Array, ""]
    weights: Float[Array, " 2"]

    @staticmethod
    def uniform(mu_m: float) -> "Design":
        return Design(jnp.log(jnp.asarray(mu_m, float)), jnp.zeros(len(FEATURES)))

    def apply(self, net: Network, features=None) -> Network:
        """``net`` with this design's matrix stiffnesses (differentiable in the design)."""
        phi = matrix_features(net) if features is None else features
        mu = jnp.exp(self.log_mu_m + phi @ self.weights)
        return net.with_params(mu=jnp.where(net.kind == MATRIX, mu, net.mu))

    def as_dict(self) -> dict:
        out = {"mu_m": float(jnp.exp(self.log_mu_m))}
        out.update({f"w_{k}": float(w) for k, w in zip(FEATURES, self.weights)})
        return out


class Objectives(eqx.Module):
    """The two design objectives of a network and the moduli behind the first.

    Attributes:
        gain: ``G_D / G_M_alone``, the stiffness gained over the matrix network alone (the
            paper's ``G_D = 3.11 G_M`` at its compromise; larger: stiffness (i)).
        amplitude: the toughness surrogate ``A`` (smaller: toughness (ii)).
        share: ``G_S / G_D``, the sacrificial share of the double network's modulus (Fig. 4e,
            f); reported, not optimised: with a non-uniform matrix the matrix part of the slope
            can turn negative and the share exceed 1.
        G_D, G_M_alone: the double network's and the matrix network's moduli (stress units).
        converged: every CG solve behind them converged.

    Examples:
        >>> import dataclasses
        >>> [f.name for f in dataclasses.fields(Objectives)]
        ['gain', 'amplitude', 'share', 'G_D', 'G_M_alone', 'converged']
    """

    gain: Float[Array, ""]
    amplitude: Float[Array, ""]
    share: Float[Array, ""]
    G_D: Float[Array, ""]
    G_M_alone: Float[Array, ""]
    converged: Array


def objectives(net: Network, setup: NeighbourWeights,
               cg: CGSettings = CGSettings(rtol=1e-10)) -> Objectives:
    """Both objectives of ``net`` by linear response (differentiable in its stiffnesses).

    Examples:
        The paper's compromise (``mu_m = 0.2``) on the stored network: the double network is
        about 3.2 times stiffer than its matrix alone (the paper: 3.11 at N_M = 320^2).

        >>> import jax
        >>> from dnet_jax import toy
        >>> from dnet_jax.design import surrogate
        >>> from dnet_jax.response.propagator import PropagatorSettings
        >>> net = toy.double_network()   # the stored N_M = 400 double network (mu_m = 0.2)
        >>> setup = surrogate.neighbour_setup(net, PropagatorSettings(n_origins=20, half_width=1))

        >>> ob = jax.jit(objectives)(net, setup)
        >>> round(float(ob.gain), 3), round(float(ob.share), 3), round(float(ob.amplitude), 4)
        (3.205, 0.663, 0.0769)
        >>> round(float(ob.G_D / ob.G_M_alone - ob.gain), 12), bool(ob.converged)
        (0.0, True)
    """
    m = moduli(net, settings=cg)
    alone = moduli(net.only_kind(MATRIX), settings=cg)
    a, ok = neighbour_amplitude(net, setup, cg)
    return Objectives(gain=m.G / alone.G, amplitude=a, share=m.G_sacrificial / m.G, G_D=m.G,
                      G_M_alone=alone.G,
                      converged=ok & m.solve.converged & alone.solve.converged)


class DesignSettings(eqx.Module):
    """Optimiser settings: Adam steps and rate (on the log-stiffness variables), the penalty
    weight of the surrogate bound, whether the feature weights move (``field``) or only the
    uniform level, the allowed range of the level, the largest log-factor ``max_spread`` by
    which the field may move one bond from the level (ln 10: within a decade), and the CG
    settings (tolerance 1e-8: the objectives to ~1e-8, ample for an optimiser; the final
    objectives are re-evaluated with it too; preconditioned by a CHOLMOD factor of the
    stress-free Hessian, much faster than block Jacobi for the surrogate
    (``docs/gradients.md``); ``"jacobi"`` where no CHOLMOD runs, e.g. on a GPU).

    Examples:
        >>> s = DesignSettings(steps=20)
        >>> s.steps, s.learning_rate, s.penalty, s.cg.preconditioner
        (20, 0.1, 20.0, 'cholmod')
        >>> DesignSettings(mu_range=(1.0, 0.1))
        Traceback (most recent call last):
        ...
        ValueError: mu_range must satisfy 0 < low < high, got (1.0, 0.1)
    """

    steps: int = eqx.field(static=True, default=100)
    learning_rate: float = eqx.field(static=True, default=0.1)
    penalty: float = eqx.field(static=True, default=20.0)
    field: bool = eqx.field(static=True, default=True)
    mu_range: tuple = eqx.field(static=True, default=(1e-3, 1e2))
    max_spread: float = eqx.field(static=True, default=float(np.log(10.0)))
    cg: CGSettings = CGSettings(rtol=1e-8, preconditioner="cholmod")

    def __check_init__(self):
        if self.steps < 1 or self.learning_rate <= 0 or self.penalty <= 0:
            raise ValueError("steps must be >= 1 and learning_rate, penalty > 0")
        if not (0 < self.mu_range[0] < self.mu_range[1]):
            raise ValueError(f"mu_range must satisfy 0 < low < high, got {self.mu_range}")


def _optimizer(settings: DesignSettings):
    import optax

    # cosine decay to 5 % of the rate: large early steps, then a settled optimum
    return optax.adam(optax.cosine_decay_schedule(settings.learning_rate, settings.steps, 0.05))


def _loss(d: Design, net, setup, phi, amplitude_max, settings: DesignSettings):
    if not settings.field:
        d = eqx.tree_at(lambda x: x.weights, d, jax.lax.stop_gradient(d.weights))
    ob = objectives(d.apply(net, phi), setup, settings.cg)
    return -jnp.log(ob.gain) + settings.penalty * jnp.log(ob.amplitude / amplitude_max) ** 2, ob


@eqx.filter_jit
def _step(d: Design, state, net, setup, phi, amplitude_max, settings: DesignSettings):
    """One Adam step (compiled once per network shape and settings; the bound is traced)."""
    import optax

    (loss, ob), g = jax.value_and_grad(_loss, has_aux=True)(d, net, setup, phi, amplitude_max,
                                                            settings)
    updates, state = _optimizer(settings).update(g, state, d)
    d = optax.apply_updates(d, updates)
    # keep every matrix stiffness in range: clip the level, then the field's spread
    lo, hi = np.log(settings.mu_range[0]), np.log(settings.mu_range[1])
    spread = jnp.abs(phi) @ jnp.abs(d.weights)
    level = jnp.clip(d.log_mu_m, lo, hi)
    w = d.weights * jnp.minimum(1.0, settings.max_spread / jnp.maximum(jnp.max(spread), 1e-12))
    return Design(level, w), state, loss, ob


_objectives_jit = eqx.filter_jit(lambda d, net, setup, phi, cg: objectives(d.apply(net, phi),
                                                                            setup, cg))


def optimise(net: Network, setup: NeighbourWeights, amplitude_max: float,
             start: Design | None = None, settings: DesignSettings = DesignSettings()):
    """Maximise the stiffness gain ``G_D / G_M_alone`` subject to ``A = amplitude_max`` (the
    bound, active at the optimum) with optax Adam: the loss is
    ``-log(gain) + settings.penalty * log(A / A_max)**2``.

    Returns ``(design, objectives, history)``; ``history`` is a list of per-step dicts
    (``gain``, ``share``, ``amplitude``, ``loss``). The level is clipped to
    ``settings.mu_range`` and the field to ``settings.max_spread``.

    Examples:
        Three Adam steps towards a surrogate 20 % below the compromise's: the design moves
        ``A`` down from 0.0769, at a cost in stiffness gain (from 3.205).

        >>> from dnet_jax import toy
        >>> from dnet_jax.design import surrogate
        >>> from dnet_jax.response.propagator import PropagatorSettings
        >>> net = toy.double_network()   # the stored N_M = 400 double network (mu_m = 0.2)
        >>> setup = surrogate.neighbour_setup(net, PropagatorSettings(n_origins=20, half_width=1))

        >>> d, ob, history = optimise(net, setup, 0.8 * 0.0769, settings=DesignSettings(steps=3))
        >>> len(history), bool(ob.converged)
        (3, True)
        >>> bool(float(ob.amplitude) < 0.0769), bool(float(ob.gain) < 3.205)
        (True, True)
    """
    if not amplitude_max > 0:
        raise ValueError(f"amplitude_max must be > 0, got {amplitude_max}")
    phi = matrix_features(net)
    design = Design.uniform(0.2) if start is None else start
    design = Design(jnp.asarray(design.log_mu_m, net.mu.dtype),
                    jnp.asarray(design.weights, net.mu.dtype))
    bound = jnp.asarray(amplitude_max, net.mu.dtype)
    state = _optimizer(settings).init(design)
    history = []
    for _ in range(settings.steps):
        design, state, loss, ob = _step(design, state, net, setup, phi, bound, settings)
        history.append({"loss": float(loss), "gain": float(ob.gain), "share": float(ob.share),
                        "amplitude": float(ob.amplitude)})
    final = _objectives_jit(design, net, setup, phi, settings.cg)
    return design, final, history


def pareto_front(net: Network, setup: NeighbourWeights, bounds,
                 settings: DesignSettings = DesignSettings()) -> list[dict]:
    """:func:`optimise` for each surrogate bound in ``bounds``, each from the previous
    optimum (a continuation along the front). Returns one dict per bound: the bound, the
    design (``mu_m`` and feature weights), ``gain``, ``share``, ``amplitude``, ``G_D``,
    ``G_M_alone``, ``converged``.

    Examples:
        >>> from dnet_jax import toy
        >>> from dnet_jax.design import surrogate
        >>> from dnet_jax.response.propagator import PropagatorSettings
        >>> net = toy.double_network()   # the stored N_M = 400 double network (mu_m = 0.2)
        >>> setup = surrogate.neighbour_setup(net, PropagatorSettings(n_origins=20, half_width=1))

        >>> rows = pareto_front(net, setup, [0.07, 0.06], DesignSettings(steps=3, field=False))
        >>> [r["bound"] for r in rows]                   # the loosest bound first
        [0.07, 0.06]
        >>> loose, tight = rows
        >>> bool(loose["amplitude"] > tight["amplitude"]), bool(loose["gain"] > tight["gain"])
        (True, True)

        A tighter bound on the surrogate (more toughness) costs stiffness: the trade-off.
    """
    rows, start = [], None
    for bound in sorted(bounds, reverse=True):
        design, ob, hist = optimise(net, setup, float(bound), start, settings)
        rows.append({"bound": float(bound), **design.as_dict(), "gain": float(ob.gain),
                     "share": float(ob.share), "amplitude": float(ob.amplitude),
                     "G_D": float(ob.G_D), "G_M_alone": float(ob.G_M_alone),
                     "converged": bool(ob.converged), "final_loss": hist[-1]["loss"],
                     "design": design})
        start = design
    return rows
