"""Minimisers: settings objects (``eqx.Module``) that relax a network at a fixed boundary
condition and own everything about themselves.

`fire` (`FireSettings`: jax-md's FIRE, the engine at every size that matters, GPUs included),
`newton` (`NewtonSettings`: Newton on CHOLMOD-preconditioned CG, float64 CPU), `rkc`
(Runge-Kutta-Chebyshev steps for the overdamped cascade rule). Each has ``relax``,
``prepare``, ``relax_warm`` and the event hooks the kernel calls (``event_start``, ``no_warm``,
``run_event``), and saves itself in the flat protocol form (``flat``, ``from_flat``).
"""

from .fire import FireSettings, Minimiser, RelaxResult  # noqa: F401
from .newton import NewtonSettings  # noqa: F401

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
