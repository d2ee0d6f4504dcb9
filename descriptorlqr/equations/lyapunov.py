"""Generalised low-rank Cholesky-factor ADI for projected Lyapunov equations (Algorithm 1).

Solves, on ``ker Gᵀ`` and without forming ``Π``,

    𝒜 X M + M X 𝒜ᵀ = −Π W Wᵀ Πᵀ,   𝒜 = (A − BK)ᵀ  (``transpose=True``, the Riccati case)
                                     𝒜 = A − BK     (``transpose=False``, the filter case)

for ``X ≈ Z Zᵀ``.  The residual-factor formulation (Benner, Kürschner, Saak 2013) keeps ``Z``
real for complex shift pairs with one complex saddle-point solve per pair, and gives the
Lyapunov residual ``W_j W_jᵀ`` in factored form, which stops the iteration.
"""

from __future__ import annotations

import logging
import numbers
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ControlArgument, ConvergenceError
from ..linalg.lowrank import LowRankFactor, projected_norm
from ..validation import as_dense, checked_arguments, feedback_matrix, positive
from .certify import lyapunov_residual
from .iteration import FactorMemoryGuard, StallGuard
from .radi import solve_moving_shift
from .shifts import keep_away, normalize_shifts, penzl_shifts, projection_shifts

__all__ = ["ADIResult", "lradi", "lyap"]

log = logging.getLogger(__name__)

#: An ADI run whose residual exceeds this multiple of its initial value is reported as diverged.
DIVERGENCE_FACTOR = 1e4
#: An ADI run whose residual has not halved for this many steps is reported as stalled.
STALL_STEPS = 150


@dataclass
class ADIResult:
    """Outcome of one LR-ADI run.

    Attributes
    ----------
    Z : ndarray
        Real factor with ``X ≈ Z Zᵀ``.
    W : ndarray
        Residual factor: Lyapunov residual ``= W Wᵀ``.
    residuals : list of float
        Relative residual norm after each step (``‖Wⱼ Wⱼᵀ‖ / ‖W₀ W₀ᵀ‖`` in projected coordinates).
    K : ndarray or None
        ``Bᵀ Z Zᵀ M`` accumulated during the iteration (when ``accumulate`` was given).
    steps : int
        Number of ADI steps (a complex pair counts two).
    converged : bool
    diverged : bool
        The residual grew beyond ``DIVERGENCE_FACTOR`` times its initial value (or overflowed):
        ``𝒜`` is not stable, e.g. ``A − BK`` for a non-stabilising ``K``.
    stalled : bool
        The residual did not halve in ``STALL_STEPS`` steps (on level 6, after an inexact
        Newton step, ADI ran its 600 steps without reaching 1e-3).
    shifts_used : list of complex
    seconds : float
    """

    Z: np.ndarray
    W: np.ndarray
    residuals: list = field(default_factory=list)
    K: np.ndarray | None = None
    steps: int = 0
    converged: bool = False
    shifts_used: list = field(default_factory=list)
    seconds: float = 0.0
    kchange: list = field(default_factory=list)
    diverged: bool = False
    stalled: bool = False
    recent: np.ndarray | None = None


def lradi(sys, W: np.ndarray, shifts: np.ndarray, *, K: np.ndarray | None = None, transpose: bool = True,
          tol: float = 1e-12, norm0: float | None = None, maxiter: int = 500, accumulate: np.ndarray | None = None,
          ktol: float | None = None, renew_shifts: bool = False, keep_factor: bool = True, avoid=(),
          sketch=None) -> ADIResult:
    """Run G-LRCF-ADI with cyclic ``shifts``.

    Parameters
    ----------
    sys : DescriptorSystem
    W : ndarray, (n_v, w)
        Right-hand side factor, already projected (``W = Π W``).
    shifts : array_like of complex
        Shifts in the open left half-plane, conjugate pairs adjacent; used cyclically.
    K : ndarray, optional
        Feedback in ``𝒜``.
    tol : float
        Stop when ``‖Wⱼ Wⱼᵀ‖ ≤ tol * norm0``.
    norm0 : float, optional
        Reference norm (default ``‖W Wᵀ‖`` in projected coordinates).
    accumulate : ndarray, optional
        If given (``n_v x k`` matrix ``B``), accumulate ``Bᵀ Z Zᵀ M`` as ``result.K``.
    ktol : float, optional
        Also stop when the relative change of the accumulated ``K`` is below ``ktol`` (paper's
        criterion in Algorithm 2).
    renew_shifts : bool
        Projection shifts: after each pass through ``shifts``, replace them by the Ritz values
        of the pencil on the span of the factor columns of that pass (self-generating shifts).
    keep_factor : bool
        Keep ``Z`` (else ``result.Z`` is ``None``; ``result.recent`` always holds the last
        four blocks).  Newton–Kleinman needs only the accumulated ``K``.
    sketch : ResidualSketch, optional
        Gets every block of the factor (:class:`~descriptorlqr.equations.certify.ResidualSketch`).
    avoid : array_like
        Points where the matrix without ``K`` is singular; renewed shifts keep away from them,
        and a shift whose feedback solve fails (:class:`~descriptorlqr.errors.ShiftError`) is
        moved left (see :func:`~descriptorlqr.equations.radi.radi`).

    Raises
    ------
    ConvergenceError
        With ``keep_factor``, when the factor outgrows
        :data:`~descriptorlqr.equations.iteration.FACTOR_MEMORY_SHARE` of the memory available
        at the start (:class:`~descriptorlqr.equations.iteration.FactorMemoryGuard`).
    """
    t0 = time.perf_counter()
    shifts = np.asarray(shifts, dtype=complex)
    if shifts.size == 0 or np.any(shifts.real >= 0):
        raise ValueError("ADI shifts must be non-empty and lie in the open left half-plane")
    shifts = normalize_shifts(shifts)
    mass_solve = sys.operator.solve_plain_mass
    Wj = np.array(W, dtype=float)
    MinvW = mass_solve(Wj)  # updated by the recurrence: M⁻¹Wⱼ = M⁻¹Wⱼ₋₁ − 2p Vⱼ
    ones = np.ones(Wj.shape[1])
    r_initial = projected_norm(Wj, ones, MinvW)
    norm0 = max(r_initial if norm0 is None else norm0, np.finfo(float).tiny)
    r_initial /= norm0
    guard = StallGuard(STALL_STEPS, factor=0.5, reference=r_initial)  # the residual must halve every STALL_STEPS steps
    blocks = []
    memory = FactorMemoryGuard("ADI", keep=keep_factor)
    Kacc = None if accumulate is None else np.zeros((accumulate.shape[1], sys.n_v))
    res = ADIResult(Z=np.zeros((sys.n_v, 0)), W=Wj)
    i = 0
    steps = 0
    converged = False
    cycle_start = 0
    while steps < maxiter:
        if renew_shifts and i >= shifts.size:
            new = normalize_shifts(keep_away(projection_shifts(sys, np.hstack(blocks[cycle_start:]), K=K,
                                                               transpose=transpose), avoid))
            if new.size:
                shifts = new
            if not keep_factor:
                blocks.clear()
            i, cycle_start = 0, len(blocks)
        p = shifts[i % shifts.size]
        V, shifts = solve_moving_shift(sys, shifts, i % shifts.size, Wj, transpose=transpose, K=K)
        p = shifts[i % shifts.size]
        if p.imag == 0:
            p = p.real
            Wj = Wj - 2.0 * p * sys.operator.apply_M(V.real)
            MinvW = MinvW - 2.0 * p * V.real
            blk = np.sqrt(-2.0 * p) * V.real
            steps += 1
            i += 1
        else:
            gamma = 2.0 * np.sqrt(-p.real)
            delta = p.real / p.imag
            re = V.real + delta * V.imag
            Wj = Wj + gamma**2 * sys.operator.apply_M(re)
            MinvW = MinvW + gamma**2 * re
            blk = np.hstack([gamma * re, gamma * np.sqrt(delta**2 + 1.0) * V.imag])
            steps += 2
            i += 2  # the conjugate shift is adjacent and needs no solve of its own
        blocks.append(blk)
        if keep_factor:
            memory.add(blk, steps)
        if sketch is not None:
            sketch.add(blk)
        if not keep_factor and not renew_shifts and len(blocks) > 4:
            del blocks[0]
        res.shifts_used.append(complex(p))
        if Kacc is not None:
            dK = (accumulate.T @ blk) @ sys.operator.apply_M(blk).T
            Kacc = Kacc + dK
            rel_k = np.linalg.norm(dK) / max(np.linalg.norm(Kacc), np.finfo(float).tiny)
            res.kchange.append(float(rel_k))
        r = projected_norm(Wj, ones, MinvW) / norm0
        res.residuals.append(float(r))
        if not np.isfinite(r) or r > DIVERGENCE_FACTOR * r_initial:
            res.diverged = True
            break
        if r <= tol or (ktol is not None and Kacc is not None and res.kchange[-1] <= ktol):
            converged = True
            break
        if guard.stalled(steps, r):
            res.stalled = True
            break
    res.recent = np.hstack(blocks[-4:])[:, -4 * W.shape[1]:] if blocks else res.Z
    res.Z = (np.hstack(blocks) if blocks else res.Z) if keep_factor else None
    res.W = Wj
    res.K = Kacc
    res.steps = steps
    res.converged = converged
    res.seconds = time.perf_counter() - t0
    return res


@checked_arguments
def lyap(sys, W: np.ndarray, *, transpose: bool = True, K: np.ndarray | None = None, shifts=None,
         tol: float = 1e-12, maxiter: int = 500, raise_on_failure: bool = True) -> LowRankFactor:
    """Low-rank solution of the projected Lyapunov equation ``𝒜 X M + M X 𝒜ᵀ = −Π W Wᵀ Πᵀ``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    W : ndarray, (n_v, w)
        Right-hand side factor (projected here).
    transpose : bool
        ``True``: ``𝒜 = (A − BK)ᵀ`` (observability type, as in Newton–Kleinman);
        ``False``: ``𝒜 = A − BK`` (controllability type).
    K : ndarray, optional
        Feedback; ``A − BK`` must be stable on ``ker Gᵀ``.
    shifts : array_like or None
        ADI shifts; default Penzl shifts of the operator.
    tol : float
        Relative residual tolerance in (0, 1), met by the certified residual.
    maxiter : int
        ADI steps at most.
    raise_on_failure : bool
        Raise :class:`~descriptorlqr.ConvergenceError` when the tolerance is missed (else return
        the factor; ``S.adi.converged`` and ``S.certificate`` tell).

    Returns
    -------
    LowRankFactor
        ``S`` with ``S.Z`` real; ``S.adi`` holds the :class:`ADIResult` and ``S.certificate``
        the :class:`~descriptorlqr.equations.certify.Certificate` (residual recomputed from ``Z``).

    Raises
    ------
    ControlArgument
        If ``tol`` or ``maxiter`` is out of range, ``W`` or ``K`` has complex or non-finite
        entries, or an argument is unknown.
    ControlDimension
        If ``W`` or ``K`` has the wrong shape.
    ConvergenceError
        If the ADI or its certificate misses the tolerance (``raise_on_failure``).
    ValueError
        If given ``shifts`` are empty or not in the open left half-plane, or no Penzl shifts
        can be chosen.
    SolverError
        If a shifted saddle-point matrix cannot be factorised.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, seed=0)
    >>> S = lyap(sys, sys.C.T)
    >>> S.certificate.residual < 1e-12
    True
    """
    W = as_dense("W", W, sys.n_v, rows=True)
    tol = positive("tol", tol, below_one=True)
    K = None if K is None else feedback_matrix(sys, K, "K")
    if isinstance(maxiter, bool) or not isinstance(maxiter, numbers.Integral) or maxiter < 1:
        raise ControlArgument(f"maxiter must be an integer >= 1, got {maxiter!r}")
    Wp = sys.project_dual(W)
    if shifts is None:
        shifts = penzl_shifts(sys, K=K, transpose=transpose)
    out = lradi(sys, Wp, shifts, K=K, transpose=transpose, tol=tol, maxiter=maxiter)
    S = LowRankFactor(out.Z)
    S.adi = out
    S.certificate = lyapunov_residual(sys, out.Z, W, K=K, transpose=transpose)
    cert = S.certificate
    if raise_on_failure and not (out.converged and cert.residual <= tol):
        raise ConvergenceError(
            f"LR-ADI did not reach tol={tol:.1e} in {out.steps} steps: iteration's residual "
            f"{out.residuals[-1]:.2e}, certified residual {cert.residual:.2e}", history=out, result=S)
    return S
