"""Solves with a low-rank update ``F − U Vᵀ`` from the factorisation of ``F`` (Sherman–Morrison–Woodbury), checked.

A feedback ``K`` enters the shifted matrices as ``Aᵀ − KᵀBᵀ`` (or ``A − BK``): section 3.1 of
the paper.  With ``F_u = F⁻¹ Ū`` and the capacitance matrix ``W = I − Vᵀ F_u`` (``Ū`` the update's
columns padded with zero constraint rows), ``(F − Ū Vᵀ)⁻¹ b = x + F_u W⁻¹ Vᵀ x`` for ``x = F⁻¹ b``,
so no factorisation ever depends on ``K``.  Where ``F`` is (nearly) singular, as at ``q = −λ``
for an eigenvalue ``λ`` that the feedback moves, the formula cancels and its solution is wrong
while the factorisation is not: every solution is checked against the updated matrix itself
(its backward error), refined with the same formula, and a shift where that fails raises
:class:`~descriptorlqr.errors.ShiftError` (the iterations move such a shift).
"""

from __future__ import annotations

import hashlib

import numpy as np

from ..errors import ShiftError
from .assembly import SaddleMatrices
from .refine import REFINE_MAXITER, REFINE_TOL, column_norms

__all__ = ["LowRankUpdates"]


class LowRankUpdates:
    """The SMW data of one operator: ``F_u``, ``W`` and the residual of ``F_u``'s solve per (form, shift, update).

    One update at a time per shift is kept (the iterations change ``K`` every step); the data
    of a factorisation go with it (:meth:`forget`).

    Parameters
    ----------
    matrices : SaddleMatrices
        The operator's matrices (residuals with the updated matrix, the scales of the checks).
    raw_solve : callable
        ``raw_solve(form, q, rhs, refine_tol, full_solution=..., with_residual=...)``: the
        operator's solve with the factorisation of ``F``.
    stats : CacheStats
        The operator's counters (SMW refinements, derived residuals, shift errors).

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> op = random_ode(6, seed=0).operator
    >>> U, V = 0.1 * np.ones((6, 1)), np.ones((6, 1))
    >>> op.updates.solve("T", -1.0, np.ones((6, 1)), U, V, None).shape
    (6, 1)
    """

    def __init__(self, matrices: SaddleMatrices, raw_solve, stats):
        self.matrices, self.raw_solve, self.stats = matrices, raw_solve, stats
        self._data: dict = {}  # key -> (F_u, W, residual of F_u's solve or None)

    @staticmethod
    def key(form: str, q: complex, U: np.ndarray, V: np.ndarray, refine_tol: float | None) -> tuple:
        """The data's key: form, shift, a hash of the update and the tolerance (looser data serve no stricter solve)."""
        q = complex(q)
        q = q.real if q.imag == 0 else q
        token = hashlib.sha1(np.ascontiguousarray(U).tobytes() + np.ascontiguousarray(V).tobytes()).hexdigest()
        return (form, q, token, refine_tol)

    def forget(self, cache_key: tuple) -> None:
        """Drop the data built on the factorisation ``cache_key`` (both forms where they share it)."""
        form, q = cache_key
        forms = ("T", "N") if form == "T" and self.matrices.forms_share else (form,)
        self._data = {k: v for k, v in self._data.items() if not (k[0] in forms and k[1] == q)}

    def clear(self) -> None:
        """Drop all data."""
        self._data.clear()

    def solve(self, form: str, q: complex, rhs: np.ndarray, U: np.ndarray, V: np.ndarray,
              refine_tol: float | None) -> np.ndarray:
        """Velocity part of ``(F − Ū Vᵀ)⁻¹ [rhs; 0]`` (``rhs``: ``n_v`` rows), refined to backward error ``refine_tol``.

        A new update is solved for together with the right-hand side (one block solve).
        """
        n_v = self.matrices.n_v
        key = self.key(form, q, U, V, refine_tol)
        k = rhs.shape[1]
        if key in self._data:
            x, r = self.raw_solve(form, q, rhs, refine_tol, full_solution=True, with_residual=True)
        else:  # a new feedback (every RADI step): one block solve for the right-hand side and U
            both, r_both = self.raw_solve(form, q, np.hstack([rhs, U.astype(rhs.dtype, copy=False)]), refine_tol,
                                          full_solution=True, with_residual=True)
            x, r = both[:, :k], None if r_both is None else r_both[:, :k]
            self.store(key, U, V, both[:, k:], None if r_both is None else r_both[:, k:])
        x, derived = self.correct(key, U, V, x, r)
        return self.refine(form, q, key, U, V, rhs, x, refine_tol, derived)[:n_v]

    def store(self, key: tuple, U: np.ndarray, V: np.ndarray, Fu: np.ndarray, residual=None) -> None:
        """Keep ``F_u`` and the update's capacitance matrix (the shift's only one); ``ShiftError`` if singular."""
        form, q = key[:2]
        small = np.eye(U.shape[1]) - V.T @ Fu[: self.matrices.n_v]
        if not np.all(np.isfinite(small)) or np.linalg.cond(small) > 1e14:
            raise ShiftError(f"Sherman-Morrison-Woodbury capacitance matrix is singular at q={complex(q):.6g}", shift=q)
        self._data = {k: v for k, v in self._data.items() if k[:2] != (form, q)}
        self._data[key] = (Fu, small, residual)  # residual: Ū − F Fu, or None

    def correct(self, key: tuple, U: np.ndarray, V: np.ndarray, x: np.ndarray, r: np.ndarray | None = None):
        """``F⁻¹ b`` (full vectors) to ``(F − U Vᵀ)⁻¹ b``, and its residual without another product with ``F``.

        Given the residual ``r = b − F x`` of the solve, the corrected one's is

            b − (F − Ū Vᵀ)(x + F_u s) = r + r_u s − Ū (W s − Vᵀ x),

        with ``r_u = Ū − F F_u`` the residual of the solve that made ``F_u`` — an identity for any
        ``x``, ``F_u`` and ``s``.  What it does not see is rounding at the scale of ``x`` and
        ``F_u s`` instead of their sum: that ``spread`` (per column ``‖x‖ + Σ ‖F_u e_j‖ |s_j|``) is
        returned too, for :meth:`refine`'s rounding bound.  Returns ``(x, None)`` without ``r``.

        Data dropped with a replaced factorisation are made again with the new one.
        """
        if key not in self._data:
            form, q, _, refine_tol = key
            Fu, r_u = self.raw_solve(form, q, U.astype(x.dtype, copy=False), refine_tol, full_solution=True,
                                     with_residual=True)
            self.store(key, U, V, Fu, r_u)
        Fu, small, r_u = self._data[key]
        n_v = self.matrices.n_v
        Vx = V.T @ x[:n_v]
        s = np.linalg.solve(small, Vx)
        corrected = x + Fu @ s
        if r is None or r_u is None:
            return corrected, None
        derived = r + r_u @ s
        derived[:n_v] -= U @ (small @ s - Vx)
        spread = column_norms(x) + column_norms(Fu) @ np.abs(s)
        return corrected, (derived, spread)

    def refine(self, form, q, key, U, V, rhs, x, refine_tol, derived=None):
        """Refine SMW solutions to backward error ``refine_tol``, or raise :class:`ShiftError`.

        The backward error ``‖r‖ / (‖F‖ ‖x‖ + ‖b‖)`` of each column (``F`` the updated saddle
        matrix, 1-norms of its blocks as its scale) is what a stable solve keeps at rounding level
        whatever the conditioning of ``F``; a cancelling SMW formula does not.  ``derived``
        (residual and spread from :meth:`correct`) settles the first check without a product when
        the residual plus the rounding it cannot see, ``γ · ‖F‖ · spread`` (``γ`` the first-order
        rounding bound of an inner product as long as a row of ``F`` or of the SMW sum), meets the
        tolerance; a cancelling formula has a large spread, and the residual is then computed
        with the updated matrix itself.
        """
        tol = REFINE_TOL if refine_tol is None else refine_tol
        nA, nM, nG, row_width = self.matrices.scale()
        scale = nA + abs(q) * nM + 2 * nG + np.abs(U).sum(axis=0).max() * np.abs(V).sum(axis=1).max()
        bnorm = column_norms(rhs)

        def backward_error(r, x):
            return column_norms(r) / np.maximum(scale * column_norms(x) + bnorm, np.finfo(float).tiny)

        if derived is not None:
            r, spread = derived
            gamma = (row_width + U.shape[1] + 2) * np.finfo(float).eps
            bound = (column_norms(r) + gamma * (scale * spread + bnorm)) / np.maximum(
                scale * column_norms(x) + bnorm, np.finfo(float).tiny)
            self.stats.derived_residuals += 1
            if not np.any(bound > tol):
                return x
            self.stats.derived_rejected += 1
        residual = self.matrices.closed_loop_residual
        for _ in range(REFINE_MAXITER):
            r = residual(form, q, U, V, rhs, x)
            bad = backward_error(r, x) > tol
            if not bad.any():
                return x
            self.stats.smw_refinements += 1
            dx = self.raw_solve(form, q, r[:, bad], refine_tol, full_solution=True)
            x[:, bad] += self.correct(key, U, V, dx)[0]
        eta = backward_error(residual(form, q, U, V, rhs, x), x)
        if np.any(eta > tol):
            self.stats.shift_errors += 1
            raise ShiftError(f"the feedback solve at q={complex(q):.6g} stays at backward error {eta.max():.1e} "
                             f"(tolerance {tol:.0e}) after {REFINE_MAXITER} refinement steps: the matrix without "
                             "the feedback is nearly singular at this shift", shift=q)
        return x
