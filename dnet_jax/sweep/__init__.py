"""Parameter sweeps: grids x seeds under one protocol, point ids, the sweep directory and its
table (`grid`, re-exported here), where the points run (`workers`), `run_sweep`.
"""

from .grid import (  # noqa: F401
    TEXT_COLUMNS, read_table, write_table, SCHEMA, AXES, SweepError, parse_seeds, grid_points,
    point_id, geometry_id, open_sweep, read_manifest, point_status, progress)
from .runner import run_sweep  # noqa: F401

SweepError.__module__ = __name__  # raised as dnet_jax.sweep.SweepError

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
