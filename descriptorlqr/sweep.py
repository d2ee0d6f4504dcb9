"""Sweeps: a grid of independent LQR solves, run serially or as Dask tasks, kept in one JSON file.

A sweep is a list of :class:`SweepTask` (one flow model, level, Reynolds number, output weight
``λ``, method and tolerance each; :class:`SweepGrid` makes their Cartesian product), and
:func:`run_sweep` solves each task as one row:

- ``workers=0`` (the default): one after another in this process, with its BLAS threads (the
  serial baseline);
- ``workers=N``: as Dask tasks on a local cluster of ``N`` worker processes
  (:func:`local_cluster`), each with one thread and one BLAS/OpenMP thread, set before the
  worker loads NumPy: ``N`` solves at a time, none oversubscribing the cores;
- ``scheduler=ADDRESS``: as Dask tasks on a running cluster (``dask scheduler``, ``dask worker``).

Every finished row is written at once to one JSON file, atomically (a temporary file, then a
rename), under its :attr:`SweepTask.key`, so that a key appears once however often its task ran.
Running the same sweep on that file again resumes it: the rows with status ``'ok'`` are kept,
failed and missing ones run.  A worker process killed mid-row is restarted by its nanny and the
row runs again elsewhere (up to ``distributed.scheduler.allowed-failures`` times, default 3; a row
whose workers died more often is recorded as failed with that message, as is any other error).

Every solve runs with ``on_failure='warn'``: a result whose certificate misses ``tol`` is an
``'ok'`` row with ``converged`` false and the warning, a solve that raises is a ``'failed'``
row with the message.  Nothing is imported from Dask before a sweep with workers starts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import hashlib
import json
import logging
import math
import numbers
import os
import platform
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._version import __version__
from .equations.api import METHOD_OPTIONS, METHODS
from .equations.results import LQRHistory
from .flows.catalog import MODELS
from .progress import Progress

__all__ = ["SweepTask", "SweepGrid", "SweepResult", "run_sweep", "local_cluster", "history_from_row",
           "DEFAULT_OUT"]

logger = logging.getLogger(__name__)

#: Where :func:`run_sweep` and ``descriptorlqr sweep`` write when not told.
DEFAULT_OUT = Path("out/sweep/sweep.json")
#: The ``format`` entry of a sweep file; a file without it is not resumed.
FORMAT = "descriptorlqr-sweep/1"
#: The sparse direct solvers of ``backend``.
BACKENDS = ("auto", "pardiso", "superlu", "petsc")
#: ``lqr`` keywords a task may set besides its own fields (JSON scalars, so that a row can be run
#: again from its file).  ``lam``, ``method``, ``tol``, ``backend``, ``progress`` and
#: ``on_failure`` are the task's or the sweep's own; a checkpoint would be shared by every row.
TASK_OPTIONS = frozenset({"maxiter", "shifts", "factor"}) | (frozenset().union(*METHOD_OPTIONS.values())
                                                             - {"checkpoint"})
#: The environment of every worker process of :func:`local_cluster`: one BLAS/OpenMP thread.
ONE_THREAD = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: Scheduler metadata under which each task counts the times it started (``attempt`` of a row).
_ATTEMPTS = "descriptorlqr-sweep-attempts"


def _num(x: float) -> str:
    """``x`` as short as it reads back exactly (``300``, ``1e-10``, ``0.1``)."""
    short = f"{x:g}"
    return short if float(short) == x else repr(float(x))


def _positive(name: str, value, *, below_one: bool = False) -> float:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    if not ok or (below_one and value >= 1):
        what = "a number in (0, 1)" if below_one else "a positive finite number"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


@dataclass(frozen=True)
class SweepTask:
    """One row of a sweep: a flow model and the LQR solve on it.

    Parameters
    ----------
    level : int
        Refinement level (``≥ 0``).
    Re : float
        Reynolds number.
    lam : float
        Output weight ``λ`` of ``lqr``.
    method : {'radi', 'newton-adi', 'dense', 'auto'}
        The ``lqr`` method.
    tol : float
        Relative Riccati residual tolerance in (0, 1).
    model : str
        A model of :data:`~descriptorlqr.flows.catalog.MODELS` (``'von-karman'``, ``'cylinder'``).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver of the model.
    options : mapping
        Further ``lqr`` keywords (:data:`TASK_OPTIONS`: ``maxiter``, ``shifts``, ``factor`` and the
        method options such as ``adi_tol`` or ``kchange_tol``), JSON scalars; kept sorted by name.

    Raises
    ------
    ValueError
        For an argument out of range, an unknown model, method or backend, or an option that is not
        in :data:`TASK_OPTIONS` or not a JSON scalar (the message names it).

    Examples
    --------
    >>> task = SweepTask(level=1, Re=300, options={"adi_tol": "exact"}, method="newton-adi")
    >>> task.key
    "von-karman level=1 Re=300 lam=1 newton-adi tol=1e-10 adi_tol='exact'"
    >>> SweepTask.from_params(task.params()) == task
    True
    """

    level: int
    Re: float
    lam: float = 1.0
    method: str = "radi"
    tol: float = 1e-10
    model: str = "von-karman"
    backend: str = "auto"
    options: Mapping[str, Any] | tuple = ()

    def __post_init__(self):
        if isinstance(self.level, bool) or not isinstance(self.level, numbers.Integral) or self.level < 0:
            raise ValueError(f"level must be an integer >= 0, got {self.level!r}")
        for name, choices in (("model", sorted(MODELS)), ("method", METHODS), ("backend", BACKENDS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {list(choices)}, got {getattr(self, name)!r}")
        try:
            options = dict(self.options)
        except (TypeError, ValueError):
            raise ValueError(f"options must be a mapping of lqr keywords, got {self.options!r}") from None
        unknown = sorted(set(options) - TASK_OPTIONS)
        if unknown:
            raise ValueError(f"option(s) {unknown} are not sweep options; a task takes {sorted(TASK_OPTIONS)}")
        foreign = sorted(set(options) & set().union(*METHOD_OPTIONS.values()) - METHOD_OPTIONS.get(self.method, set()))
        if self.method != "auto" and foreign:
            raise ValueError(f"option(s) {foreign} are not used by method {self.method!r}")
        for name, value in options.items():
            if not (value is None or isinstance(value, str | bool | int)
                    or (isinstance(value, float) and math.isfinite(value))):
                raise ValueError(f"option {name} must be a string, a finite number, a bool or None, got {value!r}")
        for name, value in (("level", int(self.level)), ("Re", _positive("Re", self.Re)),
                            ("lam", _positive("lam", self.lam)), ("tol", _positive("tol", self.tol, below_one=True)),
                            ("options", tuple(sorted(options.items())))):
            object.__setattr__(self, name, value)

    @property
    def key(self) -> str:
        """The row's name in the sweep file: every field, numbers as short as they read back exactly."""
        parts = [self.model, f"level={self.level}", f"Re={_num(self.Re)}", f"lam={_num(self.lam)}", self.method,
                 f"tol={_num(self.tol)}"]
        if self.backend != "auto":
            parts.append(f"backend={self.backend}")
        parts += [f"{k}={_num(v) if isinstance(v, float) else repr(v)}" for k, v in self.options]
        return " ".join(parts)

    def params(self) -> dict:
        """The fields as a JSON-able dict (``options`` a dict), as a row stores them.

        Returns
        -------
        dict
            ``model``, ``level``, ``Re``, ``lam``, ``method``, ``tol``, ``backend``, ``options``.

        Raises
        ------
        None
            The fields were checked when the task was made.

        Examples
        --------
        >>> SweepTask(level=0, Re=100).params()["Re"]
        100.0
        """
        return {"model": self.model, "level": self.level, "Re": self.Re, "lam": self.lam, "method": self.method,
                "tol": self.tol, "backend": self.backend, "options": dict(self.options)}

    @classmethod
    def from_params(cls, params: Mapping) -> SweepTask:
        """The task of a row's ``params`` (the inverse of :meth:`params`).

        Parameters
        ----------
        params : mapping
            The fields, as :meth:`params` returns them.

        Returns
        -------
        SweepTask
            The task.

        Raises
        ------
        ValueError
            If a field is out of range (as the constructor).
        TypeError
            If a field is missing or unknown.

        Examples
        --------
        >>> SweepTask.from_params({"level": 0, "Re": 60.0}).key
        'von-karman level=0 Re=60 lam=1 radi tol=1e-10'
        """
        return cls(**params)


def _values(name: str, values) -> tuple:
    if isinstance(values, str | bytes) or not isinstance(values, Iterable):
        raise ValueError(f"{name} must be a sequence of values, got {values!r}")
    values = tuple(values)
    if not values:
        raise ValueError(f"{name} is empty: a sweep needs at least one value of each of levels, re, lams and methods")
    return values


@dataclass(frozen=True)
class SweepGrid:
    """The Cartesian product ``levels × re × lams × methods`` with settings shared by its rows.

    Parameters
    ----------
    levels : sequence of int
        Refinement levels.
    re : sequence of float
        Reynolds numbers.
    lams : sequence of float
        Output weights ``λ``.
    methods : sequence of str
        ``lqr`` methods.
    tol, model, backend, options
        As in :class:`SweepTask`, for every row.

    Raises
    ------
    ValueError
        If a sequence is empty or not a sequence (the message names it); a bad value is refused by
        :meth:`tasks`.

    Examples
    --------
    >>> grid = SweepGrid(levels=[1], re=[100, 300], lams=[1, 2])
    >>> [t.key for t in grid.tasks()][:2]
    ['von-karman level=1 Re=100 lam=1 radi tol=1e-10', 'von-karman level=1 Re=100 lam=2 radi tol=1e-10']
    """

    levels: Sequence[int]
    re: Sequence[float]
    lams: Sequence[float] = (1.0,)
    methods: Sequence[str] = ("radi",)
    tol: float = 1e-10
    model: str = "von-karman"
    backend: str = "auto"
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        for name in ("levels", "re", "lams", "methods"):
            object.__setattr__(self, name, _values(name, getattr(self, name)))
        object.__setattr__(self, "options", dict(self.options))

    def tasks(self) -> list[SweepTask]:
        """The rows, levels outermost, then Re, λ and method.

        Returns
        -------
        list of SweepTask
            One task per combination.

        Raises
        ------
        ValueError
            For a value out of range (as :class:`SweepTask`).

        Examples
        --------
        >>> len(SweepGrid(levels=[1, 2], re=[100, 300, 500]).tasks())
        6
        """
        return [SweepTask(level=level, Re=Re, lam=lam, method=method, tol=self.tol, model=self.model,
                          backend=self.backend, options=self.options)
                for level in self.levels for Re in self.re for lam in self.lams for method in self.methods]

    def describe(self) -> dict:
        """The grid as a JSON-able dict (recorded in the sweep file).

        Returns
        -------
        dict
            The fields, sequences as lists.

        Raises
        ------
        None
            The fields are numbers and strings.

        Examples
        --------
        >>> SweepGrid(levels=[0], re=[60]).describe()["re"]
        [60]
        """
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {name: list(v) if isinstance(v, tuple) else v for name, v in values.items()}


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

        Raises
        ------
        None
            Failed rows show their message instead of numbers.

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


# --- one row -------------------------------------------------------------------------------------


def _jsonable(obj):
    """``obj`` with NumPy types as Python ones, complex numbers as ``{"real", "imag"}``, non-finite floats as null."""
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        if np.iscomplexobj(obj):
            return {"real": _jsonable(obj.real.tolist()), "imag": _jsonable(obj.imag.tolist())}
        return _jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return _jsonable(obj.item())
    if isinstance(obj, complex):
        return {"real": _jsonable(obj.real), "imag": _jsonable(obj.imag)}
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if obj is None or isinstance(obj, str | int):
        return obj
    raise TypeError(f"a sweep row cannot hold a {type(obj).__name__}: {obj!r}")


def _history_json(history: LQRHistory) -> dict:
    """Every field of the history, its residuals and final residual, JSON-safe."""
    data = {f.name: getattr(history, f.name) for f in dataclasses.fields(history)}
    return _jsonable({**data, "residuals": history.residuals, "final_residual": history.final_residual})


def history_from_row(row: Mapping) -> LQRHistory:
    """The :class:`~descriptorlqr.equations.results.LQRHistory` of a finished row, read back from its JSON.

    Complex arrays (``shifts``, ``open_loop_unstable``) are complex again, and the non-finite
    numbers that the file holds as null (the K change of a RADI step) are NaN.

    Parameters
    ----------
    row : mapping
        A row of a sweep file with status ``'ok'``.

    Returns
    -------
    LQRHistory
        The history, for :meth:`~descriptorlqr.equations.results.LQRHistory.table` or
        :func:`~descriptorlqr.plotting.plot_newton`.

    Raises
    ------
    ValueError
        If the row has no history (its solve failed).

    Examples
    --------
    >>> row = {"key": "k", "history": {"method": "radi", "steps": [{"residual": 1e-11, "kchange": None}],
    ...                                "shifts": {"real": [-1.0], "imag": [2.0]}}}
    >>> h = history_from_row(row)
    >>> h.residuals, h.shifts, h.steps[0]["kchange"]
    ([1e-11], array([-1.+2.j]), nan)
    """
    data = row.get("history")
    if not data:
        raise ValueError(f"row {row.get('key')!r} has no history: {row.get('error') or 'it did not finish'}")
    names = {f.name for f in dataclasses.fields(LQRHistory)}
    kwargs = {k: v for k, v in data.items() if k in names}
    for name in ("shifts", "open_loop_unstable"):
        if isinstance(kwargs.get(name), dict):
            kwargs[name] = np.asarray(kwargs[name]["real"], float) + 1j * np.asarray(kwargs[name]["imag"], float)
    kwargs["steps"] = [{k: math.nan if v is None else v for k, v in step.items()} for step in data.get("steps", [])]
    if kwargs.get("certified_residual") is None:
        kwargs["certified_residual"] = math.nan
    return LQRHistory(**kwargs)


def _now() -> str:
    return datetime.datetime.now().astimezone().isoformat(timespec="seconds")


def _message(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {' '.join(str(exc).split()) or 'no message'}"


def _reset_peak_rss() -> bool:
    """Reset this process's peak resident memory (Linux: ``/proc/self/clear_refs``); whether it could."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def _peak_rss_bytes() -> int:
    """Peak resident memory of this process: ``VmHWM`` (since the last reset) on Linux, else ``ru_maxrss``."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    import resource  # Unix: kibibytes on Linux, bytes on macOS

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak if sys.platform == "darwin" else peak * 1024


def _blas_threads() -> dict:
    """Threads of each BLAS/OpenMP library loaded here (threadpoolctl), e.g. ``{'openblas': 1, 'mkl': 1}``."""
    from threadpoolctl import threadpool_info

    return {lib["internal_api"]: lib["num_threads"] for lib in threadpool_info()}


def _new_row(task: SweepTask, *, here: bool = True) -> dict:
    return {"key": task.key, "params": task.params(), "status": None, "error": None, "converged": None,
            "started": _now(), "finished": None, "seconds": {},
            "worker": {"address": None, "host": socket.gethostname(), "pid": os.getpid()} if here else None,
            "attempt": 1, "run": None, "n_v": None, "n_p": None, "backend": None, "K_norm": None, "K_shape": None,
            "closed_loop_max_real": None, "history": None, "warnings": [], "peak_rss_bytes": None,
            "peak_rss_scope": None, "threads": {}, "K_file": None}


def _failed_row(task: SweepTask, message: str) -> dict:
    """A row for a task that ended outside the solve (its process or worker died): no worker, the message."""
    row = _new_row(task, here=False)
    row.update(status="failed", error=message, finished=_now())
    return row


def _solve_here(task: SweepTask, keep_K: bool) -> tuple[dict, np.ndarray | None]:
    """Build the task's model and solve its LQR in this process: the row, and ``K`` if ``keep_K``."""
    from .flows.catalog import build

    row, K = _new_row(task), None
    scoped = _reset_peak_rss()
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            model = build(task.model, level=task.level, Re=task.Re, backend=task.backend, progress=False)
            t1 = time.perf_counter()
            res = model.sys.lqr(lam=task.lam, method=task.method, tol=task.tol, progress=False, on_failure="warn",
                                **dict(task.options))
            row.update(status="ok", converged=bool(res.history.converged), n_v=model.sys.n_v, n_p=model.sys.n_p,
                       backend=model.sys.operator.backend, K_norm=float(np.linalg.norm(res.K)),
                       K_shape=list(res.K.shape), history=_history_json(res.history),
                       closed_loop_max_real=float(res.E.real.max()) if np.size(res.E) else None,
                       seconds={"model": t1 - t0, "lqr": time.perf_counter() - t1})
            K = res.K if keep_K else None
        except Exception as exc:  # any error of the solve is the row's result, never the sweep's end
            row.update(status="failed", error=_message(exc))
    row["seconds"]["total"] = time.perf_counter() - t0
    row.update(finished=_now(), warnings=[f"{w.category.__name__}: {w.message}" for w in caught],
               peak_rss_bytes=_peak_rss_bytes(), peak_rss_scope="row" if scoped else "process",
               threads=_blas_threads())
    return _jsonable(row), K


def _die_with_parent(parent: int) -> None:
    """Linux: end this process when its parent dies (a killed Dask worker must not leave its row running)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes

    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the call above
        os._exit(1)


def _row_process(argv: list[str]) -> None:
    """Entry of a row's own process (``python -m descriptorlqr.sweep PARAMS FOLDER KEEP_K PARENT``)."""
    params, folder, keep, parent = argv
    _die_with_parent(int(parent))
    row, K = _solve_here(SweepTask.from_params(json.loads(params)), keep == "K")
    if K is not None:
        np.save(Path(folder) / "K.npy", K)
    (Path(folder) / "row.json").write_text(json.dumps(row, allow_nan=False))


def _solve_isolated(task: SweepTask, keep_K: bool) -> tuple[dict, np.ndarray | None]:
    """The row solved in a fresh Python process, so that its peak memory is its own."""
    with tempfile.TemporaryDirectory(prefix="descriptorlqr-row-") as folder:
        cmd = [sys.executable, "-m", "descriptorlqr.sweep", json.dumps(task.params()), folder, "K" if keep_K else "-",
               str(os.getpid())]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        out = Path(folder)
        if proc.returncode == 0 and (out / "row.json").exists():
            row = json.loads((out / "row.json").read_text())
            row["peak_rss_scope"] = "fresh process"
            return row, np.load(out / "K.npy") if keep_K and (out / "K.npy").exists() else None
    code = proc.returncode
    how = f"signal {-code} ({signal.strsignal(-code)})" if code < 0 else f"exit code {code}"
    tail = " ".join(proc.stderr.strip().splitlines()[-3:])
    return _failed_row(task, f"the row's process ended with {how}{': ' + tail if tail else ''}"), None


def _solve(task: SweepTask, keep_K: bool, isolate: bool) -> tuple[dict, np.ndarray | None]:
    return _solve_isolated(task, keep_K) if isolate else _solve_here(task, keep_K)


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


# --- the sweep -----------------------------------------------------------------------------------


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
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 1:
        raise ValueError(f"workers must be an integer >= 1, got {workers!r}")
    import dask
    from distributed import LocalCluster

    env = {**dask.config.get("distributed.nanny.pre-spawn-environ", {}), **ONE_THREAD}
    touched = set(env) | {"PYTHONHASHSEED"}  # the nanny also sets a hash seed of its own
    saved = {k: os.environ.get(k) for k in touched}
    try:
        with dask.config.set({"distributed.nanny.pre-spawn-environ": env}):
            cluster = LocalCluster(n_workers=int(workers), threads_per_worker=1, processes=True, host="127.0.0.1",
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


def _mode(workers, scheduler) -> str:
    if isinstance(workers, bool) or not isinstance(workers, numbers.Integral) or workers < 0:
        raise ValueError(f"workers must be an integer >= 0 (0: one row after another in this process), got {workers!r}")
    if scheduler is None:
        return "serial" if workers == 0 else f"{workers} local workers"
    if workers:
        raise ValueError("give workers (a local cluster) or scheduler (a running one), not both")
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ValueError(f"scheduler must be an address such as 'tcp://127.0.0.1:8786', got {scheduler!r}")
    return f"scheduler {scheduler}"


def _task_list(tasks) -> list[SweepTask]:
    """The tasks, each key once (first occurrence kept), checked."""
    if isinstance(tasks, SweepGrid):
        tasks = tasks.tasks()
    if isinstance(tasks, str | bytes) or not isinstance(tasks, Iterable):
        raise ValueError(f"tasks must be a SweepGrid or SweepTasks, got {tasks!r}")
    unique = {}
    for task in tasks:
        if not isinstance(task, SweepTask):
            raise ValueError(f"tasks must be a SweepGrid or SweepTasks, got an item {task!r}")
        unique.setdefault(task.key, task)
    if not unique:
        raise ValueError("tasks is empty: a sweep needs at least one task")
    return list(unique.values())


def _mismatch(path: Path, foreign: list[str], rows: dict, tasks: list[SweepTask]) -> str:
    """The error for a file holding rows that are not tasks of this sweep: which fields differ."""
    theirs = rows[foreign[0]].get("params", {})
    ours = [t.params() for t in tasks]
    differ = [name for name in ("model", "level", "Re", "lam", "method", "tol", "backend", "options")
              if all(p[name] != theirs.get(name) for p in ours)]
    what = f"differ from this sweep's in {', '.join(differ)}" if differ else "are combinations this sweep does not have"
    return (f"{path} holds {len(foreign)} row(s) that are not in this sweep (e.g. {foreign[0]!r}), whose parameters "
            f"{what}. A sweep file only grows (resume it, or add points): choose another output file, or delete "
            "this one to start again")


def _load(path: Path, tasks: list[SweepTask]) -> dict:
    """The sweep file's content to resume, or a new one; refuses a file that is not this sweep's."""
    if not path.exists():
        return {"format": FORMAT, "runs": [], "rows": {}}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot resume from {path}: {_message(exc)}; move it away or choose another output file") \
            from None
    if not isinstance(data, dict) or data.get("format") != FORMAT or not isinstance(data.get("rows"), dict):
        raise ValueError(f"{path} is not a sweep file (format {FORMAT!r}); move it away or choose another output file")
    keys = {t.key for t in tasks}
    foreign = [k for k in data["rows"] if k not in keys]
    if foreign:
        raise ValueError(_mismatch(path, foreign, data["rows"], tasks))
    return data


def _write(path: Path, data: dict) -> None:
    """Write the sweep file atomically: a killed sweep leaves the previous file, never half of one."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(data, indent=1, allow_nan=False))
        os.replace(tmp, path)
    except OSError as exc:
        raise OSError(f"cannot write the sweep file {path}: {exc.strerror or exc}") from None


def _K_file(path: Path, key: str) -> Path:
    """Where ``K`` of a row goes: ``<sweep file stem>_K/<key, file-safe>-<hash of key>.npy``."""
    safe = re.sub(r"[^A-Za-z0-9.=+-]+", "_", key)[:150]
    return Path(f"{path.stem}_K") / f"{safe}-{hashlib.sha1(key.encode()).hexdigest()[:8]}.npy"


def _git_commit() -> dict:
    """Commit of the package's checkout and whether it has uncommitted changes (None outside git)."""
    def git(*args):
        return subprocess.run(["git", *args], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).parent).stdout.strip()
    try:
        commit = git("rev-parse", "HEAD")
        return {"commit": commit or None, "dirty": bool(git("status", "--porcelain")) if commit else None}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def _provenance(tasks, mode: str, isolate: bool, note: Mapping | None) -> dict:
    return {"started": _now(), "finished": None, "seconds": None, "version": __version__, **_git_commit(),
            "python": platform.python_version(), "platform": platform.platform(), "host": socket.gethostname(),
            "cores": os.cpu_count(), "command": list(sys.argv), "mode": mode, "isolate": isolate,
            "grid": tasks.describe() if isinstance(tasks, SweepGrid) else None, "workers": {},
            "note": _jsonable(dict(note or {}))}


def _check_writable(path: Path) -> None:
    probe = path.with_name(path.name + ".tmp")
    _write(probe, {})
    probe.unlink()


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


if __name__ == "__main__":
    _row_process(sys.argv[1:])
