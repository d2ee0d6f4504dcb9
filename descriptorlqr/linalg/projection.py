"""A dense M-orthonormal basis of ``ker Gᵀ``, for the projected dense model of coarse systems.

The projections themselves, ``Πᵀ = I − M⁻¹G(GᵀM⁻¹G)⁻¹Gᵀ`` on velocities and its dual ``Π`` on
right-hand sides (section 2.3 of the paper), are never formed: the operator applies them with
one solve with ``[[M, G], [Gᵀ, 0]]`` each (:meth:`~descriptorlqr.operators.Operator.project_velocity`).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["mass_orthonormal_nullspace"]


def mass_orthonormal_nullspace(M, G) -> np.ndarray:
    """Dense ``T`` with ``Gᵀ T = 0`` and ``Tᵀ M T = I`` spanning ``ker Gᵀ``.

    Only for coarse models: costs a dense SVD of ``Gᵀ``.
    """
    Gd = G.toarray() if hasattr(G, "toarray") else np.asarray(G)
    Md = M.toarray() if hasattr(M, "toarray") else np.asarray(M)
    Q = sla.null_space(Gd.T)
    L = np.linalg.cholesky(Q.T @ Md @ Q)
    return sla.solve_triangular(L, Q.T, lower=True).T
