"""Scenes: each models one experiment and only what it needs (stretch to failure, ...)."""

from .stretch import (Event, StretchProtocol, StretchState, advance, initial_state, stretch,
                      stretch_batch)

__all__ = ["Event", "StretchProtocol", "StretchState", "advance", "initial_state", "stretch",
           "stretch_batch"]
