"""The plain-ODE :class:`~descriptorlqr.operators.Operator`: ``M z' = A z + B u`` with no constraint.

With ``G`` empty the shifted matrices are ``A(ᵀ) + qM`` themselves (cached per shift, one shared
PARDISO analysis, Sherman–Morrison–Woodbury for a feedback: :mod:`~descriptorlqr.linalg.shifted`),
the projections are the identity and the projected ``M⁻¹`` is ``M⁻¹`` (the ``L D Lᵀ``
factorisation that checked ``M`` positive definite): no saddle matrix is ever made.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .assembly import SaddleMatrices
from .shifted import ShiftedOperator

__all__ = ["ODEOperator"]


class ODEOperator(ShiftedOperator):
    """Cached solves with ``Aᵀ + qM − UVᵀ`` (or ``A + qM − UVᵀ``) for an ODE.

    Parameters
    ----------
    M, A : scipy.sparse matrices
        Mass (symmetric positive definite) and system matrix, ``n × n``.
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver; ``'auto'`` prefers PARDISO above a size.
    memory_budget : int, optional
        Bytes the cached factorisations may hold together.
    mass_factor : object, optional
        A factorisation of ``M`` to solve with.

    Example
    -------
    >>> op = ODEOperator(sp.eye(4), -2.0 * sp.eye(4))
    >>> op.solve(0.0, np.ones(4))     # (Aᵀ + 0 M) x = 1
    array([-0.5, -0.5, -0.5, -0.5])
    """

    def __init__(self, M, A, backend: str = "auto", memory_budget: int | None = None, mass_factor=None):
        n = M.shape[0]
        super().__init__(SaddleMatrices(M, A, sp.csr_matrix((n, 0))), backend, memory_budget, mass_factor)

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``M⁻¹ rhs`` (no constraint to project out)."""
        return self.solve_plain_mass(rhs)

    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """``v`` (a copy): every velocity satisfies the absent constraint."""
        return np.array(v, copy=True)

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """``f`` (a copy)."""
        return np.array(f, copy=True)
