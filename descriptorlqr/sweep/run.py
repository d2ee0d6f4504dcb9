"""Running a sweep: :func:`run_sweep` solves the rows that the sweep file lacks, serially or on Dask,
and records each as it finishes; :class:`SweepResult` is what it did.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..progress import Progress
from .dask_runner import _dask_client, _run_on_dask, _worker_info
from .rows import _message, _now, _solve
from .store import DEFAULT_OUT, _check_writable, _K_file, _load, _provenance, _write
from .tasks import SweepGrid, SweepTask, _integer, _positive, _task_list

#: The progress lines' logger: the package's (``descriptorlqr.sweep``), the name a user configures.
logger = logging.getLogger(__package__)


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: the rows of the sweep file and this call's share of them.

    Parameters
    ----------
    path : Path
        The sweep file.
    rows : dict
        ``{key: row}`` of every task of the sweep that has a row, in the order of the tasks.
    ran : list of str
        Keys of the rows this call ran, in the order they finished.
    kept : list of str
        Keys of the finished rows kept from the file (a resumed sweep).
    seconds : float
        Wall time of this call.
    mode : str
        ``'serial'``, ``'N local workers'`` or ``'scheduler ADDRESS'``.

    Examples
    --------
    >>> result = SweepResult(Path("s.json"), {"a": {"status": "ok"}}, ran=["a"], kept=[], seconds=1.0, mode="serial")
    >>> result.failed
    []
    """

    path: Path
    rows: dict
    ran: list
    kept: list
    seconds: float
    mode: str

    @property
    def failed(self) -> list[str]:
        """Keys of the rows whose solve failed."""
        return [k for k, r in self.rows.items() if r["status"] != "ok"]

    def table(self) -> str:
        """A line per row (status, certificate, ‖K‖_F, time, worker), the failures' messages and a summary.

        Returns
        -------
        str
            The table.

        Examples
        --------
        >>> row = {"status": "failed", "error": "ValueError: no", "attempt": 1, "worker": None, "seconds": {}}
        >>> print(SweepResult(Path("s.json"), {"a": row}, ["a"], [], 2.0, "serial").table().splitlines()[-1])
        1 rows: 0 ok, 1 failed (1 run now, 0 kept from s.json); 2.0 s wall, serial
        """
        width = max([len(k) for k in self.rows] + [3])
        lines = [f"{'row':<{width}}  status  converged  certified res.  ‖K‖_F       time [s]  attempt  worker"]
        for key, r in self.rows.items():
            worker = (r["worker"] or {}).get("address") or ("this process" if r["worker"] else "-")
            total = r["seconds"].get("total")
            seconds = f"{total:8.1f}" if total is not None else f"{'-':>8}"
            if r["status"] == "ok":
                res = r["history"]["certified_residual"]  # null when not finite
                cells = (f"{'yes' if r['converged'] else 'NO':<9}  {'-' if res is None else f'{res:.2e}':<14}  "
                         f"{r['K_norm']:.4e}")
            else:
                cells = f"{'-':<9}  {'-':<14}  {'-':<10}"
            lines.append(f"{key:<{width}}  {r['status']:<6}  {cells}  {seconds}  {r['attempt']:7d}  {worker}")
        lines += [f"failed: {k}: {self.rows[k]['error']}" for k in self.failed]
        ok = len(self.rows) - len(self.failed)
        lines.append(f"{len(self.rows)} rows: {ok} ok, {len(self.failed)} failed ({len(self.ran)} run now, "
                     f"{len(self.kept)} kept from {self.path}); {self.seconds:.1f} s wall, {self.mode}")
        return "\n".join(lines)



def _mode(workers, scheduler) -> str:
    _integer("workers", workers, 0, " (0: one row after another in this process)")
    if scheduler is None:
        return "serial" if workers == 0 else f"{workers} local workers"
    if workers:
        raise ValueError("give workers (a local cluster) or scheduler (a running one), not both")
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ValueError(f"scheduler must be an address such as 'tcp://127.0.0.1:8786', got {scheduler!r}")
    return f"scheduler {scheduler}"


def run_sweep(tasks: SweepGrid | Iterable[SweepTask], out: str | os.PathLike = DEFAULT_OUT, *, workers: int = 0,
              scheduler: str | None = None, save_K: bool = False, isolate: bool = False,
              progress: bool | None = None, on_row: Callable[[dict], None] | None = None,
              note: Mapping | None = None, connect_timeout: float = 10.0) -> SweepResult:
    """Solve every task of a sweep as one row, serially or as Dask tasks, and keep the rows in one JSON file.

    The file (``out``) is written after every finished row (atomically).  It holds ``format``,
    ``runs`` (one entry per call: start, end, wall time, version, commit, host, cores, the command
    line, the mode, the grid, each Dask worker's pid and BLAS threads, ``note``) and ``rows``,
    ``{key: row}`` in the order of the tasks.  A row has ``key``, ``params`` (the task),
    ``status`` (``'ok'`` or ``'failed'``), ``error`` (the message of a failed row),
    ``converged``, ``seconds`` (``model``, ``lqr``, ``total``), ``started``, ``finished``,
    ``worker`` (``address``: the Dask worker or null in this process, ``host``, ``pid``),
    ``attempt`` (the times its Dask task started: 2 after its worker was killed), ``run`` (the
    index of the call in ``runs``), ``n_v``, ``n_p``, ``backend``, ``K_norm`` (‖K‖_F),
    ``K_shape``, ``closed_loop_max_real``, ``history`` (every field of the
    :class:`~descriptorlqr.equations.results.LQRHistory`: steps with their residuals, K changes and
    ADI steps, the K0 source, the certified residual and the certificate, the closed-loop check,
    timings, solver statistics; complex arrays as ``{"real", "imag"}``, non-finite numbers as
    null; :func:`history_from_row` reads it back), ``warnings``, ``peak_rss_bytes`` with
    ``peak_rss_scope`` (``'row'``: the process's high-water mark reset before the row, Linux;
    ``'fresh process'``: ``isolate``; ``'process'``: the process's peak so far), ``threads``
    (BLAS threads of the process that solved it) and ``K_file``.

    **Resume.**  When ``out`` exists, its rows with status ``'ok'`` are kept and not run again; the
    failed ones run again (a failure may be passing: a killed process, memory) and so do the
    missing ones.  The tasks may add rows to the file, but a file with a row that is not one of
    the tasks (another tolerance, method, model, ...) is refused with the differing fields named:
    a sweep file only grows.

    Parameters
    ----------
    tasks : SweepGrid or iterable of SweepTask
        The rows; a key given twice runs once.
    out : path
        The sweep file (default ``out/sweep/sweep.json``).
    workers : int
        ``0`` (default): the rows one after another in this process, with its BLAS threads.
        ``N ≥ 1``: Dask tasks on a :func:`local_cluster` of ``N`` processes with one BLAS thread each.
    scheduler : str, optional
        Address of a running Dask scheduler (``'tcp://host:8786'``) to run the rows on instead;
        not together with ``workers``.  Its workers need this package, and one BLAS thread per
        worker thread (the nanny's default environment, or ``OMP_NUM_THREADS=1``).
    save_K : bool
        Also save each ``K`` as ``.npy`` beside the file: ``<out stem>_K/<key>-<hash>.npy``
        (``K_file``, relative to the file's folder).  ``K`` comes back to this process, so the
        workers need not share its file system.
    isolate : bool
        Solve each row in a fresh Python process (started by the worker or by this process), so
        that its ``peak_rss_bytes`` is its own alone: model, solve and interpreter (about a second
        more per row).  Such a process ends with its parent (Linux).
    progress : bool, optional
        Progress bar over the rows: ``None`` (default) when someone watches, ``True``, ``False``
        (:mod:`descriptorlqr.progress`).  The solves themselves draw none.
    on_row : callable, optional
        Called in this process with each finished row, after it is written.
    note : mapping, optional
        JSON-able facts about this call, kept in its ``runs`` entry (e.g. the machine's speed).
    connect_timeout : float
        Seconds to wait for ``scheduler`` and for its first worker.

    Returns
    -------
    SweepResult
        The rows of the tasks (from the file and from this call), what ran, what was kept, the wall time.

    Raises
    ------
    ValueError
        For bad tasks or arguments (named in the message), a ``scheduler`` that cannot be reached
        or has no worker, or an ``out`` that is not this sweep's file.
    OSError
        If ``out`` cannot be written.

    Examples
    --------
    >>> grid = SweepGrid(levels=[0], re=[60, 80, 100], lams=[1.0], methods=["radi"])
    >>> result = run_sweep(grid, "out/sweep/level0.json", workers=2)  # doctest: +SKIP
    >>> print(result.table())  # doctest: +SKIP
    >>> run_sweep(grid, "out/sweep/level0.json").ran  # doctest: +SKIP
    []
    """
    todo_all = _task_list(tasks)
    mode = _mode(workers, scheduler)
    if not isinstance(save_K, bool) or not isinstance(isolate, bool):
        raise ValueError(f"save_K and isolate must be True or False, got {save_K!r}, {isolate!r}")
    if progress is not None and not isinstance(progress, bool):
        raise ValueError(f"progress must be None, True or False, got {progress!r}")
    timeout = _positive("connect_timeout", connect_timeout)
    path = Path(out)
    data = _load(path, todo_all)
    order = [t.key for t in todo_all]
    kept = [k for k in order if data["rows"].get(k, {}).get("status") == "ok"]
    todo = [t for t in todo_all if t.key not in set(kept)]
    run = _provenance(tasks, mode, isolate, note)
    data["runs"].append(run)
    run_index = len(data["runs"]) - 1
    ran: list[str] = []
    t0 = time.perf_counter()

    def save() -> None:
        data["rows"] = {k: data["rows"][k] for k in order if k in data["rows"]}
        _write(path, data)

    _check_writable(path)  # before a cluster starts or a row runs
    with contextlib.ExitStack() as stack:
        client = stack.enter_context(_dask_client(workers, scheduler, timeout)) if todo and mode != "serial" else None
        if client is not None:
            try:
                run["workers"] = client.run(_worker_info)
            except Exception as exc:  # e.g. a cluster whose workers lack this package
                raise RuntimeError(f"the Dask workers cannot run descriptorlqr's code ({_message(exc)})") from None
        save()  # the run's entry
        bar = stack.enter_context(Progress("sweep", len(todo), logger=logger, show=progress, unit="row"))

        def record(row: dict, K: np.ndarray | None) -> None:
            row["run"] = run_index
            if K is not None:
                row["K_file"] = str(_K_file(path, row["key"]))
                (path.parent / row["K_file"]).parent.mkdir(parents=True, exist_ok=True)
                np.save(path.parent / row["K_file"], K)
            data["rows"][row["key"]] = row
            ran.append(row["key"])
            save()
            failed = sum(data["rows"][k]["status"] != "ok" for k in ran)
            bar.update(len(ran), ok=len(ran) - failed, failed=failed)
            where = (row["worker"] or {}).get("address") or "this process"
            bar.line(f"{row['key']}: {row['status']}, {row['seconds'].get('total', 0):.1f} s ({where}, attempt "
                     f"{row['attempt']}){': ' + row['error'] if row['error'] else ''}")
            if on_row is not None:
                on_row(row)

        if client is None:
            for task in todo:
                record(*_solve(task, save_K, isolate))
        else:
            _run_on_dask(client, todo, save_K, isolate, record)
    seconds = time.perf_counter() - t0
    run.update(finished=_now(), seconds=seconds, ran=len(ran), kept=len(kept),
               failed=sum(data["rows"][k]["status"] != "ok" for k in ran))
    save()
    return SweepResult(path=path, rows=dict(data["rows"]), ran=ran, kept=kept, seconds=seconds, mode=mode)
