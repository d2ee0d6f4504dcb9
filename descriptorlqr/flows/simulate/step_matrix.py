"""The linear algebra of a time step: the operators in the free rows, the factorised BDF step matrix, the initial rates.

A BDF step solves, for the perturbation ``z`` at the free velocity DOFs and the perturbation
pressure ``p'``, the saddle-point system ``[[c M − A + K(z_ref), −D], [−Dᵀ, 0]]`` with the
boundary control either eliminated (state feedback, part of the matrix) or on the right-hand
side (a prescribed control).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from skfem import CellBasis, asm

from ...linalg.backends import factorize, require_refined, solve_once
from ..taylor_hood import convection
from .convection import ConvectionEvaluator, FrozenConvection

__all__ = ["FlowOperators", "StepMatrix", "initial_rates"]


@dataclass(frozen=True)
class FlowOperators:
    """The matrices of ``M z' = A z + D p' − N(z)``, ``Dᵀ z = 0`` that a time step needs.

    Parameters
    ----------
    free : ndarray
        The free velocity DOFs (the unknowns ``z``).
    M_rows, A_rows : scipy.sparse.csr_matrix
        Mass matrix and ``A = −(S/Re + K(w) + R(w))`` in the free rows, all velocity columns.
    D, Df : scipy.sparse.csr_matrix
        The pressure coupling on all velocity rows and in the free rows.
    feed : ndarray, (n_all, n_r)
        The boundary data ``qᵢ`` of unit controls on all velocity DOFs.
    K : ndarray or None
        The state feedback ``u = −K z`` (part of the step matrix), or ``None``.
    basis : skfem.Basis
        The velocity basis.
    backend : str
        The sparse direct solver.
    """

    free: np.ndarray
    M_rows: sp.csr_matrix
    A_rows: sp.csr_matrix
    D: sp.csr_matrix
    Df: sp.csr_matrix
    feed: np.ndarray
    K: np.ndarray | None
    basis: CellBasis
    backend: str

    @classmethod
    def of(cls, model, K: np.ndarray | None, backend: str) -> FlowOperators:
        """The operators of a flow model under the state feedback ``K`` (``None``: none)."""
        D = model.fe.D.tocsr()
        return cls(free=model.free, M_rows=model.fe.M.tocsr()[model.free], A_rows=model.A_free_rows, D=D,
                   Df=D[model.free], feed=model.feed, K=K, basis=model.fe.velocity, backend=backend)

    @property
    def n(self) -> int:
        """Number of free velocity DOFs."""
        return self.free.size

    @property
    def n_inputs(self) -> int:
        """Number of controls."""
        return self.feed.shape[1]

    @property
    def n_pressure(self) -> int:
        """Number of pressure DOFs."""
        return self.D.shape[1]

    def saddle(self, rows: sp.csr_matrix) -> sp.csr_matrix:
        """``[[rows[:, free], −D_free], [−D_freeᵀ, 0]]`` for momentum ``rows`` on all velocity columns."""
        return sp.bmat([[rows[:, self.free], -self.Df], [-self.Df.T, None]], format="csr")


class StepMatrix:
    """A BDF step ``[[c M − A + K(z_ref), −D], [−Dᵀ, 0]]`` in ``(z_free, p')`` with the boundary control eliminated.

    Factorised for ``z_ref`` (``None``: the Oseen operator about ``w`` alone).  Under state
    feedback the boundary data ``Σ uᵢ qᵢ`` with ``u = −K z_free`` are part of the matrix (a rank
    ``n_r`` coupling), so ``u`` is exactly ``−K z`` of the same step; otherwise the (prescribed)
    control goes to the right-hand side (:meth:`boundary`).  :meth:`solve` is exact for this
    matrix: the factorisation, the response ``Phi`` to unit boundary data and an ``n_r x n_r``
    system (Woodbury).

    Parameters
    ----------
    c : float
        The BDF coefficient of ``M`` (``1/dt`` for BDF1, ``1.5/dt`` for BDF2).
    ops : FlowOperators
        The flow's operators.
    zref : ndarray, optional
        The velocity (all DOFs) whose convection ``K(z_ref)`` the factorisation includes.
    """

    def __init__(self, c: float, ops: FlowOperators, zref: np.ndarray | None = None):
        self.ops = ops
        self.rows0 = (c * ops.M_rows - ops.A_rows).tocsr()  # free rows, all velocity columns
        self.refactor(zref)

    def refactor(self, zref: np.ndarray | None) -> None:
        """Factorise the step matrix with the convection ``K(z_ref)`` (``None``: without)."""
        ops = self.ops
        rows = self.rows0
        if zref is not None:
            rows = (rows + asm(convection, ops.basis, w=ops.basis.interpolate(zref)).tocsr()[ops.free]).tocsr()
        self.fac = factorize(ops.saddle(rows), ops.backend)
        self.Phi = self.fac.solve(np.vstack([-(rows @ ops.feed), ops.D.T @ ops.feed]))  # (n + n_p, n_r)
        require_refined(self.fac, "the boundary-control solve of the time stepper")
        self.zref = zref
        K = ops.K
        self.coupling = None if K is None else np.linalg.inv(np.eye(K.shape[0]) + K @ self.Phi[:ops.n])

    def solve(self, r: np.ndarray) -> np.ndarray:
        """The exact solution of the factorised step matrix (state feedback included) for ``r``."""
        a = self.fac.solve(r)
        require_refined(self.fac, "the saddle-point solve of a time step")
        K = self.ops.K
        if K is None:
            return a
        return a - self.Phi @ (self.coupling @ (K @ a[:self.ops.n]))

    def _rows(self, v: np.ndarray, frozen: FrozenConvection | None) -> np.ndarray:
        mom = self.rows0 @ v
        if frozen is not None:
            mom += frozen(v)[self.ops.free]
        return mom

    def boundary(self, u: np.ndarray, frozen: FrozenConvection | None) -> np.ndarray:
        """The step matrix (with the convection of ``frozen``, if any) times the boundary data ``Σ uᵢ qᵢ``."""
        v = self.ops.feed @ u
        return np.concatenate([self._rows(v, frozen), -(self.ops.D.T @ v)])

    def apply(self, x: np.ndarray, frozen: FrozenConvection) -> np.ndarray:
        """The step matrix with the convection ``K(z*)`` of ``frozen`` in place of ``K(z_ref)``, times ``x``."""
        ops = self.ops
        n, K = ops.n, ops.K
        v = np.zeros(ops.basis.N)
        v[ops.free] = x[:n]
        if K is not None:
            v -= ops.feed @ (K @ x[:n])
        return np.concatenate([self._rows(v, frozen) - ops.Df @ x[n:], -(ops.D.T @ v)])


def initial_rates(model, ops: FlowOperators, v0: np.ndarray,
                  conv: ConvectionEvaluator) -> tuple[np.ndarray, np.ndarray]:
    """``z'(0)`` on all velocity DOFs and the perturbation pressure ``p'(0)`` from ``M z' = A z + D p' − N(z)``.

    The boundary data are taken constant at ``t = 0``; zero for ``z(0) = 0``.
    """
    npr = ops.n_pressure
    if not np.any(v0):
        return np.zeros(v0.size), np.zeros(npr)
    x = solve_once(ops.saddle(ops.M_rows), np.concatenate([ops.A_rows @ v0 - conv(v0)[ops.free], np.zeros(npr)]),
                   ops.backend, what="the initial rates of the simulation")
    return model.full_velocity(x[:ops.n]), x[ops.n:]
