"""Scenes: each models one experiment and only what it needs (stretch to failure, ...)."""

from .protocol import PRESETS, StretchProtocol, preset
from .stretch import Event, StretchState, advance, initial_state, stretch, stretch_batch

__all__ = ["Event", "PRESETS", "StretchProtocol", "StretchState", "advance", "initial_state",
           "preset", "stretch", "stretch_batch"]

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
