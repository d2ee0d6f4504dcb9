"""The index-2 :class:`~descriptorlqr.operators.Operator`: every solve a saddle-point solve, never the Leray projector.

For a shift ``q`` (real or complex) the *transposed* saddle matrix is

    F(q) = [[Aᵀ + q M, G], [Gᵀ, 0]]

(the Riccati/ADI iterations on ``Aᵀ X M + M X A``) and the *non-transposed* one is
``[[A + q M, G], [Gᵀ, 0]]`` (the dual equation and the spectrum); both forms share one
factorisation per shift (:mod:`~descriptorlqr.linalg.assembly`).  A feedback ``K`` enters by the
Sherman–Morrison–Woodbury formula (:mod:`~descriptorlqr.linalg.smw`), so no factorisation depends
on ``K``; factorisations are cached per shift under a memory budget
(:mod:`~descriptorlqr.linalg.shifted`).  The mass saddle matrix ``[[M, G], [Gᵀ, 0]]`` gives the
projections (section 2.3 of the paper) and the projected ``M⁻¹``.
"""

from __future__ import annotations

import numpy as np

from .assembly import SaddleMatrices
from .shifted import ShiftedOperator

__all__ = ["SaddlePointSolver"]


class SaddlePointSolver(ShiftedOperator):
    """Cached saddle-point solves ``[[Aᵀ + qM − UVᵀ, G], [Gᵀ, 0]] [x; *] = [rhs; 0]`` (or with ``A``).

    Parameters
    ----------
    M, A, G : scipy.sparse matrices
        Mass (``n_v x n_v``), system matrix and gradient (``n_v x n_p``).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver; ``'auto'`` prefers PARDISO.
    memory_budget : int, optional
        Bytes the cached factorisations may hold together (default
        :func:`~descriptorlqr.linalg.memory.default_memory_budget`).
    mass_factor : object, optional
        A factorisation of ``M`` to solve with (the one that checked ``M`` positive definite).

    Example
    -------
    >>> from descriptorlqr.synthetic import random_index2
    >>> sys = random_index2(30, 5, seed=0)
    >>> op = SaddlePointSolver(sys.M, sys.A, sys.G, backend="superlu")
    >>> x = op.solve(-1.0, np.ones(30))
    >>> bool(np.abs(sys.G.T @ x).max() < 1e-12)
    True
    """

    def __init__(self, M, A, G, backend: str = "auto", memory_budget: int | None = None, mass_factor=None):
        super().__init__(SaddleMatrices(M, A, G), backend, memory_budget, mass_factor)

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """Velocity part of ``[[M, G], [Gᵀ, 0]] [x; *] = [rhs; 0]``: ``T Tᵀ rhs``, the projected ``M⁻¹``."""
        return self.raw_solve("mass", 0.0, rhs)

    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """``Πᵀ v``: solve ``[[M, G], [Gᵀ, 0]] [x; p] = [M v; 0]`` and return ``x``."""
        return self.solve_mass(self.M @ v)

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """``Π f``: solve ``[[M, G], [Gᵀ, 0]] [x; p] = [f; 0]`` and return ``M x``."""
        return self.M @ self.solve_mass(f)
