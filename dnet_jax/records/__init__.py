"""The record of a run: `run` (the `Run` record, `load_run`, `Recorder`; its summary row is
`analysis.summarise`), `runfile` (crash-safe, resumable HDF5 run files), `table` (a sweep's
``summary.csv``) and `disk` (what keeps a file intact on a full disk). Above the scenes: a
record imports the scene it records, never the reverse; analysis reads the records."""
