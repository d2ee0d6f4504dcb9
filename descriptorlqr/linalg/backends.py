"""The sparse direct backends behind one call: :func:`factorize` with ``'pardiso'``, ``'superlu'`` or ``'petsc'``.

A factorisation has ``solve(rhs, refine_tol, transpose)``, ``release()``, ``nbytes`` (memory held
by the factors) and ``last_unrefined`` / ``last_residual`` (columns its refinement could not bring
to ``refine_tol``).  The backends live in one file each (:mod:`.pardiso`, :mod:`.superlu`,
:mod:`.petsc`: MUMPS, also across MPI ranks); this module chooses between them.  ``'auto'``
never chooses PETSc: it is asked for by name.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.sparse as sp

from ..choices import BACKENDS
from ..errors import SolverError
from .pardiso import PardisoFactor, PardisoFactorizer, pardiso_entry
from .petsc import PETSC_COMPLEX_RATIO, PetscFactor, petsc_available
from .refine import REFINE_MAXITER, REFINE_TOL, column_norms
from .superlu import SuperLUFactor, spd_factorize

__all__ = ["available_backends", "factorize", "factorizer", "PlainFactorizer", "solve_once", "require_refined",
           "resolve_backend", "spd_factorize", "REFINE_TOL", "REFINE_MAXITER", "ACCEPT_RESIDUAL"]

log = logging.getLogger(__name__)

#: Relative residual (per column) above which a solve of :func:`solve_once` or one checked by
#: :func:`require_refined` is not accepted.  Regression: one build of level 4 (Re 500) got a
#: stationary lifting from a PARDISO solve that its refinement could not repair, and with it a
#: ``B`` of norm 2e5 instead of 0.025; nothing said so, and the LQR of that model failed its
#: certificate (factored 2e-6, sketch 3e-9) with twice the RADI steps.
ACCEPT_RESIDUAL = 1e-8


def available_backends() -> list[str]:
    """Names of the sparse direct backends that work on this machine.

    Example
    -------
    >>> "superlu" in available_backends()
    True
    """
    names = ["superlu"]
    if pardiso_entry() is not None:
        names.insert(0, "pardiso")
    if petsc_available():
        names.append("petsc")
    return names


#: Saddle-point systems smaller than this use SuperLU under ``backend='auto'``.  Measured
#: (9 right-hand sides, complex shift): level 0 (1.2k unknowns) a tie; level 1 (5.4k)
#: PARDISO 5.1 ms vs SuperLU 8.1 ms; level 2 (13.9k) 15 ms vs 37 ms per block solve.
AUTO_PARDISO_MIN_SIZE = 2_000


def resolve_backend(backend: str, size: int | None = None) -> str:
    """Map ``'auto'`` to the fastest available backend and validate explicit names."""
    names = available_backends()
    if backend == "auto":
        if "pardiso" in names and (size is None or size >= AUTO_PARDISO_MIN_SIZE):
            return "pardiso"
        return "superlu"
    if backend not in BACKENDS or backend == "auto":
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    if backend not in names:
        raise ValueError(f"backend {backend!r} is not available here (available: {names})")
    return backend


def factorize(matrix: sp.spmatrix, backend: str = "auto") -> SuperLUFactor | PardisoFactor | PetscFactor:
    """Factorise a square sparse matrix with the chosen backend."""
    name = resolve_backend(backend, matrix.shape[0])
    if name == "pardiso":
        return PardisoFactor.of(matrix)
    if name == "petsc":
        return PetscFactor(matrix)
    return SuperLUFactor(matrix)


class PlainFactorizer:
    """How an operator factorises with SuperLU or PETSc: each matrix on its own, nothing shared, nothing to repair.

    Parameters
    ----------
    backend : {'superlu', 'petsc'}
        The solver.

    Example
    -------
    >>> f = PlainFactorizer("superlu")
    >>> f.factorize("T", sp.eye(3, format="csr")).solve(np.ones(3))
    array([1., 1., 1.])
    """

    def __init__(self, backend: str):
        self.backend = backend
        #: Bytes of a complex factorisation over those of a real one.
        self.complex_ratio = PETSC_COMPLEX_RATIO if backend == "petsc" else 2.0

    def factorize(self, form: str, matrix: sp.spmatrix, *, pattern=None, anchor=None):
        """Factorise ``matrix`` (``form``, ``pattern``, ``anchor`` serve shared analyses, which these lack)."""
        return factorize(matrix, self.backend)

    def shared_bytes(self) -> int:
        """Bytes held besides the factorisations: none."""
        return 0

    def analysis_bytes(self, form: str) -> int:
        """Bytes of a shared analysis: none."""
        return 0

    def repair(self, form: str, q: complex, factor, matrix):
        """No replacement: an inaccurate solve is reported (and a feedback solve's shift moved)."""
        return None


def factorizer(backend: str, stats):
    """How an operator with the resolved ``backend`` factorises: a :class:`~.pardiso.PardisoFactorizer` or a plain one.

    Example
    -------
    >>> from descriptorlqr.linalg.cache import CacheStats
    >>> factorizer("superlu", CacheStats()).complex_ratio
    2.0
    """
    return PardisoFactorizer(stats) if backend == "pardiso" else PlainFactorizer(backend)


def require_refined(factor, what: str) -> None:
    """Raise :class:`~descriptorlqr.errors.SolverError` naming ``what`` if the last solve of ``factor`` failed.

    Failed: a column kept a relative residual above :data:`ACCEPT_RESIDUAL` after refinement.
    For factorisations reused over many solves (a time stepper); the check reads the residual
    the refinement computed, so it costs nothing.
    """
    if factor.last_unrefined and factor.last_residual > ACCEPT_RESIDUAL:
        raise SolverError(f"{what}: {factor.last_unrefined} column(s) of the solve kept relative residual "
                          f"{factor.last_residual:.1e} after refinement (accepted: {ACCEPT_RESIDUAL:.0e})")


def solve_once(matrix: sp.spmatrix, rhs: np.ndarray, backend: str = "auto", *, what: str) -> np.ndarray:
    """Factorise ``matrix``, solve, and check every column's residual; SuperLU where the backend missed it.

    A solution with a column whose relative residual ``‖b − A x‖ / ‖b‖`` is above
    :data:`ACCEPT_RESIDUAL` is computed again with a SuperLU factorisation; if that misses
    too, :class:`~descriptorlqr.errors.SolverError` names ``what`` and the residuals.

    Example
    -------
    >>> A = sp.csr_matrix(np.array([[4.0, 1.0], [1.0, 3.0]]))
    >>> solve_once(A, np.array([1.0, 2.0]), "superlu", what="a 2 x 2 system")
    array([0.09090909, 0.63636364])
    """
    factor = factorize(matrix, backend)
    x = factor.solve(rhs)
    worst = _worst_residual(factor, matrix, rhs, x)
    if worst <= ACCEPT_RESIDUAL:
        return x
    first = resolve_backend(backend, matrix.shape[0])
    if first != "superlu":
        log.warning("%s: the %s solve has relative residual %.1e; solving again with SuperLU", what, first, worst)
        factor = factorize(matrix, "superlu")
        x = factor.solve(rhs)
        retry = _worst_residual(factor, matrix, rhs, x)
        if retry <= ACCEPT_RESIDUAL:
            return x
        raise SolverError(f"{what}: the solve has relative residual {worst:.1e} with {first} and {retry:.1e} with "
                          f"SuperLU (accepted: {ACCEPT_RESIDUAL:.0e})")
    raise SolverError(f"{what}: the SuperLU solve has relative residual {worst:.1e} (accepted: {ACCEPT_RESIDUAL:.0e})")


def _worst_residual(factor, matrix: sp.spmatrix, rhs: np.ndarray, x: np.ndarray) -> float:
    """Largest ``‖b − A x‖ / ‖b‖`` over the columns: the one the refinement of ``factor``
    computed for ``x`` (PARDISO, PETSc), else computed here (SuperLU keeps none)."""
    if getattr(factor, "last_residual_block", None) is not None:
        return float(factor.last_residual)
    n = matrix.shape[0]
    b = np.reshape(rhs, (n, -1))
    r = b - matrix @ np.reshape(x, (n, -1))
    scale = np.maximum(column_norms(b), np.finfo(float).tiny)
    return float((column_norms(r) / scale).max()) if b.shape[1] else 0.0
