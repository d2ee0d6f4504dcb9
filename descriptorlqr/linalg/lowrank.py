"""Low-rank factors, column compression and factored residual norms.

Norms of symmetric matrices ``U D Uᵀ`` whose columns are projected right-hand sides
(``U = Π U``) are measured in the coordinates of an M-orthonormal basis ``T`` of ``ker Gᵀ``,
i.e. as ``‖Tᵀ U D Uᵀ T‖₂`` — exactly the residual norm of the dense projected equation.  Since
``T Tᵀ = Πᵀ M⁻¹``, this equals the largest ``|eig(D Uᵀ M⁻¹ U)|`` and needs one solve with ``M``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["LowRankFactor", "compress_columns", "projected_norm", "compress_factor", "extend_basis", "mass_cholqr",
           "sparse_times"]

#: Gram eigenvalues below this fraction of the largest are dropped when a factor is made
#: M-orthonormal: ``X`` changes by at most that fraction of ``‖X‖`` per dropped direction.
GRAM_DROP = 1e-15
#: Directions of a factor with at least this fraction of the largest weight are normalised
#: through the Gram matrix; smaller ones (whose normalisation its rounding would spoil) are
#: orthogonalised column by column.
NORMALISE_WEIGHT = 1e-8
#: :func:`compress_factor` takes a factor of at most this many columns in one piece.
ONE_PASS_COLUMNS = 1024
#: New directions whose M-inner products with the basis are all below this are orthogonal to it
#: to rounding (:func:`extend_basis` then skips its last pass for them).
ORTHOGONAL = 8 * np.finfo(float).eps


class LowRankFactor:
    """``X ≈ Z Zᵀ`` with a real tall ``Z`` (never formed as a dense ``n x n`` array).

    Parameters
    ----------
    Z : ndarray, (n, r), or sequence of ndarrays (n, r_j)
        The factor, or its column blocks (as an iteration produces them): they are
        concatenated on the first access of :attr:`Z`, so a caller that needs only ``K``
        never pays for a second copy of the factor (on level 1, first-touch page faults of
        the 83 MB copy took about a second on the 2-core benchmark machine).
    """

    def __init__(self, Z):
        if isinstance(Z, np.ndarray):
            self._Z, self._blocks = Z, None
        else:
            self._blocks = [np.asarray(b) for b in Z]
            if not self._blocks:
                raise ValueError("Z: give an array or at least one column block")
            self._Z = None

    @property
    def Z(self) -> np.ndarray:
        """The factor as one ``(n, r)`` array (assembled from the blocks on first access)."""
        if self._Z is None:
            self._Z = np.hstack(self._blocks)
            self._blocks = None
        return self._Z

    @property
    def rank(self) -> int:
        """Number of columns of ``Z``."""
        return self._Z.shape[1] if self._Z is not None else sum(b.shape[1] for b in self._blocks)

    @property
    def shape(self) -> tuple[int, int]:
        n = (self._Z if self._Z is not None else self._blocks[0]).shape[0]
        return (n, n)

    def __matmul__(self, other):
        return self.Z @ (self.Z.T @ other)

    def __rmatmul__(self, other):
        return (other @ self.Z) @ self.Z.T

    def compressed(self, rtol: float = 1e-14) -> LowRankFactor:
        """Factor with linearly dependent columns removed (see :func:`compress_columns`)."""
        return LowRankFactor(compress_columns(self.Z, rtol))

    def __repr__(self) -> str:
        return f"LowRankFactor(n={self.shape[0]}, rank={self.rank})"


def compress_columns(Z: np.ndarray, rtol: float = 1e-14) -> np.ndarray:
    """``Ẑ`` with ``Ẑ Ẑᵀ ≈ Z Zᵀ`` dropping singular values below ``rtol * σ_max``."""
    if Z.shape[1] == 0:
        return Z
    Q, R = np.linalg.qr(Z)
    U, s, _ = np.linalg.svd(R)
    keep = s > rtol * s[0]
    return Q @ (U[:, keep] * s[keep])


def projected_norm(U: np.ndarray, d: np.ndarray, MinvU: np.ndarray, ord: str | int = 2) -> float:
    """``‖Tᵀ U diag(d) Uᵀ T‖`` for projected ``U`` (``T`` an M-orthonormal basis of ``ker Gᵀ``).

    ``MinvU = M⁻¹ U`` (the ADI and RADI recurrences update it without solves); ``ord`` is ``2``
    (spectral) or ``'fro'``.  The eigenvalues of ``diag(d)·gram`` (``gram = Uᵀ M⁻¹ U``) are those
    of the symmetric ``gram^½ diag(d) gram^½``, so no basis ``T`` is formed.

    Example
    -------
    >>> U = np.array([[1.0, 0.0], [0.0, 2.0]])
    >>> projected_norm(U, np.array([1.0, -1.0]), U), projected_norm(U, np.array([1.0, -1.0]), U, "fro")
    (4.0, 4.123105625617661)
    """
    if U.shape[1] == 0:
        return 0.0
    gram = U.T @ MinvU
    gram = 0.5 * (gram + gram.T)
    w, V = np.linalg.eigh(gram)
    w = np.clip(w, 0.0, None)
    half = (V * np.sqrt(w)) @ V.T
    ev = sla.eigvalsh(half @ (d[:, None] * half))
    return float(np.max(np.abs(ev))) if ord == 2 else float(np.sqrt(np.sum(ev**2)))


def sparse_times(M, X: np.ndarray) -> np.ndarray:
    """``M @ X`` for a sparse ``M``, with ``X`` in row-major order first.

    SciPy's sparse–dense product walks the rows of ``X``: on level 4 (n 64k) ``M`` times 475
    columns took 1.4 s with ``X`` in column-major order (a view, or the transpose of a
    triangular solve) and 0.19–0.70 s in row-major order.
    """
    return M @ np.ascontiguousarray(X)


def mass_cholqr(Q: np.ndarray, M) -> tuple[np.ndarray, np.ndarray]:
    """``Q L⁻ᵀ`` with ``Qᵀ M Q = L Lᵀ``, and ``L``: one pass that makes a nearly M-orthonormal ``Q`` orthonormal."""
    gram = Q.T @ sparse_times(M, Q)
    L = np.linalg.cholesky(0.5 * (gram + gram.T))
    return np.ascontiguousarray(sla.solve_triangular(L, Q.T, lower=True).T), L


def _as_blocks(X) -> list[np.ndarray]:
    """Column blocks: an array is one block; a list (or other iterable) of arrays gives its own."""
    return [X] if isinstance(X, np.ndarray) else list(X)


def _chunks(Z, size: int):
    """The columns of ``Z`` (an array or a list of column blocks) in pieces of about ``size`` columns."""
    blocks = _as_blocks(Z)
    pending, width = [], 0
    for b in blocks:
        for i in range(0, b.shape[1], size):
            piece = b[:, i:i + size]
            pending.append(piece)
            width += piece.shape[1]
            if width >= size:
                yield np.hstack(pending) if len(pending) > 1 else pending[0]
                pending, width = [], 0
    if pending:
        yield np.hstack(pending)


def compress_factor(Z, M, *, drop: float = GRAM_DROP, chunk: int = 256) -> tuple[np.ndarray, np.ndarray]:
    """``Q`` (M-orthonormal) and symmetric ``X̃`` with ``Z Zᵀ ≈ Q X̃ Qᵀ``, dropping weights below ``drop · ‖X‖``.

    A factor of at most :data:`ONE_PASS_COLUMNS` columns is taken in one piece (one Gram matrix
    and one eigendecomposition: on level 1, 886 columns, 0.46 s against 0.63 s in chunks of 256,
    and each dropped weight may be ``drop`` itself instead of ``drop`` over the number of chunks).
    Longer ones are taken ``chunk`` at a time: ``[Y, Z_c] U``, with ``U`` the eigenvectors of
    the small Gram matrix whose eigenvalues are kept, replaces ``Y`` (an orthogonal transformation,
    so no accuracy is lost to the conditioning of ``Z``), and ``Y`` never has more columns than
    the numerical rank plus one chunk.  Low-rank factors are far from full rank (a RADI factor of
    1838 columns has numerical rank 310 on level 0), so this costs ``O(n · columns · rank)``
    instead of the ``O(columns³)`` of one eigendecomposition of the whole Gram matrix.  The
    directions of large weight are then normalised (a Cholesky pass restores their
    orthogonality); those of small weight, whose normalisation the rounding of the Gram matrix
    would spoil, join the basis by :func:`extend_basis` unnormalised.

    Parameters
    ----------
    Z : ndarray (n, r), or a list of column blocks
    M : sparse SPD matrix
    """
    if sum(b.shape[1] for b in _as_blocks(Z)) <= ONE_PASS_COLUMNS:
        chunk = ONE_PASS_COLUMNS
    cols = list(_chunks(Z, chunk))
    n = cols[0].shape[0] if cols else (Z.shape[0] if isinstance(Z, np.ndarray) else 0)
    Y, w = np.zeros((n, 0)), np.zeros(0)  # Yᵀ M Y = diag(w)
    steps = max(len(cols), 1)
    for c in cols:
        # one row-major copy of a strided chunk serves the sparse product and both BLAS products
        # (level 4: a view cost 0.33 s in ``c @ U`` where the copy took 0.14 s)
        c = np.ascontiguousarray(c)
        Mc = M @ c
        cross = Y.T @ Mc
        gram = np.block([[np.diag(w), cross], [cross.T, c.T @ Mc]])
        gram = 0.5 * (gram + gram.T)
        mu, U = np.linalg.eigh(gram)
        # the errors of the dropped parts add up over the steps: each may drop drop/steps
        keep = mu > drop / steps * max(mu.max(), w.max(initial=0.0))
        # [Y, c] U without the copy of [Y, c] (on level 4 about 1 s over the 11 chunks)
        r = Y.shape[1]
        Y_new = c @ U[r:, keep]
        if r:
            Y_new += Y @ U[:r, keep]
        Y, w = Y_new, mu[keep]
    if not w.size:
        return Y, np.zeros((0, 0))
    big = w > NORMALISE_WEIGHT * w.max()
    Q, L = mass_cholqr(Y[:, big] / np.sqrt(w[big]), M)
    Xs = L.T @ (w[big][:, None] * L)
    if big.all():
        return Q, Xs
    Q2, C, S = extend_basis(Q, Y[:, ~big], M)
    r, r2 = Q.shape[1], Q2.shape[1]
    out = np.zeros((r + r2, r + r2))
    out[:r, :r] = Xs + C @ C.T
    out[:r, r:] = C @ S.T
    out[r:, :r] = S @ C.T
    out[r:, r:] = S @ S.T
    return np.hstack([Q, Q2]), out


def _mgs(V: np.ndarray, M, keep_above: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``V = U S`` with M-orthonormal ``U``, and ``M U``: Gram–Schmidt column by column, each twice.

    A column whose remainder has M-norm at most ``keep_above[j]`` adds no direction (its part
    along the earlier ones is kept in ``S``).
    """
    n, k = V.shape
    U = np.zeros((n, k), order="F")
    MU = np.zeros((n, k), order="F")
    S = np.zeros((k, k))
    t = 0
    for j in range(k):
        v = V[:, j].copy()
        for _ in range(2):
            h = MU[:, :t].T @ v
            v -= U[:, :t] @ h
            S[:t, j] += h
        Mv = M @ v
        norm = np.sqrt(max(float(v @ Mv), 0.0))
        if norm <= keep_above[j] or norm == 0.0:
            continue
        U[:, t], MU[:, t] = v / norm, Mv / norm
        S[t, j] = norm
        t += 1
    return U[:, :t], S[:t], MU[:, :t]


def extend_basis(Q, V: np.ndarray, M, *, block: int = 64, MQ=None,
                 with_mass: bool = False) -> tuple[np.ndarray, ...]:
    """``V = Q C + Q_new S`` with ``[Q, Q_new]`` M-orthonormal (``Q`` M-orthonormal on entry).

    A block of columns at a time: classical Gram–Schmidt against the basis so far, twice ("twice
    is enough"), Gram–Schmidt within the block, and once more against the basis for the new,
    normalised directions: a small remainder, normalised, is orthogonal to the basis only to
    ``eps·‖v‖/‖remainder‖``.  Nothing is dropped because it is small (only a direction that lies in
    the span after that last pass): in a residual the small parts of ``F̂ Q̂`` meet the large
    entries of ``X̂``, so the eigendecomposition of a Gram matrix, which resolves singular values
    only down to ``√eps`` of the largest, lost up to three digits of the residual on an ODE with
    ``‖X‖ = 10⁶``.  The passes against the basis are matrix–matrix products.  A block whose
    normalised directions are already orthogonal to the basis to :data:`ORTHOGONAL` skips the
    last pass (on level 4 five blocks of eight).

    ``Q`` is an array or a list of column blocks (``[Q, Q2]`` needs no stacked copy: on level 4
    a copy of ``Q`` and ``M Q`` into one array, 0.9 GB of fresh pages, took 2 s of a 2.2-s
    call for seven columns).  ``MQ`` is ``M Q`` (as ``Q``) if the caller has it; with
    ``with_mass`` the return has ``M Q_new`` last.  ``Q_new`` and ``M Q_new`` are column-major.
    """
    Qs = _as_blocks(Q)
    MQs = [sparse_times(M, U) for U in Qs] if MQ is None else _as_blocks(MQ)
    n, k = V.shape
    q0 = sum(U.shape[1] for U in Qs)
    new = np.zeros((n, k), order="F")
    Mnew = np.zeros((n, k), order="F")
    m = 0  # new directions so far

    def coefficients(W):
        """``[Q, new]ᵀ M W``, block by block."""
        return np.vstack([MU.T @ W for MU in (*MQs, Mnew[:, :m])])

    def subtract(W, h):
        """``W −= [Q, new] h`` in place."""
        at = 0
        for U in (*Qs, new[:, :m]):
            W -= U @ h[at:at + U.shape[1]]
            at += U.shape[1]

    coef = np.zeros((q0 + k, k))
    tiny = np.finfo(float).tiny
    for j0 in range(0, k, block):
        cols = slice(j0, min(j0 + block, k))
        Vb = np.array(V[:, cols], order="F")
        for _ in range(2):
            h = coefficients(Vb)
            subtract(Vb, h)
            coef[:q0 + m, cols] += h
        U, S, MU = _mgs(Vb, M, np.full(Vb.shape[1], tiny))
        if not U.shape[1]:
            continue
        h = coefficients(U)  # the last pass, on normalised directions
        if np.abs(h).max(initial=0.0) > ORTHOGONAL:
            subtract(U, h)
            coef[:q0 + m, cols] += h @ S
            U, S2, MU = _mgs(U, M, np.full(U.shape[1], 0.5))  # a direction that collapsed was rounding error
            S = S2 @ S
        t = U.shape[1]
        new[:, m:m + t], Mnew[:, m:m + t] = U, MU
        coef[q0 + m:q0 + m + t, cols] = S
        m += t
    out = (new[:, :m], coef[:q0], coef[q0:q0 + m])  # column-major: a row-major copy cost 0.3 s on level 4
    return out + (Mnew[:, :m],) if with_mass else out
