"""The sparse direct backends behind one call: :func:`factorize` with ``'pardiso'``, ``'superlu'`` or ``'petsc'``.

A factorisation has ``solve(rhs, refine_tol, transpose)``, ``release()``, ``nbytes`` (memory held
by the factors) and ``last_unrefined`` / ``last_residual`` (columns its refinement could not bring
to ``refine_tol``).  The backends live in one file each (:mod:`.pardiso`, :mod:`.superlu`,
:mod:`.petsc`: MUMPS, also across MPI ranks); this module chooses between them.  ``'auto'``
never chooses PETSc: it is asked for by name.
"""

from __future__ import annotations

import scipy.sparse as sp

from .pardiso import PardisoFactor, pardiso_entry
from .petsc import PetscFactor, petsc_available
from .refine import REFINE_MAXITER, REFINE_TOL
from .superlu import SuperLUFactor, spd_factorize

__all__ = ["available_backends", "factorize", "resolve_backend", "spd_factorize", "REFINE_TOL", "REFINE_MAXITER"]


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
    if backend not in ("pardiso", "superlu", "petsc"):
        raise ValueError(f"backend must be 'auto', 'pardiso', 'superlu' or 'petsc', got {backend!r}")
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
