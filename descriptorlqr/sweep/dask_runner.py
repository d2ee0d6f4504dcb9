"""Rows as Dask tasks: a local cluster of one-thread workers, a client, and the loop over finished rows.

Dask is imported inside these functions only, so that ``import descriptorlqr.sweep`` does not
load it: a serial sweep never does.
"""

from __future__ import annotations

import contextlib
import os
import socket
import uuid
from collections.abc import Callable, Iterator

import numpy as np

from .rows import _blas_threads, _failed_row, _message, _solve
from .tasks import SweepTask, _integer

#: The environment of every worker process of :func:`local_cluster`: one BLAS/OpenMP thread.
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Scheduler metadata under which each task counts the times it started (``attempt`` of a row).
_ATTEMPTS = "descriptorlqr-sweep-attempts"


def _dask_row(params: dict, keep_K: bool, isolate: bool) -> tuple[dict, np.ndarray | None]:
    """The Dask task of one row: counts its attempt on the scheduler, solves, names the worker."""
    from distributed import get_client, get_worker

    worker = get_worker()
    client = get_client()
    name = [_ATTEMPTS, worker.get_current_task()]
    attempt = client.get_metadata(name, 0) + 1  # one attempt at a time per task, so no race
    client.set_metadata(name, attempt)
    row, K = _solve(SweepTask.from_params(params), keep_K, isolate)
    if row["worker"] is not None:
        row["worker"]["address"] = worker.address
    row["attempt"] = attempt
    return row, K


def _worker_info() -> dict:
    """What a worker process runs with: pid, host, the thread variables, the threads of the BLAS libraries loaded.

    NumPy (OpenBLAS) is loaded with this module; MKL only once a solve has used PARDISO.
    """
    return {"pid": os.getpid(), "host": socket.gethostname(),
            "environ": {k: os.environ.get(k) for k in ONE_THREAD}, "threads": _blas_threads()}


@contextlib.contextmanager
def local_cluster(workers: int) -> Iterator:
    """A Dask ``LocalCluster`` of ``workers`` processes with one thread and one BLAS/OpenMP thread each.

    The thread variables (:data:`ONE_THREAD`) reach each worker process through the nanny's
    ``distributed.nanny.pre-spawn-environ``, that is before the worker imports NumPy, also when a
    killed worker is restarted.  The nanny writes them into this process's environment too, so
    they are restored when the cluster closes.  The cluster listens on 127.0.0.1, has no dashboard
    and no memory limit (Dask's default, memory / workers, would stop a row that needs more than
    its share while the other workers are idle).

    Parameters
    ----------
    workers : int
        Number of worker processes (``≥ 1``).

    Yields
    ------
    distributed.LocalCluster
        The running cluster (``cluster.scheduler_address`` for :func:`run_sweep`'s ``scheduler``).

    Raises
    ------
    ValueError
        If ``workers`` is not an integer ``≥ 1``.

    Examples
    --------
    >>> with local_cluster(2) as cluster:  # doctest: +SKIP
    ...     result = run_sweep(SweepGrid(levels=[0], re=[60, 80]), "out/s.json", scheduler=cluster.scheduler_address)
    """
    workers = _integer("workers", workers, 1)
    import dask
    from distributed import LocalCluster

    env = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **ONE_THREAD}
    touched = set(env) | {"PYTHONHASHSEED"}  # the nanny also sets a hash seed of its own
    saved = {k: os.environ.get(k) for k in touched}
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ": env}):
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, memory_limit=0)
        with cluster:
            yield cluster
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def _dask_client(workers: int, scheduler: str | None, timeout: float) -> Iterator:
    from distributed import Client

    if scheduler is None:
        with local_cluster(workers) as cluster, Client(cluster) as client:
            yield client
        return
    try:
        client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise ValueError(f"scheduler: cannot connect to {scheduler!r} within {timeout:g} s ({_message(exc)})") from None
    with client:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"scheduler {scheduler!r} has no worker after {timeout:g} s ({_message(exc)})") from None
        yield client


def _run_on_dask(client, todo: list[SweepTask], keep_K: bool, isolate: bool,
                 record: Callable[[dict, np.ndarray | None], None]) -> None:
    """Submit every row, record each as it completes (once: one future per row, a key per row)."""
    from distributed import as_completed

    token = uuid.uuid4().hex[:8]
    futures = {client.submit(_dask_row, task.params(), keep_K, isolate, key=f"lqr-row-{token}-{i}", pure=False): task
               for i, task in enumerate(todo)}
    for future in as_completed(futures):
        task = futures.pop(future)
        try:
            row, K = future.result()
        except Exception as exc:  # KilledWorker (its workers died too often), a cancelled task, ...
            row, K = _failed_row(task, _message(exc)), None
        record(row, K)
        future.release()

