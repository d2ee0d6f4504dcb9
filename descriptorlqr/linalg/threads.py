"""Thread settings of the BLAS libraries, scoped to the work that needs them.

Nothing here acts at import: each setting is a context manager around the calls it is for, and
the previous state is restored on exit.  OpenBLAS (numpy, ARPACK) is pinned to one thread during
the sparse phases, where MKL PARDISO keeps its threads, and gets every core for the dense BLAS-3
work of the certificate; the dense CARE runs with every library on one thread.
"""

from __future__ import annotations

import functools
import os

__all__ = ["openblas_single_thread", "openblas_all_threads", "every_library_single_thread", "thread_controller",
           "thread_budget"]


@functools.cache
def thread_controller():
    """The process's ``threadpoolctl.ThreadpoolController``, scanned once on first use (a scan per call is slow).

    Imported here, not at the top: importing threadpoolctl sets ``KMP_DUPLICATE_LIB_OK`` in
    ``os.environ``, which ``import descriptorlqr`` should not do.
    """
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@functools.cache
def _openblas():
    # ``limit(limits={"openblas": 1})`` matches no library (the keys are user APIs or prefixes,
    # and the prefix is "libscipy_openblas"): select by internal API instead.
    return thread_controller().select(internal_api="openblas")


def openblas_single_thread():
    """Context pinning OpenBLAS (numpy/ARPACK) to one thread while MKL keeps its threads.

    Tall-skinny BLAS work between sparse solves gains nothing from threads, and OpenBLAS
    threads spinning between calls slowed interleaved PARDISO solves 3-5x on 2 cores.

    Example
    -------
    >>> with openblas_single_thread():
    ...     pass
    """
    return _openblas().limit(limits=1)


def openblas_all_threads():
    """Context giving OpenBLAS every core again, for dense BLAS-3 work between the sparse phases.

    The certificate of a Riccati solution is Gram matrices and eigendecompositions of a few
    hundred columns (see :mod:`descriptorlqr.equations.certify`), where threads pay.  "Every
    core" is ``OPENBLAS_NUM_THREADS`` (or ``OMP_NUM_THREADS``) when set, so that ranks of
    ``mpirun`` sharing a machine (``make test-mpi`` sets both to 1) do not oversubscribe it.

    Example
    -------
    >>> with openblas_all_threads():
    ...     pass
    """
    return _openblas().limit(limits=thread_budget())


def thread_budget() -> int:
    """The threads dense work may use: the user's ``OPENBLAS_NUM_THREADS`` / ``OMP_NUM_THREADS``, else every core.

    The cores are those this process may run on (its CPU affinity where the system reports it).

    Example
    -------
    >>> thread_budget() >= 1
    True
    """
    for name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS"):
        value = os.environ.get(name, "")
        if value.isdigit() and int(value) > 0:
            return int(value)
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def every_library_single_thread():
    """Context limiting every BLAS and OpenMP library threadpoolctl finds to one thread (the dense CARE).

    Example
    -------
    >>> with every_library_single_thread():
    ...     pass
    """
    return thread_controller().limit(limits=1)
