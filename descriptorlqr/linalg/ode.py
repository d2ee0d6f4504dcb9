"""The plain-ODE :class:`~descriptorlqr.operators.Operator`: ``M z' = A z + B u`` with no constraint.

With ``G`` empty the shifted matrices are ``A + qM`` itself (sparse LU, cached per shift like the
saddle matrices, one shared PARDISO analysis, Sherman–Morrison–Woodbury for a feedback), the
projections are the identity and the projected ``M⁻¹`` is ``M⁻¹`` (the ``L D Lᵀ`` factorisation
that checked ``M`` positive definite): no saddle matrix is ever made.
"""

from __future__ import annotations

import numpy as np

from .saddle import SaddlePointSolver

__all__ = ["ODEOperator"]


class ODEOperator(SaddlePointSolver):
    """Cached solves with ``Aᵀ + qM − UVᵀ`` (or ``A + qM − UVᵀ``) for an ODE.

    Parameters
    ----------
    M, A : scipy.sparse matrices
        Mass (symmetric positive definite) and system matrix, ``n × n``.
    backend, memory_budget, mass_factor
        As for :class:`~descriptorlqr.linalg.saddle.SaddlePointSolver`.

    Example
    -------
    >>> import scipy.sparse as sp
    >>> op = ODEOperator(sp.eye(4), -2.0 * sp.eye(4))
    >>> op.solve(0.0, np.ones(4))     # (Aᵀ + 0 M) x = 1
    array([-0.5, -0.5, -0.5, -0.5])
    """

    def __init__(self, M, A, backend: str = "auto", memory_budget: int | None = None, mass_factor=None):
        n = M.shape[0]
        super().__init__(M, A, np.zeros((n, 0)), backend=backend, memory_budget=memory_budget,
                         mass_factor=mass_factor)

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``M⁻¹ rhs`` (no constraint to project out)."""
        return self.solve_plain_mass(rhs)

    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """``v`` (a copy): every velocity satisfies the absent constraint."""
        return np.array(v, copy=True)

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """``f`` (a copy)."""
        return np.array(f, copy=True)
