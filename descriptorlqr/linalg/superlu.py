"""SciPy SuperLU factorisations: general sparse LU (COLAMD) and the ``L D Lᵀ`` of an SPD mass matrix.

SuperLU always runs inside ``openblas_single_thread()``: threaded BLAS made complex SuperLU
factorisations 10-20x slower on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import SolverError
from .threads import openblas_single_thread

__all__ = ["SuperLUFactor", "spd_factorize"]


class SuperLUFactor:
    """SuperLU factorisation (COLAMD, one BLAS thread)."""

    #: The operations of the factorisation and of a substitution are not counted (PARDISO and MUMPS count them).
    flops: float | None = None
    substitution_flops: float | None = None

    def __init__(self, matrix: sp.spmatrix, *, symmetric: bool = False):
        with openblas_single_thread():
            try:
                if symmetric:  # diagonal pivots of a symmetric ordering: M = Pᵀ L D Lᵀ P
                    self._lu = spla.splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                         options={"SymmetricMode": True})
                else:
                    self._lu = spla.splu(sp.csc_matrix(matrix), permc_spec="COLAMD")
            except RuntimeError as exc:
                raise SolverError(f"SuperLU could not factorise the matrix: {exc}") from None
        self.dtype = self._lu.L.dtype
        self.nbytes = int((self._lu.L.nnz + self._lu.U.nnz) * self.dtype.itemsize * 1.5)
        self.last_unrefined, self.last_residual = 0, 0.0  # no refinement: same interface as PARDISO
        self.last_residual_block = None  # no residual computed: the saddle layer multiplies itself

    def solve(self, rhs: np.ndarray, refine_tol: float | None = None, transpose: bool = False) -> np.ndarray:
        """Solve with the factors, or with their transpose (``refine_tol`` is accepted for
        symmetry with PARDISO: SuperLU solves of these matrices are accurate to 1e-14 without
        refinement)."""
        if self._lu is None:
            raise SolverError("this SuperLU factorisation has been released")
        rhs = np.asarray(rhs)
        if np.iscomplexobj(rhs) and self.dtype.kind != "c":
            return self.solve(rhs.real, transpose=transpose) + 1j * self.solve(rhs.imag, transpose=transpose)
        with openblas_single_thread():
            return self._lu.solve(np.asarray(rhs, dtype=np.result_type(self.dtype, rhs.dtype)),
                                  trans="T" if transpose else "N")

    def release(self) -> None:
        """Drop the factors (same interface as :meth:`PardisoFactor.release`)."""
        self._lu = None


def spd_factorize(matrix: sp.spmatrix) -> SuperLUFactor:
    """Factorise a symmetric matrix with diagonal pivots and check that it is positive definite.

    With a symmetric ordering and no row interchanges the pivots are the ``D`` of
    ``P M Pᵀ = L D Lᵀ``, and by Sylvester's law of inertia ``M`` is positive definite exactly
    when all of them are positive (level-1 mass matrix: 24 ms).

    Raises
    ------
    SolverError
        If ``matrix`` is not positive definite (the message gives the count of non-positive pivots).
    """
    fac = SuperLUFactor(matrix, symmetric=True)
    pivots = fac._lu.U.diagonal()
    if not np.array_equal(fac._lu.perm_r, fac._lu.perm_c):
        raise SolverError("a zero pivot forced a row interchange: the matrix is singular or indefinite")
    bad = int(np.sum(pivots <= 0))
    if bad:
        raise SolverError(f"{bad} of {pivots.size} pivots of its L D Lᵀ factorisation are not positive")
    return fac
