"""One row of a sweep: a task's model built and its LQR solved, in this process or in a fresh one.

A row is a JSON-safe dict (:func:`_jsonable`): the task, the status and error, timings, the
worker, the whole history (read back by :func:`history_from_row`), the warnings, the peak memory
and the BLAS threads.  Any error of the solve is the row's result, never the sweep's end.
"""

from __future__ import annotations

import dataclasses
import datetime
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..equations.results import LQRHistory
from .tasks import SweepTask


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
    from ..flows.catalog import build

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

