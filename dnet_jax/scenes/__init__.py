"""Scenes: each models one experiment and only what it needs (stretch to failure, ...)."""

from .protocol import PRESETS, StretchProtocol, preset
from .stretch import Event, StretchState, advance, initial_state, stretch, stretch_batch

__all__ = ["Event", "PRESETS", "StretchProtocol", "StretchState", "advance", "initial_state",
           "preset", "stretch", "stretch_batch"]
