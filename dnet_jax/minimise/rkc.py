"""Runge-Kutta-Chebyshev steps for the overdamped flow ``dr/dt = F(r)`` of a spring network.

The flow is stiff: its Jacobian is ``-H`` (the Hessian), whose eigenvalues run from the
softest elastic modes (``~ 1 / L**2``) to ``lambda_max ~ 4 max_i sum_b k_b``. An explicit
Euler or Heun step is stable only for ``h < 2 / lambda_max``, so following the slow tail of a
cascade takes ``~ lambda_max / lambda_min`` steps, which grows as ``L**2``. The second-order
Runge-Kutta-Chebyshev scheme (Sommeijer, Shampine and Verwer, J. Comput. Appl. Math. 88, 315,
1998) takes ``s`` force evaluations per step and is stable for ``h lambda_max <= beta(s)``,
about ``0.65 s**2`` with the damping ``eps = 2/13``: the evaluations per unit time fall as
``sqrt(lambda_max / h)`` instead of ``lambda_max``. Its stages are a three-term recurrence of
shifted Chebyshev polynomials ``T_j(w0)``, ``w0 = 1 + eps / s**2``; :func:`rkc_stages` picks
``s`` for a step size and :func:`rkc_step` takes one step (with its local error estimate
``0.8 (y_n - y_{n+1}) + 0.4 h (F_n + F_{n+1})``, computed by the caller from the force at the
new state). Pure functions of arrays; ``s`` may be traced (the stages run in a
``lax.fori_loop``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

DAMPING = 2.0 / 13.0
"""The RKC damping ``eps`` (the authors' recommended value: a stability interval of about
``0.653 s**2``, strongly damped along the whole negative real axis)."""
BETA = 0.65
"""Stability interval per squared stage count used to choose ``s`` (a little under 0.653)."""


def rkc_stages(h, rho, max_stages: int = 1000):
    """The stage count ``s >= 2`` that keeps ``h rho`` inside RKC's stability interval
    ``BETA s**2`` (``rho``: a bound on the flow's largest decay rate, ``lambda_max``).

    Examples:
        >>> int(rkc_stages(1.0, 0.5)), int(rkc_stages(100.0, 10.0))    # 0.5 -> 2; 1000 -> 40
        (2, 40)
    """
    s = jnp.ceil(jnp.sqrt(1.0 + h * rho / BETA))
    return jnp.clip(s, 2, max_stages).astype(jnp.int32)


def rkc_step(force, y, fy, h, s, to_y=lambda v: v):
    """One RKC step of ``dy/dt = force(y)`` from ``y`` (``fy = force(y)``, given) of size ``h``
    with ``s`` stages (``s - 1`` new force evaluations). ``to_y`` maps a force-sized increment
    to ``y``'s coordinates (for a network: real displacements to fractional positions).

    Examples:
        The decay ``dy/dt = -y`` to ``t = 1`` in 10 steps of 4 stages, against
        ``exp(-1) = 0.36788`` (second order: the error falls 4 times when ``h`` halves), and
        one step of ``h = 10``, five times past Heun's stability limit ``h = 2``, still decays:

        >>> import jax.numpy as jnp
        >>> y = jnp.ones(1)
        >>> for _ in range(10):
        ...     y = rkc_step(lambda v: -v, y, -y, 0.1, 4)
        >>> round(float(y[0]), 4)
        0.3682
        >>> y = jnp.ones(1)
        >>> bool(abs(float(rkc_step(lambda v: -v, y, -y, 10.0, int(rkc_stages(10.0, 1.0)))[0])) < 1)
        True
    """
    dtype = jnp.result_type(y)
    s_f = jnp.asarray(s, dtype)
    w0 = 1.0 + DAMPING / s_f**2

    def chebyshev(j, c):  # T_j, T_j', T_j'' at w0, from (j - 1, j) to (j, j + 1)
        t0, t1, d0, d1, e0, e1 = c
        return t1, 2 * w0 * t1 - t0, d1, 2 * t1 + 2 * w0 * d1 - d0, e1, 4 * d1 + 2 * w0 * e1 - e0

    one, zero = jnp.ones((), dtype), jnp.zeros((), dtype)
    _, _, _, d_s, _, e_s = jax.lax.fori_loop(1, s, chebyshev, (one, w0, zero, one, zero, zero))
    w1 = d_s / e_s
    b2 = 1.0 / (4.0 * w0**2)  # T_2'' / T_2'**2; b_0 = b_1 = b_2
    y1 = y + to_y(b2 * w1 * h * fy)

    def stage(j, c):
        y_2, y_1, b_2, b_1, t_2, t_1, d_2, d_1, e_2, e_1 = c  # j - 2 and j - 1
        t_j, d_j = 2 * w0 * t_1 - t_2, 2 * t_1 + 2 * w0 * d_1 - d_2
        e_j = 4 * d_1 + 2 * w0 * e_1 - e_2
        b_j = e_j / d_j**2
        mu, nu, mu_t = 2 * b_j * w0 / b_1, -b_j / b_2, 2 * b_j * w1 / b_1
        gamma_t = -(1.0 - b_1 * t_1) * mu_t
        y_j = ((1 - mu - nu) * y + mu * y_1 + nu * y_2
               + to_y(h * (mu_t * force(y_1) + gamma_t * fy)))
        return y_1, y_j, b_1, b_j, t_1, t_j, d_1, d_j, e_1, e_j

    init = (y, y1, b2, b2, one, w0, zero, one, zero, zero)
    return jax.lax.fori_loop(2, s + 1, stage, init)[1]
