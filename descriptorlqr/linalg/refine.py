"""Refined solves with a sparse factorisation: the solve of the PARDISO and PETSc backends.

A backend supplies its substitutions (``_substitute(b, transpose)``), the matrix it factorised
(``_matrix``, CSR), ``dtype`` and ``_n``; :class:`RefinedSolves` adds ``solve``, which refines
each column in double precision to a relative residual and reports the columns it could not
bring there (``last_unrefined`` / ``last_residual``: never silently accepted, the saddle layer
counts and logs them).  The residual block of the returned solution is kept too
(``last_residual_block``): the saddle layer derives the residual of a Sherman–Morrison–Woodbury
solution from it instead of multiplying again.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RefinedSolves", "REFINE_TOL", "REFINE_MAXITER", "column_norms"]

#: Relative residual (per right-hand side) that PARDISO and PETSc solves are refined to.
REFINE_TOL = 1e-12
#: Refinement steps at most; each costs one more forward/backward substitution.
REFINE_MAXITER = 3


def column_norms(X: np.ndarray) -> np.ndarray:
    """The 2-norms of the columns of ``X`` (2-D, real or complex), in one pass over the data.

    ``np.linalg.norm(X, axis=0)`` of a complex block makes the conjugate and the product as
    temporaries: 2.2 ms against 0.7 ms here for 72 308 × 9 (level 4), and every refined solve
    takes two or three such norms.  The sums are not pairwise: the relative error is at most
    ``rows · eps`` (1e-14 measured there), far below the tolerances the norms are compared with.

    Example
    -------
    >>> column_norms(np.array([[3.0, 1j], [4.0, 0.0]]))
    array([5., 1.])
    """
    X = np.asarray(X)
    complex_ = np.iscomplexobj(X)
    if X.ndim != 2 or X.dtype not in (np.float64, np.complex128):
        return np.linalg.norm(X, axis=0)
    if X.flags.c_contiguous:
        V = X.view(np.float64) if complex_ else X
        sums = np.einsum("ij,ij->j", V, V)
        if complex_:
            sums = sums[0::2] + sums[1::2]
    elif X.flags.f_contiguous:
        V = X.T.view(np.float64) if complex_ else X.T
        sums = np.einsum("ij,ij->i", V, V)
    else:
        return np.linalg.norm(X, axis=0)
    return np.sqrt(sums)


class RefinedSolves:
    """``solve`` for a factorisation that has ``_substitute``, ``_matrix``, ``dtype`` and ``_n``."""

    refinements = 0
    last_unrefined, last_residual = 0, 0.0  # of the last solve, read by the saddle layer
    last_residual_block: np.ndarray | None = None  # ``rhs − matrix @ x`` of the last solve

    def _substitute(self, b: np.ndarray, transpose: bool) -> np.ndarray:
        raise NotImplementedError

    def _check_live(self) -> None:
        """Raise ``SolverError`` if the factors have been released."""
        raise NotImplementedError

    def solve(self, rhs: np.ndarray, refine_tol: float | None = None, transpose: bool = False) -> np.ndarray:
        """Solve (with the transpose if ``transpose``) and refine each column to relative residual
        ``refine_tol`` (default :data:`REFINE_TOL`)."""
        rhs = np.asarray(rhs)
        if np.iscomplexobj(rhs) and self.dtype.kind != "c":
            xr = self.solve(rhs.real, refine_tol, transpose)
            unrefined, worst, r_real = self.last_unrefined, self.last_residual, self.last_residual_block
            xi = self.solve(rhs.imag, refine_tol, transpose)
            self.last_unrefined, self.last_residual = self.last_unrefined + unrefined, max(worst, self.last_residual)
            self.last_residual_block = r_real + 1j * self.last_residual_block
            return xr + 1j * xi
        self._check_live()
        tol = REFINE_TOL if refine_tol is None else refine_tol
        vec = rhs.ndim == 1
        b = np.asarray(rhs.reshape(self._n, -1), dtype=self.dtype)
        if b.shape[1] == 0:  # no columns: nothing to substitute (PARDISO rejects nrhs = 0 as inconsistent)
            self.last_unrefined, self.last_residual = 0, 0.0
            self.last_residual_block = np.zeros_like(b)
            return np.zeros_like(b)
        x = self._substitute(b, transpose)
        bnorm = np.maximum(column_norms(b), np.finfo(float).tiny)
        matrix = self._matrix.T if transpose else self._matrix
        for step in range(REFINE_MAXITER + 1):
            r = b - matrix @ x
            rel = column_norms(r) / bnorm
            bad = rel > tol
            if not bad.any() or step == REFINE_MAXITER:
                break
            x[:, bad] += self._substitute(r[:, bad], transpose)
            self.refinements += 1
        self.last_unrefined = int(bad.sum())
        self.last_residual = float(rel.max())
        self.last_residual_block = r  # of the returned x: the loop ends right after computing it
        return np.ascontiguousarray(x[:, 0] if vec else x)
