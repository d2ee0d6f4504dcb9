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

from .dask_runner import local_cluster
from .rows import history_from_row
from .run import SweepResult, run_sweep
from .store import DEFAULT_OUT
from .tasks import SweepGrid, SweepTask

__all__ = ["SweepTask", "SweepGrid", "SweepResult", "run_sweep", "local_cluster", "history_from_row",
           "DEFAULT_OUT"]
