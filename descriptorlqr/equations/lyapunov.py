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
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from ..errors import ConvergenceError, StabilityError
from ..linalg.lowrank import LowRankFactor, projected_norm
from ..spectrum import analysed_densely, axis_band, closed_loop_spectrum
from ..validation import as_dense, checked_arguments, feedback_matrix, flag, positive, positive_integer
from .certify import lyapunov_residual
from .iteration import StallGuard
from .options import ShiftOptions
from .run import FactorPolicy, FactorStore
from .shift_cycle import ShiftCycle
from .shifts import keep_away, normalize_shifts, penzl_shifts, projection_shifts

__all__ = ["ADIResult", "ADIShifts", "ADIStop", "lradi", "lyap"]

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
        The residual did not halve in ``STALL_STEPS`` steps (after a poor inexact Newton step,
        for instance).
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


@dataclass(frozen=True)
class ADIStop:
    """When an LR-ADI run stops: relative residual ``tol``, ``maxiter`` steps, or (``kchange_tol``) a settled ``K``.

    Example
    -------
    >>> ADIStop(1e-10, 500).kchange_tol is None
    True
    """

    tol: float
    maxiter: int
    kchange_tol: float | None = None


class ADIShifts(ShiftCycle):
    """LR-ADI's shifts, used cyclically; with ``renew`` each pass is followed by projection shifts of its blocks.

    Parameters
    ----------
    shifts : array_like
        Shifts in the open left half-plane (conjugate pairs adjacent after normalisation).
    renew : bool
        Projection shifts: after each pass, the Ritz values of the pencil on the span of that
        pass's factor columns (self-generating shifts).
    avoid : array_like
        Points where the matrix without the feedback is singular: renewed shifts keep away from them.

    Raises
    ------
    ValueError
        If ``shifts`` is empty or not in the open left half-plane.

    Example
    -------
    >>> ADIShifts([-1.0, -2.0]).shifts
    array([-1.+0.j, -2.+0.j])
    """

    def __init__(self, shifts, *, renew: bool = False, avoid=()):
        p = np.asarray(shifts, dtype=complex)
        if p.size == 0 or np.any(p.real >= 0):
            raise ValueError("ADI shifts must be non-empty and lie in the open left half-plane")
        super().__init__(p)
        self.renewing, self.avoid = renew, avoid

    def next_pass(self, sys, blocks: list, *, K, transpose: bool) -> None:
        """Start the next pass: the projection shifts of ``blocks`` (the last pass's columns) when renewing."""
        new = None
        if self.renewing and blocks:
            new = normalize_shifts(keep_away(projection_shifts(sys, np.hstack(blocks), K=K, transpose=transpose),
                                             self.avoid))
        self.renew(new)


def lradi(sys, W: np.ndarray, shifts: ADIShifts, stop: ADIStop, *, K: np.ndarray | None = None,
          transpose: bool = True, norm0: float | None = None, accumulate: np.ndarray | None = None,
          store: FactorStore | None = None) -> ADIResult:
    """Run G-LRCF-ADI until ``stop``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    W : ndarray, (n_v, w)
        Right-hand side factor, already projected (``W = Π W``).
    shifts : ADIShifts
        The shifts (used cyclically, renewed by projection if asked).
    stop : ADIStop
        Relative residual ``‖Wⱼ Wⱼᵀ‖ / norm0``, steps, and (with ``accumulate``) the change of ``K``.
    K : ndarray, optional
        Feedback in ``𝒜``.
    transpose : bool
        ``𝒜 = (A − BK)ᵀ`` (else ``A − BK``).
    norm0 : float, optional
        Reference norm (default ``‖W Wᵀ‖`` in projected coordinates).
    accumulate : ndarray, optional
        If given (``n_v x k`` matrix ``B``), accumulate ``Bᵀ Z Zᵀ M`` as ``result.K``.
    store : FactorStore, optional
        Where the factor's blocks go (default: all kept).  Without a kept factor ``result.Z`` is
        ``None``; ``result.recent`` always holds the last four blocks.

    Returns
    -------
    ADIResult
        The factor, the residual factor and the history of the run.

    Raises
    ------
    FactorOutgrewMemory
        When a kept factor outgrows its share of the memory
        (:class:`~descriptorlqr.equations.iteration.FactorMemoryGuard`).
    """
    t0 = time.perf_counter()
    store = FactorStore(sys, "ADI", FactorPolicy(keep=True)) if store is None else store
    Wj = np.array(W, dtype=float)
    MinvW = sys.operator.solve_plain_mass(Wj)  # updated by the recurrence: M⁻¹Wⱼ = M⁻¹Wⱼ₋₁ − 2p Vⱼ
    ones = np.ones(Wj.shape[1])
    r_initial = projected_norm(Wj, ones, MinvW)
    norm0 = max(r_initial if norm0 is None else norm0, np.finfo(float).tiny)
    r_initial /= norm0
    guard = StallGuard(STALL_STEPS, factor=0.5, reference=r_initial)  # the residual must halve every STALL_STEPS steps
    Kacc = None if accumulate is None else np.zeros((accumulate.shape[1], sys.n_v))
    res = ADIResult(Z=np.zeros((sys.n_v, 0)), W=Wj)
    pass_blocks, recent = [], deque(maxlen=4)
    steps = 0
    while steps < stop.maxiter:
        if shifts.pass_done:
            shifts.next_pass(sys, pass_blocks, K=K, transpose=transpose)
            pass_blocks = []
        V, p = shifts.solve(sys, Wj, transpose=transpose, K=K)
        if p.imag == 0:
            p = p.real
            Wj = Wj - 2.0 * p * sys.operator.apply_M(V.real)
            MinvW = MinvW - 2.0 * p * V.real
            blk = np.sqrt(-2.0 * p) * V.real
        else:
            gamma = 2.0 * np.sqrt(-p.real)
            delta = p.real / p.imag
            re = V.real + delta * V.imag
            Wj = Wj + gamma**2 * sys.operator.apply_M(re)
            MinvW = MinvW + gamma**2 * re
            blk = np.hstack([gamma * re, gamma * np.sqrt(delta**2 + 1.0) * V.imag])
        steps += shifts.advance(p)  # the conjugate shift of a pair is adjacent and needs no solve of its own
        store.add(blk, steps)
        pass_blocks.append(blk)
        recent.append(blk)
        res.shifts_used.append(complex(p))
        if Kacc is not None:
            dK = (accumulate.T @ blk) @ sys.operator.apply_M(blk).T
            Kacc = Kacc + dK
            res.kchange.append(float(np.linalg.norm(dK) / max(np.linalg.norm(Kacc), np.finfo(float).tiny)))
        r = projected_norm(Wj, ones, MinvW) / norm0
        res.residuals.append(float(r))
        if not np.isfinite(r) or r > DIVERGENCE_FACTOR * r_initial:
            res.diverged = True
            break
        if r <= stop.tol or (stop.kchange_tol is not None and Kacc is not None
                             and res.kchange[-1] <= stop.kchange_tol):
            res.converged = True
            break
        if guard.stalled(steps, r):
            res.stalled = True
            break
    factor = store.factor()
    res.recent = np.hstack(list(recent))[:, -4 * W.shape[1]:] if recent else res.Z
    res.Z = None if factor is None else (np.hstack(factor) if factor else res.Z)
    res.W, res.K, res.steps = Wj, Kacc, steps
    res.seconds = time.perf_counter() - t0
    return res


def _require_stable(sys, K) -> None:
    """Raise :class:`StabilityError` if ``A − BK`` has an eigenvalue found on or right of the imaginary axis."""
    spec = closed_loop_spectrum(sys, np.zeros((sys.ninputs, sys.n_v)) if K is None else K)
    lam = spec.eigenvalues
    bad = lam[lam.real >= -axis_band(lam)] if spec.method == "dense" else spec.unstable
    if bad.size:
        raise StabilityError(f"the Lyapunov equation needs a stable A - BK, but it has the eigenvalues "
                             f"{np.round(bad, 6)} on or right of the imaginary axis ({spec.method} search): pass "
                             "K = stabilize(sys), or a stabilising K of your own")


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
    shifts : {None, 'penzl', 'projection'} or array_like
        ADI shifts: Penzl shifts of the operator (``None``, the default, or ``'penzl'``), projection
        shifts renewed after each pass (``'projection'``), or given shifts in the open left
        half-plane (used cyclically).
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
        If ``tol`` or ``maxiter`` is out of range, ``shifts`` is neither a strategy nor shifts in
        the open left half-plane, ``W`` or ``K`` has complex or non-finite entries, or an
        argument is unknown.
    ControlDimension
        If ``W`` or ``K`` has the wrong shape.
    StabilityError
        If ``A − BK`` has an eigenvalue on or right of the imaginary axis (checked first for a
        system analysed densely, after a failed ADI for a larger one).
    ConvergenceError
        If the ADI or its certificate misses the tolerance (``raise_on_failure``).
    ValueError
        If no Penzl shifts can be chosen.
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
    stop = ADIStop(positive("tol", tol, below_one=True), positive_integer("maxiter", maxiter))
    K = None if K is None else feedback_matrix(sys, K, "K")
    transpose = flag("transpose", transpose)
    raise_on_failure = flag("raise_on_failure", raise_on_failure)
    options = ShiftOptions.of("newton-adi", "penzl" if shifts is None else shifts)
    if analysed_densely(sys):
        _require_stable(sys, K)
    Wp = sys.project_dual(W)
    p = options.values if options.strategy == "given" else penzl_shifts(sys, K=K, transpose=transpose)
    out = lradi(sys, Wp, ADIShifts(p, renew=options.strategy == "projection"), stop, K=K, transpose=transpose)
    S = LowRankFactor(out.Z)
    S.adi = out
    S.certificate = lyapunov_residual(sys, out.Z, W, K=K, transpose=transpose)
    cert = S.certificate
    if raise_on_failure and not (out.converged and cert.residual <= tol):
        _require_stable(sys, K)  # a large system is checked only now: the check costs a search
        raise ConvergenceError(
            f"LR-ADI did not reach tol={tol:.1e} in {out.steps} steps: iteration's residual "
            f"{out.residuals[-1]:.2e}, certified residual {cert.residual:.2e}", history=out, result=S)
    return S
