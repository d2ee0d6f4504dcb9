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

__all__ = ["RefinedSolves", "REFINE_TOL", "REFINE_MAXITER"]

#: Relative residual (per right-hand side) that PARDISO and PETSc solves are refined to.
REFINE_TOL = 1e-12
#: Refinement steps at most; each costs one more forward/backward substitution.
REFINE_MAXITER = 3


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
        bnorm = np.maximum(np.linalg.norm(b, axis=0), np.finfo(float).tiny)
        matrix = self._matrix.T if transpose else self._matrix
        for step in range(REFINE_MAXITER + 1):
            r = b - matrix @ x
            rel = np.linalg.norm(r, axis=0) / bnorm
            bad = rel > tol
            if not bad.any() or step == REFINE_MAXITER:
                break
            x[:, bad] += self._substitute(r[:, bad], transpose)
            self.refinements += 1
        self.last_unrefined = int(bad.sum())
        self.last_residual = float(rel.max())
        self.last_residual_block = r  # of the returned x: the loop ends right after computing it
        return np.ascontiguousarray(x[:, 0] if vec else x)
