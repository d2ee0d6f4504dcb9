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

import functools
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import scipy.sparse as sp

from .threads import thread_budget

__all__ = ["RefinedSolves", "REFINE_TOL", "REFINE_MAXITER", "SPLIT_ROWS", "column_norms", "RowBlocks"]

#: Relative residual (per right-hand side) that PARDISO and PETSc solves are refined to.
REFINE_TOL = 1e-12
#: Refinement steps at most; each costs one more forward/backward substitution.
REFINE_MAXITER = 3
#: Matrices with at least this many rows have their residual products split over the cores
#: (SciPy's sparse products use one): level 6's complex saddle matrix (333k rows) times 11
#: columns took 0.17–0.22 s on one core and 0.094 s on two; level 1's (5.4k) gains nothing.
SPLIT_ROWS = 50_000


@functools.cache
def _workers(count: int) -> ThreadPoolExecutor:
    return ThreadPoolExecutor(count, thread_name_prefix="descriptorlqr-product")


class RowBlocks:
    """A CSR matrix as row blocks of about equal nonzeros that share its arrays; ``@`` runs one per core.

    SciPy's sparse–dense products release the GIL, so the blocks multiply in threads (the first
    on the calling one).

    Example
    -------
    >>> A = sp.random(60, 60, density=0.1, format="csr", random_state=0)
    >>> X = np.ones((60, 3))
    >>> bool(np.allclose(RowBlocks(A, 2) @ X, A @ X))
    True
    """

    def __init__(self, A: sp.csr_matrix, parts: int):
        self.shape, self.dtype = A.shape, A.dtype
        cuts = np.searchsorted(A.indptr, np.linspace(0, A.nnz, parts + 1)[1:-1])
        bounds = [0, *sorted(set(int(c) for c in cuts) - {0, A.shape[0]}), A.shape[0]]
        self.rows = list(zip(bounds[:-1], bounds[1:], strict=True))
        self.blocks = []
        for a, b in self.rows:
            s, e = A.indptr[a], A.indptr[b]
            block = sp.csr_matrix((b - a, A.shape[1]), dtype=A.dtype)  # then views of A's arrays, no copy
            block.data, block.indices, block.indptr = A.data[s:e], A.indices[s:e], A.indptr[a:b + 1] - s
            self.blocks.append(block)

    def __matmul__(self, X: np.ndarray) -> np.ndarray:
        X = np.ascontiguousarray(X)  # once, not once per block (SciPy ravels an F-ordered operand)
        out = np.empty((self.shape[0],) + X.shape[1:], dtype=np.result_type(self.dtype, X.dtype))

        def part(j):
            a, b = self.rows[j]
            out[a:b] = self.blocks[j] @ X

        pending = [_workers(len(self.blocks) - 1).submit(part, j) for j in range(1, len(self.blocks))]
        part(0)
        for f in pending:
            f.result()
        return out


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
    _row_blocks = None

    def _product(self, x: np.ndarray, transpose: bool) -> np.ndarray:
        """``matrix @ x`` (or with its transpose) for the residual, split over the cores where it pays.

        As many blocks as :func:`~descriptorlqr.linalg.threads.thread_budget` allows (ranks of
        ``mpirun`` that set ``OMP_NUM_THREADS=1`` stay on one thread).
        """
        threads = thread_budget()
        if transpose or self._matrix.shape[0] < SPLIT_ROWS or threads < 2 or not sp.issparse(self._matrix) \
                or self._matrix.format != "csr":
            return (self._matrix.T if transpose else self._matrix) @ x
        if self._row_blocks is None:
            self._row_blocks = RowBlocks(self._matrix, threads)
        return self._row_blocks @ x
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
        for step in range(REFINE_MAXITER + 1):
            r = b - self._product(x, transpose)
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
