"""Discrete Leray projection by saddle-point solves, and a dense basis of ker Gᵀ for coarse models.

``Πᵀ = I − M⁻¹G(GᵀM⁻¹G)⁻¹Gᵀ`` maps velocities onto the discretely divergence-free ones and
``Π = I − G(GᵀM⁻¹G)⁻¹GᵀM⁻¹`` is its dual on right-hand sides (section 2.3 of the paper).
Neither is ever formed: each application is one solve with ``[[M, G], [Gᵀ, 0]]``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["project_velocity", "project_dual", "mass_orthonormal_nullspace"]


def project_velocity(saddle, v: np.ndarray) -> np.ndarray:
    """``Πᵀ v``: solve ``[[M, G], [Gᵀ, 0]] [x; p] = [M v; 0]`` and return ``x``."""
    return saddle.solve_mass(saddle.M @ v)


def project_dual(saddle, f: np.ndarray) -> np.ndarray:
    """``Π f``: solve ``[[M, G], [Gᵀ, 0]] [x; p] = [f; 0]`` and return ``M x``."""
    return saddle.M @ saddle.solve_mass(f)


def mass_orthonormal_nullspace(M, G) -> np.ndarray:
    """Dense ``T`` with ``Gᵀ T = 0`` and ``Tᵀ M T = I`` spanning ``ker Gᵀ``.

    Only for coarse models: costs a dense SVD of ``Gᵀ``.
    """
    Gd = G.toarray() if hasattr(G, "toarray") else np.asarray(G)
    Md = M.toarray() if hasattr(M, "toarray") else np.asarray(M)
    Q = sla.null_space(Gd.T)
    L = np.linalg.cholesky(Q.T @ Md @ Q)
    return sla.solve_triangular(L, Q.T, lower=True).T
