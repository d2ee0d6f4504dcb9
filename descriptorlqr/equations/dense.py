"""Dense cross-checks on the projected coarse model through python-control.

The projected model uses an M-orthonormal basis ``T`` of ``ker Gᵀ`` (``z = T x̂``):
``Â = TᵀAT``, ``B̂ = TᵀB``, ``Ĉ = CT``.  A feedback on ``x̂`` lifts to ``K = K̂ TᵀM`` on the
velocity; a low-rank ``X ≈ ZZᵀ`` maps to ``X̂ = TᵀM Z ZᵀM T``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

__all__ = ["lqr_dense", "lyap_dense", "verify", "Verification"]


def _slycot_method() -> str | None:
    try:
        import slycot  # noqa: F401
    except ImportError:
        return None
    return "slycot"


def lqr_dense(sys, lam: float = 1.0):
    """Dense LQR of the projected model: ``K`` (``n_r x n_v``), ``X̂`` and closed-loop eigenvalues.

    Uses ``control.lqr`` (slycot when present) with ``Q = λ ĈᵀĈ`` symmetrised, ``R = I``,
    with BLAS pinned to one thread.
    """
    import control

    ss = sys.to_statespace()
    T = ss.basis
    A, B, C = np.array(ss.A), np.array(ss.B), np.array(ss.C)
    Q = lam * (C.T @ C)
    Q = 0.5 * (Q + Q.T)
    with threadpool_limits(1):
        Khat, X, E = control.lqr(A.copy(), B.copy(), Q, np.eye(B.shape[1]), method=_slycot_method())
    K = np.asarray(Khat) @ (T.T @ sys.M)
    return K, np.asarray(X), np.asarray(E)


def lyap_dense(sys, W: np.ndarray, transpose: bool = True) -> np.ndarray:
    """Dense ``X̂`` of the projected Lyapunov equation (``transpose`` as in :func:`~descriptorlqr.lyap`)."""
    import control

    ss = sys.to_statespace()
    T = ss.basis
    Wh = T.T @ np.asarray(W)
    A = np.array(ss.A)
    with threadpool_limits(1):
        X = control.lyap((A.T if transpose else A).copy(), Wh @ Wh.T)
    return 0.5 * (X + X.T)


@dataclass
class Verification:
    """Dense recomputation of a feedback's quality."""

    residual: float | None
    closed_loop: np.ndarray
    stable: bool
    rel_error_vs_dense: float | None


def verify(sys, K: np.ndarray, lam: float = 1.0, S=None, compare: bool = True) -> Verification:
    """Recompute the relative Riccati residual (if ``S`` is given) and the closed-loop spectrum.

    Parameters
    ----------
    sys : DescriptorSystem
    K : ndarray, (n_r, n_v)
    lam : float
    S : LowRankFactor, optional
        ``X ≈ S.Z S.Zᵀ``; gives ``‖R̂(X̂)‖₂ / ‖λ ĈᵀĈ‖₂``.
    compare : bool
        Also compute ``‖K − K_dense‖ / ‖K_dense‖``.
    """
    ss = sys.to_statespace()
    T = ss.basis
    A, B, C = np.array(ss.A), np.array(ss.B), np.array(ss.C)
    Khat = K @ T
    with threadpool_limits(1):
        E = np.linalg.eigvals(A - B @ Khat)
    residual = None
    if S is not None:
        ZT = T.T @ (sys.M @ S.Z)
        X = ZT @ ZT.T
        R = lam * C.T @ C + A.T @ X + X @ A - X @ B @ B.T @ X
        residual = float(np.linalg.norm(R, 2) / np.linalg.norm(lam * C.T @ C, 2))
    err = None
    if compare:
        Kd, _, _ = lqr_dense(sys, lam)
        err = float(np.linalg.norm(K - Kd) / np.linalg.norm(Kd))
    return Verification(residual, E, bool(np.all(E.real < 0)), err)
