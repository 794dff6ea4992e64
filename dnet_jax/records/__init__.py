"""The record of a run: `run` (the `Run` record, `load_run`, `Recorder`; its summary row is
`analysis.summarise`), `runfile` (crash-safe, resumable HDF5 run files), `table` (a sweep's
``summary.csv``) and `disk` (what keeps a file intact on a full disk). Above the scenes: a
record imports the scene it records, never the reverse; analysis reads the records."""

from .._lazy import attach as _attach  # noqa: E402

# every module of the package by name, loaded on first use (dnet_jax._lazy)
__getattr__, __dir__, _ = _attach(__name__, {}, __path__)
