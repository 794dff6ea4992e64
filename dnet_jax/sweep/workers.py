"""Where a sweep's points run: one point or one vmapped batch, in worker processes or on Dask.

:func:`sweep.run_sweep` hands out *units* (one point, or one batch of new points) to an
executor and collects their table rows. This module holds what runs inside a unit and the
executors it runs on:

* :func:`run_point` runs (or resumes, or reads) one point's run file; :func:`run_batch` runs
  new points of one network kind and size as one vmapped batch (:func:`batches` groups them;
  FIRE only, for devices: on a CPU a batch runs at 0.58x one process, docs/sweeps.md). Neither
  raises: a failure is a row with ``status = "failed"`` and the error.
* :func:`process_executor`: local worker processes (fresh interpreters), each with XLA and BLAS
  held to one thread (:data:`ONE_THREAD_XLA`, measured best on this CPU) and a watchdog that
  ends it when the sweep's process dies.
* :func:`dask_executor`: a Dask cluster, a running scheduler or a ``LocalCluster``.
* Worker processes keep JAX's persistent compilation cache in ``out_dir/jax_cache/<host>/``
  (:func:`host_id`: one folder per kind of CPU), so points that share a network shape load
  their compiled events instead of compiling them again.

Examples:
    >>> from dnet_jax.sweep.workers import batches
    >>> pts = [("a", {"network": "double", "n_matrix": 400}),
    ...        ("b", {"network": "double", "n_matrix": 900})]
    >>> [[pid for pid, _ in b] for b in batches(pts, 4)]
    [['a'], ['b']]
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import traceback

from ..io import atomic_path
from .grid import SweepError, geometry_id, point_status

ONE_THREAD_XLA = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
WORKER_ENV = "DNET_SWEEP_WORKER"  # "1" in the sweep's own worker processes
ONE_THREAD_BLAS = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def run_point(out_dir: str, pid: str, spec: dict, protocol: dict) -> dict:
    """Run (or resume, or just read) one point; returns its table row. Never raises: a
    failure is a row with ``status = "failed"`` and the error.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import sweep, toy
        >>> out = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> manifest = toy.small_sweep(out)       # lam_m = 2 and 3 on one N_M = 144 network
        >>> protocol = manifest["protocol"]

        >>> pid, spec = next(iter(manifest["points"].items()))
        >>> row = run_point(out, pid, spec, protocol)
        >>> row["status"], row["lam_m"], sweep.point_status(out, pid)
        ('done', 2.0, 'done')
        >>> run_point(out, pid, spec, protocol)["eps_star"] == row["eps_star"]   # read, not rerun
        True
        >>> run_point(out, "p", {**spec, "M": 0.5}, protocol)["status"]     # a failure: a row
        'failed'
    """
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
        _compile_cache(out_dir)
        from ..records import runfile
        from ..generate import NetworkSpec
        from ..scenes import StretchProtocol

        path = _run_path(out_dir, pid)
        status = point_status(out_dir, pid)
        if status == "partial":
            runfile.resume_file(path)
        elif status == "todo":
            runfile.stretch_to_file(_network(out_dir, spec),
                                    StretchProtocol.from_saved(protocol), path,
                                    spec=NetworkSpec(**spec))
        return _row(out_dir, pid)
    except Exception as e:  # recorded in the table; the sweep goes on
        return _failed(pid, spec, e)


def _run_path(out_dir, pid):
    return os.path.join(out_dir, "runs", f"{pid}.h5")


def _row(out_dir, pid):
    from ..analysis.summary import summarise
    from ..records.run import load_run

    row = summarise(load_run(_run_path(out_dir, pid)))
    # a run the minimiser could not follow is finished but no failure point: flagged
    status = "stalled" if row.get("stop_reason") == "stalled" else "done"
    return {"point": pid, "status": status, "error": None, **row}


def _failed(pid, spec, e):
    return {"point": pid, "status": "failed", "error": f"{type(e).__name__}: {e}",
            "traceback": traceback.format_exc(limit=5), **spec}


def _network(out_dir, spec):
    """The point's network: its geometry read from the sweep's ``networks/`` (or generated
    and saved there), with the point's bond parameters."""
    from .. import io
    from ..generate import NetworkSpec, build, with_bond_parameters

    net_spec = NetworkSpec(**spec)
    path = os.path.join(out_dir, "networks", f"{geometry_id(spec)}.h5")
    if os.path.exists(path):
        net = io.load_network(path)[0]
    else:
        net, report = build(net_spec)
        with atomic_path(path) as tmp:
            io.save_network(tmp, net, net_spec, report)
    return with_bond_parameters(net, net_spec)


def _compile_cache(out_dir):
    """In a worker process (local or a LocalCluster's), JAX's persistent compilation cache in
    ``out_dir/jax_cache`` (unless one is set): points with one network shape (``mu_m`` or
    ``lam_m`` variants of one geometry), reruns and resumed points load their compiled events
    instead of compiling them again, also in other workers (the first event of a FIRE run:
    18 s to 5 s at 400 nodes; Newton 40 s to 11 s). The calling process's configuration is
    left alone (its own in-memory cache serves it)."""
    import jax

    if os.environ.get(WORKER_ENV) == "1" and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir",
                          os.path.join(out_dir, "jax_cache", host_id()))


def host_id() -> str:
    """A short hash of this host's CPU (model and instruction-set flags): the compilation
    cache keeps one folder per kind of host, so cluster nodes that share a sweep directory
    never load code compiled for another CPU.

    Examples:
        >>> h = host_id()
        >>> len(h), h == host_id()               # 10 hex digits, the same on every call
        (10, True)
    """
    import platform

    info = [platform.machine(), platform.processor()]
    try:
        with open("/proc/cpuinfo") as f:
            info += sorted({line.strip() for line in f
                            if line.startswith(("model name", "flags", "Features"))})
    except OSError:
        pass
    return hashlib.sha1(json.dumps(info, sort_keys=True).encode()).hexdigest()[:10]


def batches(points: list[tuple[str, dict]], size: int) -> list[list[tuple[str, dict]]]:
    """Points grouped for vmapped batches of at most ``size``: points of one network kind and
    size together (their padded shapes are close), in the points' order otherwise.

    Examples:
        >>> pts = [("a", {"network": "double", "n_matrix": 400}),
        ...        ("b", {"network": "single-s", "n_matrix": 400}),
        ...        ("c", {"network": "double", "n_matrix": 400})]
        >>> [[pid for pid, _ in b] for b in batches(pts, 2)]
        [['a', 'c'], ['b']]
    """
    groups = {}
    for pid, spec in points:
        groups.setdefault((spec["network"], spec["n_matrix"]), []).append((pid, spec))
    return [g[k:k + size] for g in groups.values() for k in range(0, len(g), size)]


def run_batch(out_dir: str, points: list[tuple[str, dict]], protocol: dict) -> list[dict]:
    """Stretch ``points`` (new ones: nothing run yet) as one vmapped batch
    (`scenes.stretch.stretch_batch`, the networks padded to a common shape by
    `network.stack`; FIRE only), each member writing its own run file as it goes; returns
    their rows.
    A killed batch leaves partial run files, which :func:`run_point` resumes one by one. A
    batch that fails gives every member a failed row.

    Examples:
        >>> import os, tempfile
        >>> from dnet_jax import toy
        >>> out = os.path.join(tempfile.mkdtemp(), "sweep")
        >>> manifest = toy.small_sweep(out)       # lam_m = 2 and 3 on one N_M = 144 network
        >>> protocol = manifest["protocol"]

        >>> rows = run_batch(out, list(manifest["points"].items()), protocol)
        >>> [(r["lam_m"], r["status"]) for r in rows]
        [(2.0, 'done'), (3.0, 'done')]
    """
    try:
        import jax

        jax.config.update("jax_enable_x64", True)
        _compile_cache(out_dir)
        from ..generate import NetworkSpec
        from ..network import stack
        from ..records.runfile import RunWriter
        from ..scenes import StretchProtocol
        from ..scenes.stretch import stretch_batch

        proto = StretchProtocol.from_saved(protocol)
        nets = [_network(out_dir, spec) for _, spec in points]
        with contextlib.ExitStack() as stack_:
            writers = [stack_.enter_context(RunWriter(_run_path(out_dir, pid), net, proto,
                                                      NetworkSpec(**spec)))
                       for (pid, spec), net in zip(points, nets)]
            stretch_batch(stack(nets), proto,
                          callback=lambda i, st, ev, wall: writers[i].write(st.unpad(), ev, wall))
            for w in writers:
                w.finish()
        return [_row(out_dir, pid) for pid, _ in points]
    except Exception as e:
        return [_failed(pid, spec, e) for pid, spec in points]


def _worker_init():
    """A local worker's initializer: XLA and BLAS held to one thread (XLA flags set before
    kept), and a watchdog that ends the worker when the sweep's process dies (a killed
    ``dnet sweep`` leaves no worker running on; the run file keeps all but the events since
    its last checkpoint)."""
    import threading
    import time

    os.environ.update(_one_thread_env())
    parent = os.getppid()

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="dnet-parent-watchdog").start()


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity, as ``taskset`` or a batch
    scheduler sets it), not the machine's count.

    Examples:
        >>> usable_cores() >= 1
        True
    """
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # no affinity on this platform (macOS)
        return os.cpu_count() or 1


def _one_thread_env() -> dict:
    return {**ONE_THREAD_BLAS, WORKER_ENV: "1",
            "XLA_FLAGS": f"{os.environ.get('XLA_FLAGS', '')} {ONE_THREAD_XLA}".strip()}


@contextlib.contextmanager
def dask_executor(scheduler: str, workers: int | None = None, processes: bool = True,
                  timeout: float = 30.0):
    """A ``concurrent.futures`` executor on a Dask cluster, for :func:`run_sweep`.

    ``scheduler``: the address of a running scheduler (``"tcp://host:8786"``, for example
    one that dask-jobqueue started on Slurm; its workers must see ``out_dir`` on a shared file
    system and import the same dnet_jax), or ``"local"``: a ``LocalCluster`` of ``workers``
    worker processes on this machine (default one per core), one thread each, with XLA and
    BLAS held to one thread. ``processes=False`` runs the local workers as threads of this
    process (tests: they share its compiled events). A scheduler that does not answer within
    ``timeout`` seconds is a :class:`SweepError`.

    Needs Dask's ``distributed`` (``pip install 'dnet-jax[cluster]'``).

    Examples:
        A local cluster of one worker thread (``processes=False``: in this process):

        >>> with dask_executor("local", workers=1, processes=False) as pool:
        ...     pool.submit(abs, -3).result()
        3
        >>> with dask_executor("tcp://127.0.0.1:1", timeout=1):      # no scheduler there
        ...     pass
        Traceback (most recent call last):
        ...
        dnet_jax.sweep.SweepError: scheduler 'tcp://127.0.0.1:1': cannot connect (...)
    """
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise SweepError("a Dask scheduler needs Dask's distributed package: "
                         "pip install 'dnet-jax[cluster]'")
    if scheduler == "local":
        import dask

        n = workers or usable_cores()
        kwargs = {"env": _one_thread_env()} if processes else {}
        # Dask's nannies give their workers MALLOC_TRIM_THRESHOLD_=65536 (glibc then returns
        # freed memory to the system at once); points ran slower with it
        # (docs/sweeps.md), so it is unset here (a value
        # in this process's environment is still passed on).
        with dask.config.set({"distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_":
                              None}), \
                LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                             dashboard_address=None, **kwargs) as cluster, \
                Client(cluster) as client:
            yield client.get_executor()
    else:
        try:
            client = Client(scheduler, timeout=timeout)
        except (OSError, TimeoutError, ValueError) as e:
            raise SweepError(f"scheduler {scheduler!r}: cannot connect ({e})")
        with client:
            yield client.get_executor()


def process_executor(workers: int):
    """``workers`` local worker processes (``concurrent.futures.ProcessPoolExecutor``, fresh
    interpreters: the initializer runs before any JAX work), one thread each.

    Examples:
        >>> with process_executor(1) as pool:
        ...     pool.submit(abs, -3).result()
        3
    """
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    return ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"),
                               initializer=_worker_init)


def run_unit(out_dir, points, protocol, batched):
    """Rows of one unit of a sweep: ``points`` one by one, or (``batched``) as one batch.

    Examples:
        A unit never raises: a point that cannot run is a failed row with its error.

        >>> import tempfile
        >>> unit = [("bad", {"network": "double", "n_matrix": 144, "M": 0.5})]
        >>> [(r["point"], r["status"], r["error"]) for r in run_unit(tempfile.mkdtemp(), unit, {},
        ...                                                          batched=False)]
        [('bad', 'failed', 'ValueError: M must be a finite number > 1, got 0.5')]
    """
    if batched:
        return run_batch(out_dir, points, protocol)
    return [run_point(out_dir, pid, spec, protocol) for pid, spec in points]
