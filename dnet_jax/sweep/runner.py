"""Running a sweep: every point of a manifest through the workers (`sweep.workers`), resumable,
with the sweep's table ``summary.csv`` rewritten as points finish."""

from __future__ import annotations

import csv
import os

from ..records.table import read_table, write_table
from .grid import SweepError, point_status

FINISHED = ("done", "stalled")
"""Table statuses of a point whose run file is complete (``stalled``: its run stopped because
the minimiser could not follow the network; its row is not a failure point)."""


def run_sweep(out_dir: str, manifest: dict, workers: int | None = None, progress=True,
              executor=None, batch: int = 0) -> list[dict]:
    """Run every point of ``manifest`` in ``out_dir`` and write ``summary.csv``; returns the
    rows (in the manifest's order). The table is rewritten as each point finishes, so a
    sweep that is killed leaves the rows of every point finished so far.

    ``workers``: local worker processes (default: one per core; 0: in this process, one
    after the other). ``executor``: any ``concurrent.futures``-style executor instead (for
    example `workers.dask_executor`'s). ``batch``: run the points not started yet as vmapped
    batches of up to this many (`workers.batches`, `workers.run_batch`; for a device: on a CPU
    separate processes are faster), each batch one task; 0: one point a task.

    Examples:
        Two thresholds of one small generated network (``N_M = 144``; both points share its
        packing: one network file), in this process:

        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> out = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> manifest = toy.small_sweep(out)       # lam_m = 2 and 3 on one N_M = 144 network
        >>> protocol = manifest["protocol"]

        >>> rows = run_sweep(out, manifest, workers=0, progress=False)
        >>> [(r["lam_m"], r["status"], r["stop_reason"]) for r in rows]
        [(2.0, 'done', 'max_strain'), (3.0, 'done', 'max_strain')]
        >>> rows[0]["G"] == rows[1]["G"], len(os.listdir(os.path.join(out, "networks")))
        (True, 1)
        >>> table = read_table(os.path.join(out, "summary.csv"))   # the rows, as a table
        >>> [r["point"] for r in table] == list(manifest["points"])
        True
    """
    from concurrent.futures import as_completed

    from ..scenes import StretchProtocol
    from ..scenes.protocol import saved_protocol
    from .workers import batches, process_executor, run_unit, usable_cores

    protocol = saved_protocol(manifest["protocol"])  # what the manifest's points ran
    if not (isinstance(batch, int) and batch >= 0):
        raise SweepError(f"batch must be an integer >= 0, got {batch!r}")
    if batch and not StretchProtocol.from_saved(protocol).minimiser.batchable:
        raise SweepError("a vmapped batch runs the FIRE minimiser only (CHOLMOD has no "
                         "batched solve); use worker processes for Newton")
    todo = list(manifest["points"].items())
    table = os.path.join(out_dir, "summary.csv")
    try:  # the last table's rows (an unreadable table is rewritten from the run files)
        previous = {r["point"]: r for r in read_table(table)} if os.path.exists(table) else {}
    except (OSError, ValueError, KeyError, csv.Error):
        previous = {}
    status = {pid: point_status(out_dir, pid) for pid, _ in todo}
    # finished points whose row in the last table is complete are not run again
    rows = {pid: previous[pid] for pid, _ in todo if status[pid] == "done"
            and _complete(previous.get(pid))}
    rest = [p for p in todo if p[0] not in rows]
    units = [([p], False) for p in rest]
    if batch:
        new = [p for p in rest if status[p[0]] == "todo"]
        units = [([p], False) for p in rest if p not in new] + \
            [(b, True) for b in batches(new, batch)]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), initial=len(rows), unit="point", desc="sweep",
                   dynamic_ncols=True)

    futures = []

    def done(unit_rows):
        for row in unit_rows:
            rows[row["point"]] = row
        # the table so far (this run's rows, the last table's for points not reached yet)
        write_table(table, [rows.get(pid) or previous[pid] for pid, _ in todo
                            if pid in rows or pid in previous])
        if bar is not None:
            failed = sum(r["status"] == "failed" for r in rows.values())
            running = min(sum(f.running() for f in futures), max(workers, 1)) if futures \
                else int(len(rows) < len(todo))  # (queued calls count as running: capped)
            bar.set_postfix_str(f"running {running}, failed {failed}", refresh=False)
            bar.update(len(unit_rows))

    workers = usable_cores() if workers is None else workers
    if executor is None and workers == 0:
        for points, batched in units:
            done(run_unit(out_dir, points, protocol, batched))
    else:
        own = executor is None
        if own:
            executor = process_executor(workers)
        try:
            futures += [executor.submit(run_unit, out_dir, points, protocol, batched)
                        for points, batched in units]
            for fut in as_completed(futures):
                done(fut.result())
        finally:
            if own:
                executor.shutdown()
    if bar is not None:
        bar.close()
    ordered = [rows[pid] for pid, _ in todo]
    write_table(table, ordered)
    return ordered


def _complete(row) -> bool:
    """Whether a table row is a finished point's, with every column of today's summary."""
    from ..analysis.summary import summary_columns

    return bool(row) and row.get("status") in FINISHED and set(summary_columns()) <= set(row)
