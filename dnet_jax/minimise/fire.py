"""Energy minimisation of a network at fixed box with jax-md's FIRE.

Where it runs (``FireSettings.step``): on a CPU in float64, by default, as one compiled C++ loop
that takes jax-md's FIRE steps one for one (`dnet_jax.minimise.compiled`, `dnet_jax.native`:
1.6x to 2.4x faster per step at 128^2 to 320^2, docs/paper_size.md); elsewhere (GPUs, float32,
``step="xla"``) as jax-md's ``fire_descent`` itself, as described here.

FIRE (Bitzek et al., PRL 97, 170201 (2006)) is damped molecular dynamics that mixes the velocity
towards the force direction and adapts its time step. Here ``jax_md.minimize.fire_descent``
runs inside a jitted ``lax.while_loop`` that stops when the rms real-space node force

    sqrt(mean_i |F_i|**2)   (over valid nodes)

falls below ``force_tol`` (the paper's 1e-6) or after ``max_steps``. The result says whether it
converged: where float32 cannot reach the tolerance the answer is ``converged = False``, never a
silent success. Everything is a pure function of ``(network, positions, box)``: it works under
``jax.vmap`` over parameter sets or over padded networks, and a new intact mask never recompiles.

Two details of jax-md's FIRE matter here and are handled:

* Positions are fractional but FIRE must move nodes with the *real* force; the force function
  handed to FIRE is the real-space force and ``shift_fn`` maps the real step back to fractional.
* jax-md's FIRE adds 1e-6 to ``|F|**2`` in its velocity mixing, which spoils the mixing once
  ``|F| < 1e-3``, far above our tolerance. FIRE's trajectory is unchanged by scaling the force by
  ``c`` and the time steps by ``1 / sqrt(c)``; ``FireSettings.force_scale`` (default 1e6) does
  that so the regularisation is negligible.

**The minimiser interface.** Every minimiser is a settings object (an ``eqx.Module`` with a
``force_tol``) with three methods, so that cascades, the stretch protocol and every scene take
*a minimiser*, never a particular one:

* ``relax(net, box, positions=None) -> RelaxResult``: one relaxation;
* ``prepare(net, positions, box) -> warm``: what a chain of relaxations starts from (nothing
  for FIRE; the tangent's sparse factor for Newton,
  :class:`dnet_jax.minimise.newton.NewtonSettings`);
* ``relax_warm(net, box, positions, warm) -> (RelaxResult, warm)``: a relaxation in a chain.

`FireSettings` is the FIRE minimiser (this module); it runs everywhere, GPUs included.

jax-md stores FIRE's constants at the smallest float type that holds them (``util.static_cast``:
``f_alpha = 0.99`` becomes float16 0.99023, ``f_inc = 1.1`` becomes 1.09961); that changes the
FIRE constants in the fourth digit, not the minimum it converges to. The time step is a float16
too (``dt_start / sqrt(force_scale) = 1e-4``): where the force is discontinuous, FIRE's repeated
halvings underflow it to zero and FIRE stops moving. The forces here are smooth (each bond keeps
its fixed image, `dnet_jax.network.bond_images`, and positions are never wrapped), so that does
not happen; jax-md's arithmetic is kept (the time step in float64 takes another path at states
with two equilibria, benchmarks/LOG.md).
"""

from __future__ import annotations


import numbers

import equinox as eqx
import jax
import jax.numpy as jnp
from .._jax_md import minimize, space

from ..energy import spring_forces, total_energy
from .result import Minimiser, RelaxResult, force_norms, only_flat, relax_result  # noqa: F401
from ..network import Network


STEPS = ("auto", "xla", "compiled")
"""Where a FIRE relaxation runs (`FireSettings.step`)."""

_BACKEND_FIELDS = ("step", "threads")
"""`FireSettings` fields that choose how, not what, it computes: not in the flat form."""

_FLAT_NAMES = {"force_tol": "force_tol", "max_steps": "max_fire_steps",
               "alpha_start": "fire_alpha"}
"""`FireSettings` field -> its name in the flat protocol form (the rest stay at their defaults)."""


class FireSettings(eqx.Module):
    """FIRE parameters and stopping rule (static: a change recompiles, a new network does not).

    Attributes:
        force_tol: stop when the rms node force is below this (stress x length units).
        max_steps: stop after this many FIRE steps and report ``converged = False``.
        dt_start, dt_max: initial and largest time step (mass 1).
        n_min, f_inc, f_dec, alpha_start, f_alpha: the usual FIRE constants (Bitzek et al.).
        force_scale: internal force scaling that keeps jax-md's 1e-6 regularisation negligible
            (trajectory-neutral; see the module docstring).
        stable_dt: cap the time step below the velocity-Verlet stability limit of the
            network's stiffest mode (:func:`stability_mass`); without it a stiff matrix
            (``mu_m`` of 1 and more) at large strain makes FIRE oscillate without converging.
        step: where the FIRE loop runs: ``"xla"`` (jax-md's ``fire_descent`` in a jitted
            ``lax.while_loop``; every platform, float32 and float64), ``"compiled"`` (the
            same steps as one C++ loop, an XLA FFI custom call: CPU and float64 only,
            `dnet_jax.native`; equal to round-off, 1.6x faster per step at ``N_M = 128**2``
            and 2.4x at ``320**2``) or ``"auto"`` (the default: compiled for float64 on a CPU
            where the library builds, else XLA; :func:`resolved_step`). Not a physics
            setting: run files save it beside the protocol, not in it.
        threads: threads of the compiled step's bond sweep, 1 to 64 (the compiled step only;
            2 pays at ``N_M = 320**2``, 1.3x, and costs below: docs/paper_size.md).

    Examples:
        >>> s = FireSettings(force_tol=1e-10)
        >>> s.force_tol, s.max_steps, s.dt_max
        (1e-10, 200000, 0.4)
        >>> FireSettings(force_tol=-1.0)
        Traceback (most recent call last):
        ...
        ValueError: force_tol must lie in (0, 1), got -1.0
    """

    force_tol: float = eqx.field(static=True, default=1e-6)
    max_steps: int = eqx.field(static=True, default=200_000)
    dt_start: float = eqx.field(static=True, default=0.1)
    dt_max: float = eqx.field(static=True, default=0.4)
    n_min: int = eqx.field(static=True, default=5)
    f_inc: float = eqx.field(static=True, default=1.1)
    f_dec: float = eqx.field(static=True, default=0.5)
    alpha_start: float = eqx.field(static=True, default=0.1)
    f_alpha: float = eqx.field(static=True, default=0.99)
    force_scale: float = eqx.field(static=True, default=1e6)
    stable_dt: bool = eqx.field(static=True, default=True)
    step: str = eqx.field(static=True, default="auto")
    threads: int = eqx.field(static=True, default=1)

    def __check_init__(self):
        if not (0 < self.force_tol < 1):
            raise ValueError(f"force_tol must lie in (0, 1), got {self.force_tol}")
        if not (isinstance(self.max_steps, int) and self.max_steps >= 1):
            raise ValueError(f"max_steps must be an integer >= 1, got {self.max_steps}")
        if not (0 < self.dt_start <= self.dt_max):
            raise ValueError("need 0 < dt_start <= dt_max")
        if not (0 < self.f_dec < 1 < self.f_inc):
            raise ValueError("need 0 < f_dec < 1 < f_inc")
        if not (0 < self.alpha_start < 1 and 0 < self.f_alpha <= 1):
            raise ValueError("need 0 < alpha_start < 1 and 0 < f_alpha <= 1")
        if not self.force_scale > 0:
            raise ValueError("force_scale must be > 0")
        if self.step not in STEPS:
            raise ValueError(f"step must be one of {STEPS}, got {self.step!r}")
        if (isinstance(self.threads, bool) or not isinstance(self.threads, numbers.Integral)
                or not 1 <= self.threads <= 64):
            raise ValueError(f"threads must be an integer in [1, 64], got {self.threads!r}")

    def relax(self, net: Network, box, positions=None) -> "RelaxResult":
        """The minimiser interface: relax ``net`` in ``box`` by FIRE (see :func:`relax`)."""
        return relax(net, box, positions, self)

    def prepare(self, net: Network, positions, box):
        """What the next relaxations start from (nothing for FIRE; a factor for Newton)."""
        return None

    def relax_warm(self, net: Network, box, positions, warm):
        """Relax, carrying ``warm`` along (unused by FIRE); returns ``(RelaxResult, warm)``."""
        return relax(net, box, positions, self), warm

    name = "fire"
    needs_float64 = False
    carries_warm = False
    """FIRE carries nothing from one event to the next."""
    batchable = True
    """FIRE runs under ``jax.vmap`` (vmapped batches of networks, GPUs)."""

    @property
    def fire(self) -> "FireSettings":
        """The FIRE settings of FIRE relaxations beside this minimiser's: itself."""
        return self

    def flat(self) -> dict:
        """The flat protocol fields of this minimiser (`scenes.protocol`); raises
        ``ValueError`` for settings the flat form has no field for.

        Examples:
            >>> FireSettings(force_tol=1e-8).flat()
            {'minimiser': 'fire', 'force_tol': 1e-08, 'max_fire_steps': 200000, 'fire_alpha': 0.1}
        """
        only_flat(self, (*_FLAT_NAMES, *_BACKEND_FIELDS))
        return {"minimiser": self.name,
                **{name: getattr(self, field) for field, name in _FLAT_NAMES.items()}}

    @classmethod
    def from_flat(cls, flat: dict) -> "FireSettings":
        """The FIRE minimiser of flat protocol fields (the rest at their defaults).

        Examples:
            >>> FireSettings.from_flat({"force_tol": 1e-8, "fire_alpha": 0.2}).alpha_start
            0.2
        """
        return cls(**{field: flat[name] for field, name in _FLAT_NAMES.items() if name in flat})

    def run_event(self, event, n_nodes: int, warm=None):
        """Run one jitted event, ``event(minimiser, warm) -> (state, event, warm)`` (FIRE needs
        no host-side care; `NewtonSettings.run_event` has some)."""
        return event(self, warm)

    holds_factors = False
    """Whether its warm starts hold sparse factors that live to the end of a jitted call (the
    cascades bound how many: `scenes.parts.Cascade.factor_limit`)."""

    exact_tangent = False
    """FIRE has no strain tangent: the event kernel extrapolates the last step's velocity."""

    def no_warm(self, net: Network, positions):
        """The warm start of an event that starts afresh (nothing for FIRE)."""
        return None

    def event_start(self, net: Network, positions, box, affine_force, velocity, warm):
        """``(warm, ds/deps, solves, factorisations)`` at the start of an event: FIRE keeps the
        last step's non-affine ``velocity`` and does no linear algebra."""
        return self.prepare(net, positions, box), velocity, 0, 0


def stability_mass(net: Network, positions, box, dt_max: float):
    """FIRE node mass that keeps ``dt_max`` inside the velocity-Verlet stability limit.

    MD with mass ``m`` and step ``dt`` follows the same trajectory as mass 1 and step
    ``dt / sqrt(m)`` (FIRE's velocity mixing is scale-free), so a mass is a time-step cap
    without touching jax-md's FIRE. The limit is ``dt < 2 / sqrt(lambda_max)``; Gershgorin's
    bound ``lambda_max <= max_i 2 sum_{b at i} (k_b + |T_b| / l_b)`` over each node's bonds
    gives ``m = max(1, (dt_max sqrt(lambda_bound) / (2 c))**2)``. The bound overestimates
    ``lambda_max`` (by about 1.5x on generated networks), and ``c = 1.2`` uses part of that
    slack: it is the smallest value at which the default networks (``mu_m = 0.2``, up to
    ``eps = 2``) keep ``m = 1``, so their runs are unchanged, while ``mu_m = 1`` gets ``m`` of
    about 1.3 at rest and 2.4 at ``eps = 2`` (where ``dt_max = 0.4`` made FIRE oscillate).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> net = toy.one_bond()    # one bond along y, at rest

        >>> float(stability_mass(net, net.positions, net.box, dt_max=0.4))   # soft: no cap
        1.0
        >>> from dnet_jax.network import make_network
        >>> stiff = make_network(net.positions, net.box, net.bonds, l0=0.6, mu=100.0, lam=0.5,
        ...                      kind=0)
        >>> round(float(stability_mass(stiff, net.positions, net.box, dt_max=0.4)), 3)
        9.259
    """
    from ..energy import bond_vectors, spring_constants

    d = bond_vectors(net, positions, box)
    l = jnp.linalg.norm(d, axis=-1)
    k = spring_constants(net)
    t = jnp.abs(k * (l - net.l0)) / jnp.where(l > 0, l, 1.0)
    row = 2.0 * (k + t)
    n = positions.shape[0]
    bound = jnp.max(jax.ops.segment_sum(row, net.bonds[:, 0], n)
                    + jax.ops.segment_sum(row, net.bonds[:, 1], n))
    return jnp.maximum(1.0, (dt_max * jnp.sqrt(bound) / (2.0 * _STABILITY_SLACK)) ** 2)


_STABILITY_SLACK = 1.2


def fire_minimizer(force_fn, shift_fn, settings: FireSettings):
    """jax-md FIRE on ``force_fn`` with the trajectory-neutral force scaling of the settings.

    Returns ``(init_fn, apply_fn, unscale)``; ``unscale(state.force)`` is the physical force.

    Examples:
        FIRE on a single node in a harmonic well, ``F = -x`` (jax-md's free space):

        >>> import jax.numpy as jnp
        >>> from jax_md import space
        >>> _, shift = space.free()
        >>> init, apply, unscale = fire_minimizer(lambda x: -x, shift, FireSettings())

        >>> state = init(jnp.array([[1.0, -0.5]]))
        >>> for _ in range(200):
        ...     state = apply(state)
        >>> x, f = state.position, unscale(state.force)
        >>> float(jnp.abs(x).max()) < 1e-6, float(jnp.abs(f).max()) < 1e-6
        (True, True)
    """
    c = settings.force_scale
    root_c = c**0.5

    def scaled_force(x, **kwargs):
        return c * force_fn(x, **kwargs)

    init, apply = minimize.fire_descent(
        scaled_force, shift_fn, dt_start=settings.dt_start / root_c,
        dt_max=settings.dt_max / root_c, n_min=settings.n_min, f_inc=settings.f_inc,
        f_dec=settings.f_dec, alpha_start=settings.alpha_start, f_alpha=settings.f_alpha)
    return init, apply, lambda f: f / c


class _Descent(eqx.Module):
    """The FIRE loop's carry: jax-md's `FireDescentState` and the steps so far."""

    state: object
    steps: object


def relax(net: Network, box, positions=None,
          settings: FireSettings = FireSettings()) -> RelaxResult:
    """Minimise the spring energy over node positions at fixed ``box`` with FIRE.

    Args:
        net: network; its ``positions`` are the start unless ``positions`` is given.
        box: current box, shape ``(2, 2)`` (e.g. ``strained_box(net.box, eps)``).
        positions: optional fractional start positions, shape ``(n, 2)``.
        settings: FIRE settings and stopping rule.

    Returns:
        A `RelaxResult`. Jit-compatible and vmappable; wrap in ``jax.jit`` (or use
        :func:`relax_jit`) for speed.

    Examples:
        A ring of three springs along y, stretched by 10 % from a displaced start, relaxes
        to the uniform state: ``Sigma_yy = 3 T l / A = 3 (0.1) (1.1) / 9``.

        >>> import numpy as np
        >>> from dnet_jax.energy import stress_yy
        >>> from dnet_jax.loading import strained_box
        >>> from dnet_jax.network import make_network
        >>> ring = make_network([[0.5, 1 / 6], [0.5, 0.5], [0.5, 5 / 6]], 3.0 * np.eye(2),
        ...                     [[0, 1], [1, 2], [2, 0]], l0=1.0, mu=1.0, lam=0.5, kind=0)
        >>> box = strained_box(ring.box, 0.1)
        >>> r = relax_jit(ring, box, ring.positions + np.array([[0.0, 0.01], [0, 0], [0, 0]]),
        ...               FireSettings(force_tol=1e-10))     # relax, compiled once
        >>> bool(r.converged), round(float(stress_yy(ring, r.positions, box)[0]), 9)
        (True, 0.036666667)
    """
    s0 = net.positions if positions is None else positions
    mass = (stability_mass(net, s0, box, settings.dt_max) if settings.stable_dt
            else jnp.ones((), s0.dtype))
    if resolved_step(settings, s0.dtype) == "compiled":
        from .compiled import relax_compiled

        return relax_compiled(net, box, s0, settings, mass)
    # unwrapped: positions move continuously from the reference (`network.bond_images`)
    _, shift = space.periodic_general(box, fractional_coordinates=True, wrapped=False)

    def force(s):  # the analytic spring forces: -grad of the jax-md energy
        return spring_forces(net, s, box)[0]

    init, apply, unscale = fire_minimizer(force, shift, settings)
    tol = jnp.asarray(settings.force_tol, s0.dtype)

    def rms(state):
        return force_norms(net, unscale(state.force))[0]

    def cond(c):
        return (rms(c.state) >= tol) & (c.steps < settings.max_steps)

    def body(c):
        return _Descent(apply(c.state), c.steps + 1)

    state0 = init(s0, mass=mass)
    c = jax.lax.while_loop(cond, body, _Descent(state0, jnp.zeros((), jnp.int32)))
    state, steps = c.state, c.steps
    f_rms, f_max = force_norms(net, unscale(state.force))
    return relax_result(state.position, total_energy(net, state.position, box), f_rms, f_max,
                        steps, f_rms < tol)


def resolved_step(settings: FireSettings, dtype) -> str:
    """``"xla"`` or ``"compiled"``: where ``settings`` runs a relaxation in ``dtype`` here
    (``step="auto"``: compiled for float64 on a CPU where `dnet_jax.native` builds).

    Examples:
        >>> import jax.numpy as jnp
        >>> resolved_step(FireSettings(step="xla"), jnp.float64)
        'xla'
        >>> resolved_step(FireSettings(), jnp.float32)             # float32: XLA
        'xla'
    """
    if settings.step != "auto":
        return settings.step
    if jnp.dtype(dtype) != jnp.float64 or jax.default_backend() != "cpu":
        return "xla"
    from .. import native

    return "compiled" if native.available() else "xla"


relax_jit = jax.jit(relax)
