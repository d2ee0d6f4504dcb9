"""The operator of a closed loop ``A − U Vᵀ`` from that of ``A``: the low-rank part stays out of every factorisation.

A feedback ``u = v + sign·K z`` turns ``A`` into ``A + sign·B K``, a sparse matrix plus a
low-rank one.  :class:`FeedbackOperator` wraps the operator of the sparse part: its products add
the low-rank part, and its solves hand it to the wrapped operator as the ``update=(U, V)`` pair
that every solve already takes (Sherman–Morrison–Woodbury, :mod:`~descriptorlqr.linalg.smw`),
stacked with the caller's own update.  So the closed loop shares the open loop's factorisations,
and nothing is factorised anew for it.
"""

from __future__ import annotations

import numpy as np

from ..operators import FactorCost

__all__ = ["FeedbackOperator", "stacked_update"]


def stacked_update(own: tuple[np.ndarray, np.ndarray], update, transpose: bool) -> tuple[np.ndarray, np.ndarray]:
    """The update pair of a solve with ``A − U Vᵀ`` (``own = (U, V)``) and the caller's ``update``, in one pair.

    ``A − U Vᵀ + qM − U₂ V₂ᵀ`` has the pair ``([U, U₂], [V, V₂])``; its transpose
    ``Aᵀ − V Uᵀ + qM − U₂ V₂ᵀ`` has ``([V, U₂], [U, V₂])``.

    Example
    -------
    >>> U, V = np.ones((4, 1)), np.zeros((4, 1))
    >>> [m.shape for m in stacked_update((U, V), (np.ones((4, 2)), np.ones((4, 2))), transpose=True)]
    [(4, 3), (4, 3)]
    """
    left, right = (own[1], own[0]) if transpose else own
    if update is None:
        return left, right
    return np.hstack([left, update[0]]), np.hstack([right, update[1]])


class FeedbackOperator:
    """:class:`~descriptorlqr.operators.Operator` of ``(A − U Vᵀ, M)`` on top of the operator of ``(A, M)``.

    Products add the low-rank part; a solve at ``q`` is the wrapped operator's solve with the
    update ``(U, V)`` (its transpose ``(V, U)`` for the transposed form) stacked with the caller's
    (:func:`stacked_update`).  Mass solves, projections, the cache and its counters are the
    wrapped operator's: the closed loop and the open loop share their factorisations.

    Parameters
    ----------
    base : Operator
        The operator of the sparse part ``(A, M)``.
    U, V : ndarray, (n, r)
        The low-rank part: the system matrix is ``A − U Vᵀ``.

    Attributes
    ----------
    base : Operator
        The wrapped operator.
    U, V : ndarray
        The low-rank part.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(6, seed=0)
    >>> K = np.ones((2, 6))
    >>> op = FeedbackOperator(sys.operator, sys.B, K.T)          # A − B K
    >>> x = op.solve(-1.0, np.ones(6), transpose=False)
    >>> bool(np.allclose(sys.A @ x - sys.B @ (K @ x) - sys.M @ x, np.ones(6)))
    True
    """

    def __init__(self, base, U: np.ndarray, V: np.ndarray):
        self.base = base
        self.U, self.V = U, V
        self.n, self.backend = base.n, base.backend

    @property
    def memory_budget(self) -> int:
        return self.base.memory_budget

    @property
    def refine_tol(self) -> float:
        return self.base.refine_tol

    @property
    def stats(self):
        return self.base.stats

    def apply_A(self, X: np.ndarray, *, transpose: bool = False) -> np.ndarray:
        """``(A − U Vᵀ) X`` (or ``(Aᵀ − V Uᵀ) X``)."""
        left, right = (self.V, self.U) if transpose else (self.U, self.V)
        return self.base.apply_A(X, transpose=transpose) - left @ (right.T @ X)

    def apply_M(self, X: np.ndarray) -> np.ndarray:
        """``M X``."""
        return self.base.apply_M(X)

    def solve(self, q: complex, rhs: np.ndarray, *, transpose: bool = True, update=None,
              refine_tol: float | None = None) -> np.ndarray:
        """The wrapped operator's solve with the low-rank part stacked into ``update``."""
        return self.base.solve(q, rhs, transpose=transpose, update=stacked_update((self.U, self.V), update, transpose),
                               refine_tol=refine_tol)

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``T Tᵀ rhs`` (the mass matrix has no low-rank part)."""
        return self.base.solve_mass(rhs)

    def solve_plain_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``M⁻¹ rhs``."""
        return self.base.solve_plain_mass(rhs)

    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """``Πᵀ v``."""
        return self.base.project_velocity(v)

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """``Π f``."""
        return self.base.project_dual(f)

    def factor_cost(self) -> FactorCost:
        """The wrapped operator's (the factorisations are its)."""
        return self.base.factor_cost()

    def release(self, q: complex, *, transpose: bool = True) -> None:
        """Free the wrapped operator's factorisation at ``q``."""
        self.base.release(q, transpose=transpose)

    def prefer(self, shifts, *, transpose: bool = True) -> None:
        """Keep the wrapped operator's factorisations at ``shifts``."""
        self.base.prefer(shifts, transpose=transpose)

    def clear(self) -> None:
        """Free every cached factorisation of the wrapped operator."""
        self.base.clear()

    def anchor_shift(self, dtype) -> complex:
        """The wrapped operator's."""
        return self.base.anchor_shift(dtype)
