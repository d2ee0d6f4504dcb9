"""The matrices of the shifted solves: ``[[A(ᵀ) + qM, G], [Gᵀ, 0]]`` on one sparsity pattern, and the mass forms.

:class:`SaddleMatrices` is what an operator factorises and multiplies by: for a key
``(form, q)`` the transposed (``'T'``: ``Aᵀ + qM``) or non-transposed (``'N'``) saddle matrix,
the mass saddle matrix (``'mass'``: ``[[M, G], [Gᵀ, 0]]``, the Leray projection) or ``M`` itself
(``'plain_mass'``); with ``G`` of no columns the saddle matrices are ``A(ᵀ) + qM`` (an ODE).
It also holds the scales the solves' checks need and the residual of an updated (feedback)
solve.  Since ``M = Mᵀ``, the non-transposed matrix is the transpose of the transposed one at the
same shift (``forms_share``): its solves use that factorisation, solved transposed.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

__all__ = ["SaddleMatrices", "ShiftedSaddle", "cache_key"]


def cache_key(form: str, q: complex) -> tuple:
    """``(form, q)`` with a real ``q`` stored as a float, and ``q = 0`` for the mass forms.

    Example
    -------
    >>> cache_key("T", -1 + 0j), cache_key("mass", 5.0)
    (('T', -1.0), ('mass', 0.0))
    """
    q = complex(q)
    q = q.real if q.imag == 0 else q
    return (form, q if form in ("T", "N") else 0.0)


class ShiftedSaddle:
    """The saddle matrices ``[[base + q M, G], [Gᵀ, 0]]`` of one form, for any ``q``, on one sparsity pattern.

    The pattern is the union of the blocks' patterns.  SciPy's sums drop entries that cancel, so
    ``base + q M`` could change its pattern with ``q``; a fixed pattern lets all shifts share one
    PARDISO analysis.

    Parameters
    ----------
    base, M, G : scipy.sparse matrices
        ``Aᵀ`` or ``A`` (``n_v x n_v``), the mass matrix and the gradient (``n_v x n_p``).
    """

    def __init__(self, base, M, G):
        n_v, n_p = G.shape
        n = n_v + n_p
        # each block in the coordinates of the whole matrix, canonical CSR (duplicates summed,
        # explicit zeros kept: they belong to the pattern)
        blocks = [_embedded(base, 0, 0, n), _embedded(M, 0, 0, n), _embedded(G, 0, n_v, n),
                  _embedded(G.T, n_v, 0, n)]
        # the union of the patterns, canonical: SciPy's sums of CSR matrices
        ones = [_indicator(b) for b in blocks]
        union = sum(ones[1:], ones[0])
        self.pattern = sp.csr_matrix((np.ones(union.nnz, dtype=np.int8), union.indices.astype(np.int32),
                                      union.indptr.astype(np.int32)), shape=(n, n))
        # the union's position of each block entry: the union numbered 1…nnz, read on the block's pattern
        numbered = sp.csr_matrix((np.arange(1, union.nnz + 1, dtype=float), union.indices, union.indptr), shape=(n, n))
        parts = []
        for b, one in zip(blocks, ones, strict=True):
            at = numbered.multiply(one).tocsr()  # the block's pattern, in its canonical order
            part = np.zeros(union.nnz)
            part[at.data.astype(np.int64) - 1] = b.data
            parts.append(part)
        self._fixed = parts[0] + parts[2] + parts[3]
        self._mass = parts[1]

    def matrix(self, q: complex) -> sp.csr_matrix:
        """The saddle matrix at shift ``q`` (real for real ``q``)."""
        data = self._fixed + q * self._mass
        return sp.csr_matrix((data, self.pattern.indices, self.pattern.indptr), shape=self.pattern.shape)


def _embedded(block, r0: int, c0: int, n: int) -> sp.csr_matrix:
    """``block`` placed at row ``r0``, column ``c0`` of an ``n × n`` matrix: canonical CSR, explicit zeros kept."""
    b = sp.coo_matrix(block)
    out = sp.csr_matrix((b.data, (b.row.astype(np.int64) + r0, b.col.astype(np.int64) + c0)), shape=(n, n))
    out.sum_duplicates()
    return out


def _indicator(matrix: sp.csr_matrix) -> sp.csr_matrix:
    """Ones on the stored entries of a canonical CSR matrix."""
    return sp.csr_matrix((np.ones(matrix.nnz), matrix.indices, matrix.indptr), shape=matrix.shape)


def _longest_row(matrix: sp.csr_matrix) -> int:
    """The most stored entries in one row of a CSR matrix."""
    return int(np.diff(matrix.indptr).max(initial=0))


class SaddleMatrices:
    """The matrices of one index-2 pencil (or ODE) as the solves need them.

    Parameters
    ----------
    M, A, G : scipy.sparse matrices
        Mass (``n_v x n_v``, symmetric positive definite), system matrix and gradient
        (``n_v x n_p``; no columns for an ODE).

    Example
    -------
    >>> mats = SaddleMatrices(sp.eye(3), -2.0 * sp.eye(3), sp.csr_matrix((3, 0)))
    >>> mats.matrix(("T", -1.0)).toarray().diagonal()
    array([-3., -3., -3.])
    """

    def __init__(self, M, A, G):
        self.M, self.A, self.G = sp.csr_matrix(M), sp.csr_matrix(A), sp.csr_matrix(G)
        self.n_v, self.n_p = self.G.shape
        # with M = Mᵀ one factorisation of a shift serves both forms
        self.forms_share = (self.M != self.M.T).nnz == 0
        self._shifted: dict = {}  # form -> ShiftedSaddle, made on first use
        self._zero = sp.csr_matrix((self.n_p, self.n_p))
        self._tau = None  # ‖A‖₁ / ‖M‖₁
        self._scale = None  # ‖A‖₁, ‖M‖₁, ‖G‖₁ and the longest row: the scale of feedback solves' backward errors
        self._AT = self._GT = None  # Aᵀ, Gᵀ as CSR, made for the first residual of a feedback solve

    @property
    def size(self) -> int:
        """Rows of a saddle matrix, ``n_v + n_p``."""
        return self.n_v + self.n_p

    def rows(self, form: str) -> int:
        """Rows of the matrix of ``form`` (``n_v`` for ``'plain_mass'``)."""
        return self.n_v if form == "plain_mass" else self.size

    def shifted(self, form: str) -> ShiftedSaddle:
        """The shifted saddle matrices of ``form`` (``'T'`` or ``'N'``)."""
        if form not in self._shifted:
            self._shifted[form] = ShiftedSaddle(self.A.T if form == "T" else self.A, self.M, self.G)
        return self._shifted[form]

    def matrix(self, key) -> sp.csr_matrix:
        """The matrix of the cache key ``(form, q)``."""
        form, q = key
        if form == "plain_mass":
            return self.M
        if form == "mass":
            return sp.bmat([[self.M, self.G], [self.G.T, self._zero]], format="csr")
        return self.shifted(form).matrix(q)

    def tau(self) -> float:
        """``‖A‖₁ / ‖M‖₁``: the shift at which the two blocks balance."""
        if self._tau is None:
            self._tau = float(spla.norm(self.A, 1) / max(spla.norm(self.M, 1), np.finfo(float).tiny))
        return self._tau

    def scale(self) -> tuple[float, float, float, int]:
        """``‖A‖₁, ‖M‖₁, ‖G‖₁`` and the longest row of ``[A(ᵀ) + qM, G]`` (an upper bound)."""
        if self._scale is None:
            norms = tuple(float(spla.norm(m, 1)) if m.nnz else 0.0 for m in (self.A, self.M, self.G))
            width = max(_longest_row(self.A), _longest_row(self.A.T.tocsr())) + _longest_row(self.M) \
                + _longest_row(self.G)
            self._scale = (*norms, width)
        return self._scale

    def closed_loop_residual(self, form: str, q: complex, U, V, rhs: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``[rhs; 0] − [[A(ᵀ) + qM − U Vᵀ, G], [Gᵀ, 0]] x`` for full solutions ``x``."""
        xv, xp = x[: self.n_v], x[self.n_v:]
        if self._AT is None:
            self._AT, self._GT = self.A.T.tocsr(), self.G.T.tocsr()
        Ax = self._AT @ xv if form == "T" else self.A @ xv
        top = rhs - (Ax + q * (self.M @ xv) + self.G @ xp - U @ (V.T @ xv))
        return np.vstack([top, -(self._GT @ xv)])
