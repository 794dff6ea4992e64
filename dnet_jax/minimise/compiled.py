"""A FIRE relaxation in the compiled loop: `dnet_jax.native.fire_relax` called with the network's
arrays and jax-md's FIRE constants as jax-md holds them.

`dnet_jax.minimise.fire.relax` comes here when its settings resolve to the compiled step
(``FireSettings.step``: ``"compiled"``, or ``"auto"`` for float64 on a CPU;
`fire.resolved_step`). The loop is jax-md's ``fire_descent`` step for step on the analytic
spring forces (`energy.spring_forces`); what it returns is the `RelaxResult` of the XLA loop,
with the energy and force norms computed here by the same functions, so the two agree to the
round-off of their sums (tests/test_compiled_step.py).

jax-md casts each FIRE constant to the smallest float type that holds it
(`jax_md.util.static_cast`: float16 for all of ours, so ``f_alpha = 0.99`` is 0.990234 and the
time steps after the force scaling, ``dt_start / sqrt(force_scale) = 1e-4``, are float16
numbers); :func:`jax_md_constant` gives the same values, which the loop then keeps in float16
as jax-md does.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..energy import spring_constants, total_energy
from ..network import Network, bond_images
from .result import RelaxResult, force_norms, relax_result


def jax_md_constant(x: float) -> float:
    """A FIRE constant as jax-md holds it (the smallest float type that holds it, back as a
    Python float).

    Examples:
        >>> jax_md_constant(0.99), jax_md_constant(0.1 / 1e3)   # float16 values
        (0.990234375, 0.00010001659393310547)
    """
    return float(np.asarray(x, np.min_scalar_type(x)))


def relax_compiled(net: Network, box, s0, settings, mass) -> RelaxResult:
    """`fire.relax` in the compiled loop: the same FIRE steps from fractional positions ``s0``
    (``(n, 2)``, float64) in ``box`` (``(2, 2)``), with the FIRE node ``mass`` (a scalar,
    `fire.stability_mass`) and the `fire.FireSettings` ``settings``.

    Raises:
        ValueError: positions not float64, or not on a CPU (use ``step="xla"`` there).

    Examples:
        >>> import numpy as np
        >>> from dnet_jax import toy
        >>> from dnet_jax.loading import strained_box
        >>> from dnet_jax.minimise.fire import FireSettings
        >>> ring = toy.ring()      # a ring of 3 along y, one weak
        >>> box = strained_box(ring.box, 0.1)
        >>> r = relax_compiled(ring, box, ring.positions, FireSettings(force_tol=1e-10), 1.0)
        >>> bool(r.converged), float(r.rms_force) < 1e-10
        (True, True)
    """
    from .. import native

    if s0.dtype != jnp.float64:
        raise ValueError(f"FireSettings(step='compiled') runs in float64 only, got positions of "
                         f"{s0.dtype}; use step='xla' for float32")
    if jax.default_backend() != "cpu":
        raise ValueError(f"FireSettings(step='compiled') runs on a CPU, the default device is "
                         f"{jax.default_backend()!r}; use step='xla' (or 'auto') there")
    root_c = settings.force_scale**0.5
    s, f, steps = native.fire_relax(
        s0, box, net.bonds, bond_images(net), spring_constants(net), net.l0, net.node_valid,
        mass, force_scale=settings.force_scale,
        dt_start=jax_md_constant(settings.dt_start / root_c),
        dt_max=jax_md_constant(settings.dt_max / root_c), n_min=settings.n_min,
        f_inc=jax_md_constant(settings.f_inc), f_dec=jax_md_constant(settings.f_dec),
        alpha_start=jax_md_constant(settings.alpha_start),
        f_alpha=jax_md_constant(settings.f_alpha), tol=settings.force_tol,
        max_steps=settings.max_steps, threads=settings.threads)
    f_rms, f_max = force_norms(net, f)
    tol = jnp.asarray(settings.force_tol, s0.dtype)
    return relax_result(s, total_energy(net, s, box), f_rms, f_max, steps, f_rms < tol)
