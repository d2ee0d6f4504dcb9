"""Dense LU factorisations of small matrices (reduced models), with the interface of the sparse ones."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

__all__ = ["DenseLU"]


class DenseLU:
    """LU factorisation (partial pivoting) of a small dense square matrix.

    Parameters
    ----------
    matrix : array_like, (r, r)
        The matrix.

    Example
    -------
    >>> DenseLU(np.array([[4.0, 1.0], [1.0, 3.0]])).solve(np.array([1.0, 2.0]))
    array([0.09090909, 0.63636364])
    """

    def __init__(self, matrix):
        self._lu = sla.lu_factor(np.asarray(matrix, dtype=float))

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``matrix⁻¹ rhs``."""
        return sla.lu_solve(self._lu, rhs)
