"""Helpers shared by the benchmark scripts: best-of timing, machine facts, JSON output."""

from __future__ import annotations

import json
import os
import platform
import time

import jax


def best_of(fn, repeat: int):
    """``(best wall time in s, last result)`` of ``repeat`` calls, waiting for JAX results."""
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t)
    return best, out


def machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor(),
            "cpu_count": os.cpu_count(), "jax": jax.__version__,
            "backend": jax.default_backend()}


def write_json(path: str, obj: dict):
    """Write ``{"machine": ..., **obj}`` to ``path``, creating its folder."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump({"machine": machine(), **obj}, f, indent=1)
