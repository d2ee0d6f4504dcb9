"""Whether a sparse matrix has full column rank, without dense algebra.

``G`` has full column rank exactly when ``GᵀG`` is positive definite.  :func:`column_rank_gap`
factorises ``GᵀG`` sparsely (SuperLU) and estimates its smallest eigenvalue by inverse iteration:
``σ_min(G)² ≈ λ_min(GᵀG)``, relative to ``λ_max ≤ ‖GᵀG‖₁``.  Forming ``GᵀG`` squares the
condition number, so the check resolves ``σ_min / σ_max`` down to about ``1e-7``
(:data:`RANK_GAP`): a gradient closer to rank deficiency than that makes every saddle-point solve
lose about 14 digits, and counts as rank deficient.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .threads import openblas_single_thread

__all__ = ["RANK_GAP", "column_rank_gap"]

#: ``σ_min(G) / σ_max(G)`` below which ``G`` counts as rank deficient.
RANK_GAP = 1e-7
#: Inverse-iteration steps (the gap to the next eigenvalue is huge when ``G`` is nearly deficient).
_STEPS = 6


def column_rank_gap(G: sp.spmatrix, *, seed: int = 0) -> float:
    """An estimate of ``σ_min(G) / σ_max(G)`` (``0.0`` when ``GᵀG`` is exactly singular).

    Parameters
    ----------
    G : sparse matrix, (n, m) with n ≥ m
        The matrix.
    seed : int
        Seed of the inverse iteration's start vector.

    Returns
    -------
    float
        The estimate; below :data:`RANK_GAP`, ``G`` is rank deficient to working precision.

    Examples
    --------
    >>> G = sp.csr_matrix(np.array([[1.0, 1.0], [0.0, 1.0], [1.0, 0.0]]))
    >>> column_rank_gap(G) > 0.5, column_rank_gap(sp.hstack([G[:, :1], G[:, :1]]).tocsr())
    (True, 0.0)
    """
    GtG = (G.T @ G).tocsc()
    scale = spla.norm(GtG, 1)
    if GtG.shape[0] == 0 or scale == 0.0:
        return 0.0 if GtG.shape[0] else 1.0
    with openblas_single_thread():
        try:
            lu = spla.splu(GtG, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        except RuntimeError:  # an exactly zero pivot: singular
            return 0.0
        x = np.random.default_rng(seed).standard_normal(GtG.shape[0])
        x /= np.linalg.norm(x)
        growth = 1.0
        for _ in range(_STEPS):
            y = lu.solve(x)
            growth = float(np.linalg.norm(y))
            if not np.isfinite(growth):
                return 0.0
            x = y / growth
    lam_min = float(x @ (GtG @ x))  # the Rayleigh quotient of the iterate, ≥ λ_min
    return float(np.sqrt(max(min(lam_min, 1.0 / growth), 0.0) / scale))
