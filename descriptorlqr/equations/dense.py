"""Dense cross-checks on the projected coarse model through python-control.

The projected model uses an M-orthonormal basis ``T`` of ``ker Gᵀ`` (``z = T x̂``):
``Â = TᵀAT``, ``B̂ = TᵀB``, ``Ĉ = CT``.  A feedback on ``x̂`` lifts to ``K = K̂ TᵀM`` on the
velocity; a low-rank ``X ≈ ZZᵀ`` maps to ``X̂ = TᵀM Z ZᵀM T``.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ..errors import ControlArgument, ConvergenceError
from ..linalg.threads import every_library_single_thread
from ..progress import residual_digits
from ..spectrum import unstable_subspace
from ..validation import checked_arguments, positive
from .bernoulli import check_reachable_subspace, feedback_from_subspace
from .options import DenseOptions, RunOptions
from .results import LQRResult
from .run import RiccatiRun

__all__ = ["lqr_dense", "lyap_dense", "verify", "Verification", "dense_riccati"]

log = logging.getLogger(__name__)


def _slycot_method() -> str | None:
    try:
        import slycot  # noqa: F401
    except ImportError:
        return None
    return "slycot"


def _care_solver(solver: str | None) -> str | None:
    """python-control's ``method`` for ``control.care``: the one asked for, else slycot when installed."""
    if solver is None:
        return _slycot_method()
    if solver == "slycot" and _slycot_method() is None:
        raise ControlArgument("method='slycot' needs slycot, which is not installed (method='scipy' needs nothing)")
    return solver


@checked_arguments
def lqr_dense(sys, lam: float = 1.0):
    """Dense LQR of the projected model: ``K`` (``n_r x n_v``), ``X̂`` and closed-loop eigenvalues.

    Uses ``control.lqr`` (slycot when present) with ``Q = λ ĈᵀĈ`` symmetrised, ``R = I``,
    with BLAS pinned to one thread.  It is the uncertified reference that :func:`verify` compares
    with; ``lqr(method='dense')`` is the certified dense method.

    Parameters
    ----------
    sys : DescriptorSystem
        A small system (at most 3000 states).
    lam : float
        Output weight ``λ``.

    Returns
    -------
    K : ndarray, (n_r, n_v)
        The feedback on the velocity, ``K̂ TᵀM``.
    X : ndarray, (n_v − n_p, n_v − n_p)
        Stabilising solution of the projected dense CARE.
    E : ndarray
        Closed-loop eigenvalues of the projected model.

    Raises
    ------
    ControlArgument
        If an argument is unknown.
    ControlDimension
        If the system has more than 3000 states.
    ArithmeticError
        slycot's ``SlycotArithmeticError`` (unwrapped), if the Schur method finds no
        stabilising solution, e.g. for a system that is not stabilisable.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> K, X, E = lqr_dense(random_ode(20, unstable=[0.5], seed=0), lam=1.0)
    >>> K.shape, X.shape, bool(E.real.max() < 0)
    ((2, 20), (20, 20), True)
    """
    import control

    ss = sys.to_statespace()
    T = ss.basis
    A, B, C = np.array(ss.A), np.array(ss.B), np.array(ss.C)
    Q = lam * (C.T @ C)
    Q = 0.5 * (Q + Q.T)
    with every_library_single_thread():
        Khat, X, _ = control.lqr(A.copy(), B.copy(), Q, np.eye(B.shape[1]), method=_slycot_method())
    Khat = np.asarray(Khat)
    # python-control's eigenvalues come back in single precision (complex64) with slycot
    E = np.linalg.eigvals(A - B @ Khat)
    return Khat @ sys.operator.apply_M(T).T, np.asarray(X), E


def lyap_dense(sys, W: np.ndarray, transpose: bool = True) -> np.ndarray:
    """Dense ``X̂`` of the projected Lyapunov equation (``transpose`` as in :func:`~descriptorlqr.lyap`)."""
    import control

    ss = sys.to_statespace()
    T = ss.basis
    Wh = T.T @ np.asarray(W)
    A = np.array(ss.A)
    with every_library_single_thread():
        X = control.lyap((A.T if transpose else A).copy(), Wh @ Wh.T)
    return 0.5 * (X + X.T)


@dataclass
class Verification:
    """Dense recomputation of a feedback's quality."""

    residual: float | None
    closed_loop: np.ndarray
    stable: bool
    rel_error_vs_dense: float | None


@checked_arguments
def verify(sys, K: np.ndarray, lam: float | None = None, S=None, compare: bool = True) -> Verification:
    """Recompute the relative Riccati residual (if ``S`` is given) and the closed-loop spectrum.

    Parameters
    ----------
    sys : DescriptorSystem
        A small system (at most 3000 states).
    K : ndarray, (n_r, n_v)
        The feedback to check.
    lam : float, optional
        Output weight ``λ`` of the Riccati equation (default 1), for the residual and the dense
        ``K``: refused when neither ``S`` nor ``compare`` asks for them.
    S : LowRankFactor, optional
        ``X ≈ S.Z S.Zᵀ``; gives ``‖R̂(X̂)‖₂ / ‖λ ĈᵀĈ‖₂``.
    compare : bool
        Also compute ``‖K − K_dense‖ / ‖K_dense‖``.

    Returns
    -------
    Verification
        ``residual`` (``None`` without ``S``), ``closed_loop`` (all eigenvalues of the projected
        ``Â − B̂K̂``), ``stable`` and ``rel_error_vs_dense`` (``None`` without ``compare``).

    Raises
    ------
    ControlArgument
        If an argument is unknown, or ``lam`` is given without ``S`` or ``compare``.
    ControlDimension
        If the system has more than 3000 states.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.5], seed=0)
    >>> K, S, E = sys.lqr(lam=1.0)
    >>> v = verify(sys, K, lam=1.0, S=S)
    >>> v.stable, v.residual < 1e-10, v.rel_error_vs_dense < 1e-8
    (True, True, True)
    """
    if lam is not None and S is None and not compare:
        raise ControlArgument("lam is used with S or compare (the residual and the dense K): give one of them or "
                              "leave lam out")
    lam = 1.0 if lam is None else positive("lam", lam)
    ss = sys.to_statespace()
    T = ss.basis
    A, B, C = np.array(ss.A), np.array(ss.B), np.array(ss.C)
    Khat = K @ T
    with every_library_single_thread():
        E = np.linalg.eigvals(A - B @ Khat)
    residual = None
    if S is not None:
        ZT = T.T @ sys.operator.apply_M(S.Z)
        X = ZT @ ZT.T
        R = lam * C.T @ C + A.T @ X + X @ A - X @ B @ B.T @ X
        residual = float(np.linalg.norm(R, 2) / np.linalg.norm(lam * C.T @ C, 2))
    err = None
    if compare:
        Kd, _, _ = lqr_dense(sys, lam)
        err = float(np.linalg.norm(K - Kd) / np.linalg.norm(Kd))
    return Verification(residual, E, bool(np.all(E.real < 0)), err)


#: Newton–Kleinman steps at most that refine the Schur-method solution of the dense CARE (each
#: one dense Lyapunov solve): ``control.care`` alone can miss ``tol``, and two or three steps
#: recover the digits (``docs/benchmarks.md``, "Dense CARE against RADI").
DENSE_REFINEMENT_STEPS = 4


def dense_riccati(sys, lam: float, run_options: RunOptions, options: DenseOptions | None = None) -> LQRResult:
    """LQR of the projected dense model, certified like the large-scale methods.

    ``control.care`` (the Schur method of slycot) gives the stabilising ``X̂`` of
    ``ÂᵀX̂ + X̂Â − X̂B̂B̂ᵀX̂ + λĈᵀĈ = 0``, refined by Newton–Kleinman steps (at most
    :data:`DENSE_REFINEMENT_STEPS`, while the residual falls); then ``K = B̂ᵀX̂ TᵀM`` and the
    velocity factor ``Z = T U diag(√w)`` from ``X̂ = U diag(w) Uᵀ`` (negative rounding-level
    eigenvalues dropped).  ``method='dense'`` of :func:`~descriptorlqr.lqr`; ``method='auto'``
    takes it for small systems.  An unstable mode that ``B`` cannot reach raises
    :class:`~descriptorlqr.errors.StabilityError` first (the PBH test on the dense eigenvectors).
    With ``factor=False`` the small factor is still certified, and ``S`` is ``None``.
    ``options.solver`` chooses python-control's CARE solver (``lqr(method='scipy')``).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> res = dense_riccati(random_ode(20, unstable=[0.5], seed=0), 1.0, RunOptions())
    >>> res.history.method, res.history.converged
    ('dense', True)
    """
    with RiccatiRun(sys, lam, "dense", run_options, title="dense CARE", logger=log) as run:
        hist = run.history
        hist.K0_source = "none"
        with run.phase("dense", record="dense"):
            unstable = unstable_subspace(sys)
            lam_u, W = unstable.eigenvalues, unstable.W
            if lam_u.size:
                op = sys.operator
                check_reachable_subspace(sys, lam_u, W, W.T @ op.apply_A(unstable.H), W.T @ sys.B)
            p = sys.projected()

            def stabilising() -> np.ndarray:  # K̂0 of the projected model
                return feedback_from_subspace(sys, unstable, shift=True).K0 @ p.T

            solver = _care_solver(None if options is None else options.solver)
            X, best = _refined_care(p.A, p.B, lam * (p.C.T @ p.C), stabilising, solver)
            w, U = np.linalg.eigh(X)
            keep = w > 0
            Z = p.T @ (U[:, keep] * np.sqrt(w[keep]))
            K = (p.B.T @ X) @ sys.operator.apply_M(p.T).T
        hist.open_loop_unstable, hist.converged = lam_u, True
        hist.steps.append({"residual": best, "kchange": float("nan"), "adi_steps": 0, "adi_residual": float("nan"),
                           "adi_converged": True, "rank": Z.shape[1], "seconds": hist.timings["dense"], "shifts": 0})
        run.progress.update(residual_digits(best))
        run.progress.line(f"dense CARE: {sys.nstates} states, rel. residual {best:.3e}, rank {Z.shape[1]}, "
                          f"{hist.timings['dense']:.2f} s")
        res = run.finish(K, Z, direct_k=True)
    return res if run.factor.keep else LQRResult(res.K, None, res.E, res.history)


#: Newton–Kleinman steps at most of the dense fallback from a stabilising ``K0``, where the Schur
#: method fails or returns a non-stabilising ``X`` (Hamiltonian eigenvalues next to the imaginary
#: axis, an input of size 1e-9): from ``K0`` the steps stabilise and converge quadratically.
DENSE_NEWTON_STEPS = 60


def _kleinman(A: np.ndarray, B: np.ndarray, Q: np.ndarray, K: np.ndarray) -> np.ndarray:
    """``X`` of the Kleinman step from ``K``: ``(A − BK)ᵀX + X(A − BK) + Q + KᵀK = 0``."""
    X = sla.solve_continuous_lyapunov((A - B @ K).T, -(Q + K.T @ K))
    return 0.5 * (X + X.T)


def _stabilising(A: np.ndarray, B: np.ndarray, X: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(X)) and np.linalg.eigvals(A - B @ (B.T @ X)).real.max() < 0)


def _refined_care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, stabilising,
                  solver: str | None) -> tuple[np.ndarray, float]:
    """The stabilising ``X`` of ``AᵀX + XA − XBBᵀX + Q = 0`` (``R = I``) and its relative residual.

    ``control.care`` (python-control's ``method=solver``), then Newton–Kleinman steps while the residual falls.
    Where the Schur method fails or its ``X`` does not stabilise, Newton–Kleinman from the
    stabilising feedback ``stabilising()`` (at most :data:`DENSE_NEWTON_STEPS`, while the residual
    falls, after the first few, which may rise).
    """
    import control

    Q = 0.5 * (Q + Q.T)

    def residual(X):
        R = Q + A.T @ X + X @ A - X @ B @ B.T @ X
        return float(np.linalg.norm(R, 2) / max(np.linalg.norm(Q, 2), np.finfo(float).tiny))

    try:
        X, _, _ = control.care(A.copy(), B.copy(), Q, np.eye(B.shape[1]), method=solver)
        X = 0.5 * (np.asarray(X) + np.asarray(X).T)
        failure = None if _stabilising(A, B, X) else "its X does not stabilise"
    except (ValueError, ArithmeticError, control.ControlArgument) as exc:
        failure = " ".join(str(exc).split())
    steps = DENSE_REFINEMENT_STEPS
    if failure is not None:
        log.info("the Schur method failed on the projected model (%s): Newton-Kleinman from a stabilising K0", failure)
        X, steps = _kleinman(A, B, Q, stabilising()), DENSE_NEWTON_STEPS
    best = residual(X)
    for step in range(steps):
        Xn = _kleinman(A, B, Q, B.T @ X)
        r = residual(Xn)
        if not r < best and (failure is None or step >= DENSE_REFINEMENT_STEPS):
            break
        X, best = Xn, r
    if not _stabilising(A, B, X):
        raise ConvergenceError(f"the dense CARE solver failed on the projected model: {failure or 'no stabilising X'}")
    return X, best
