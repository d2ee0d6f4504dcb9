"""Factored Riccati residuals and the exact line search of inexact Newton–Kleinman.

Benner, Heinkenschloss, Saak, Weichelt (2016): if ``X̃`` is the (inexact) Newton iterate from
``X`` with Lyapunov residual ``L`` and ``ΔK = K̃ − K``, then for every ``ξ``

    R(X + ξ (X̃ − X)) = (1 − ξ) R(X) + ξ L − ξ² ΔKᵀ ΔK,

so ``‖R‖_F²`` along the step is a quartic in ``ξ`` whose coefficients are traces of small
Gram matrices, and the new residual is again a low-rank symmetric factorisation.  All norms are
measured in the M-orthonormal coordinates of ``ker Gᵀ`` (see :mod:`descriptorlqr.linalg.lowrank`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..linalg.lowrank import projected_norm

__all__ = ["SymmetricFactor", "line_search"]


@dataclass
class SymmetricFactor:
    """``U diag(d) Uᵀ`` with projected ``U`` and the product ``MinvU = M⁻¹ U``.

    Attributes
    ----------
    U : ndarray, (n_v, r)
    d : ndarray, (r,)
    MinvU : ndarray, (n_v, r)
    """

    U: np.ndarray
    d: np.ndarray
    MinvU: np.ndarray

    @property
    def rank(self) -> int:
        return self.U.shape[1]

    def norm(self, ord: str | int = 2) -> float:
        """Spectral (``2``) or Frobenius (``'fro'``) norm in the projected coordinates."""
        return projected_norm(self.U, self.d, self.MinvU, ord)

    def compressed(self, rtol: float = 1e-14) -> SymmetricFactor:
        """Equivalent factor of minimal rank: ``d`` are the eigenvalues above ``rtol · max``."""
        if self.rank == 0:
            return self
        gram = self.U.T @ self.MinvU
        g, Q = np.linalg.eigh(0.5 * (gram + gram.T))
        ok = g > 1e-14 * max(g.max(), np.finfo(float).tiny)
        basis = Q[:, ok] / np.sqrt(g[ok])  # U @ basis is orthonormal in the projected coordinates
        S = Q[:, ok] * np.sqrt(g[ok])  # U = (U @ basis) @ Sᵀ
        core = S.T @ (self.d[:, None] * S)
        lam, Y = np.linalg.eigh(0.5 * (core + core.T))
        keep = np.abs(lam) > rtol * max(np.abs(lam).max(initial=0.0), np.finfo(float).tiny)
        T = basis @ Y[:, keep]
        return SymmetricFactor(self.U @ T, lam[keep], self.MinvU @ T)

    @staticmethod
    def combine(terms: list[tuple[float, SymmetricFactor]]) -> SymmetricFactor:
        """``Σ cᵢ Xᵢ`` as one factor (columns side by side)."""
        U = np.hstack([f.U for _, f in terms])
        d = np.concatenate([c * f.d for c, f in terms])
        MinvU = np.hstack([f.MinvU for _, f in terms])
        return SymmetricFactor(U, d, MinvU)


def _inner(a: SymmetricFactor, b: SymmetricFactor) -> float:
    """Frobenius inner product ``tr(Tᵀ A T Tᵀ B T)`` of two factored symmetric matrices."""
    if a.rank == 0 or b.rank == 0:
        return 0.0
    cross = a.U.T @ b.MinvU  # = Uaᵀ M⁻¹ Ub  (T Tᵀ = Πᵀ M⁻¹ and the U are projected)
    return float(np.sum((a.d[:, None] * cross) * (cross * b.d[None, :])))


def line_search(R: SymmetricFactor, L: SymmetricFactor, dK: SymmetricFactor,
                xi_max: float = 2.0) -> tuple[float, float, np.ndarray]:
    """Step length ``ξ ∈ (0, xi_max]`` minimising ``‖(1 − ξ) R + ξ L − ξ² ΔKᵀΔK‖_F``.

    Parameters
    ----------
    R : SymmetricFactor
        Riccati residual at the current iterate.
    L : SymmetricFactor
        Lyapunov (ADI) residual of the Newton step.
    dK : SymmetricFactor
        ``ΔKᵀ ΔK`` (``U = ΔKᵀ``, ``d = 1``).

    Returns
    -------
    xi : float
        Optimal step length.
    fro : float
        ``‖R(ξ)‖_F`` at that step.
    poly : ndarray
        Coefficients of ``‖R(ξ)‖_F²`` (highest degree first), for the record.
    """
    P = np.array([[_inner(x, y) for y in (R, L, dK)] for x in (R, L, dK)])
    # c(ξ) = (1 − ξ, ξ, −ξ²) as polynomials, highest degree first
    c = [np.array([-1.0, 1.0]), np.array([1.0, 0.0]), np.array([-1.0, 0.0, 0.0])]
    poly = np.zeros(5)
    for i in range(3):
        for j in range(3):
            term = np.polymul(c[i], c[j]) * P[i, j]
            poly[5 - term.size:] += term
    crit = np.roots(np.polyder(poly))
    cand = [xi_max] + [r.real for r in crit if abs(r.imag) < 1e-10 * max(1.0, abs(r)) and 0 < r.real < xi_max]
    values = [np.polyval(poly, x) for x in cand]
    best = int(np.argmin(values))
    return float(cand[best]), float(np.sqrt(max(values[best], 0.0))), poly
