"""Low-rank factors, column compression and factored residual norms.

Norms of symmetric matrices ``U D Uᵀ`` whose columns are projected right-hand sides
(``U = Π U``) are measured in the coordinates of an M-orthonormal basis ``T`` of ``ker Gᵀ``,
i.e. as ``‖Tᵀ U D Uᵀ T‖₂`` — exactly the residual norm of the dense projected equation.  Since
``T Tᵀ = Πᵀ M⁻¹``, this equals the largest ``|eig(D Uᵀ M⁻¹ U)|`` and needs one solve with ``M``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["LowRankFactor", "compress_columns", "factored_norm"]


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


def factored_norm(U: np.ndarray, signs: np.ndarray, mass_solve=None, *, MinvU: np.ndarray | None = None) -> float:
    """``‖Tᵀ U diag(signs) Uᵀ T‖₂`` for projected ``U``.

    Give either ``mass_solve(x) = M⁻¹ x`` or the product ``MinvU = M⁻¹ U`` (which the ADI
    and RADI recurrences update without solves).
    """
    if U.shape[1] == 0:
        return 0.0
    gram = U.T @ (MinvU if MinvU is not None else mass_solve(U))
    gram = 0.5 * (gram + gram.T)
    # eigenvalues of D·gram equal those of gram^½ D gram^½ (symmetric)
    w, V = np.linalg.eigh(gram)
    w = np.clip(w, 0.0, None)
    half = (V * np.sqrt(w)) @ V.T
    return float(np.max(np.abs(sla.eigvalsh(half @ (signs[:, None] * half)))))
