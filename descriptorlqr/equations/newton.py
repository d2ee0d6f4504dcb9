"""Newton–Kleinman–ADI (Algorithm 2) for the projected GARE, exact or inexact (forcing, line search).

The GARE (2.10) in the velocity coordinates reads, on ``ker Gᵀ``,

    λ CᵀC + Aᵀ X M + M X A − M X B Bᵀ X M = 0,    K = Bᵀ X M,   u = −K z.

Each Newton step solves the Lyapunov equation (2.11) with right-hand side factor
``Wᵀ = [√λ Cᵀ, Kᵀ]`` by LR-ADI on the saddle-point layer and accumulates the new ``K``
directly.  The Riccati residual of the new iterate is exactly
``R(X_m) = L_m − ΔKᵀΔK`` (``L_m`` the ADI residual ``W_res W_resᵀ``, ``ΔK = K_m − K_{m−1}``),
so its norm costs one small eigenvalue problem per step.  The driver ends in
:func:`~descriptorlqr.equations.certify.finish_lqr`, which recomputes the residual from the
returned factor and checks the closed loop; :func:`descriptorlqr.lqr` is the entry point.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..choices import FORCING_RULES
from ..errors import ConvergenceError
from ..linalg.lowrank import projected_norm
from ..progress import residual_digits
from .certify import ITERATION_MARGIN, ResidualSketch
from .iteration import FactorOutgrewMemory, StallGuard, remaining_steps
from .line_search import SymmetricFactor
from .line_search import line_search as line_search_step
from .lyapunov import ADIResult, ADIShifts, ADIStop, lradi
from .options import NewtonOptions, RunOptions, ShiftOptions
from .results import LQRResult
from .run import FactorPolicy, FactorStore, RiccatiRun, singular_shifts
from .shifts import keep_away, normalize_shifts, projection_shifts

__all__ = ["newton_adi", "NewtonKleinman", "NewtonPolicy", "Iterate", "FORCING"]

log = logging.getLogger(__name__)

#: An exact Newton step solves its Lyapunov equation to this fraction of ``tol``: the Riccati
#: residual of the step is the ADI residual plus ``ΔKᵀΔK``, so the ADI part must be well below it.
EXACT_ADI_FRACTION = 0.1
#: Inexact Newton forcing rules: ADI tolerance ``η_m ‖R(X_m)‖`` for Newton step ``m`` (1-based).
FORCING = {
    "linear": lambda m, res: 0.1,
    "superlinear": lambda m, res: min(0.1, 1.0 / (m**3 + 1)),
    "quadratic": lambda m, res: min(0.1, res),
}
assert tuple(FORCING) == FORCING_RULES, "the forcing rules and the names the options accept must agree"
#: Sufficient-decrease constant of the line search: ``‖R_new‖ ≤ (1 − α ξ) ‖R_old‖``.
ARMIJO = 1e-4
#: Shorter line-search steps count as failed (a stalled ADI gives ξ ≈ 0).
MIN_STEP = 1e-3
#: Line-searched Newton steps stagnate when the residual has not fallen below this fraction of
#: its reference value for this many steps; the run then continues with classical Kleinman steps.
NEWTON_STALL_FACTOR, NEWTON_STALL_STEPS = 0.5, 3


@dataclass(frozen=True)
class NewtonPolicy:
    """How Newton steps are taken: the forcing rule of the inexact ADI (``None``: exact) and the line search.

    The policy only ever gets more careful: :meth:`after_backtrack` goes from inexact to exact
    line-searched steps (Benner, Byers 1998) and from those to classical Kleinman steps (exact,
    full), which stabilise from a stabilising iterate.

    Example
    -------
    >>> p = NewtonPolicy(FORCING["quadratic"], line_search=True)
    >>> p.after_backtrack().inexact, p.after_backtrack().line_search, p.after_backtrack().after_backtrack()
    (False, True, NewtonPolicy(forcing=None, line_search=False))
    """

    forcing: Callable[[int, float], float] | None
    line_search: bool

    @property
    def inexact(self) -> bool:
        return self.forcing is not None

    def after_backtrack(self) -> NewtonPolicy:
        """The policy after a return to the last safe iterate."""
        return NewtonPolicy(None, self.line_search and self.inexact)


CLASSICAL = NewtonPolicy(None, line_search=False)


@dataclass(frozen=True)
class Iterate:
    """A Newton iterate: ``K``, its factored Riccati residual (``None`` if unknown) and the relative norm of it."""

    K: np.ndarray
    residual: SymmetricFactor | None
    res: float


@dataclass
class _Attempt:
    """One ADI solve of a Newton step and what the step would give."""

    adi: ADIResult
    step_tol: float
    sketch: ResidualSketch | None
    step_length: float = float("nan")
    candidate: SymmetricFactor | None = None  # residual after the (line-searched) step
    res: float = float("inf")
    dK: np.ndarray | None = None
    full_step: SymmetricFactor | None = None  # residual of the ADI solution itself (ξ = 1)
    full_res: float = float("inf")  # its relative norm: the residual of the factor a run returns
    acceptable: bool = False


class NewtonKleinman:
    """The state of one Newton–Kleinman–ADI run and its transitions.

    State: the current :class:`Iterate`, the last *safe* one (reached by an exact full step, or
    ``K0``), whether the current one is safe, the :class:`NewtonPolicy`, and the stall guard of the
    line-searched steps.  One :meth:`step` is:

    1. solve the Lyapunov equation of the step with the policy's ADI tolerance;
    2. an inexact step that fails (stalled ADI, step length below :data:`MIN_STEP`, or no
       sufficient decrease) is solved again exactly;
    3. a step that still fails from an unsafe iterate sends the run back to the safe iterate with
       a more careful policy (:meth:`NewtonPolicy.after_backtrack`); from a safe iterate it is taken
       (a classical Kleinman step needs no decrease);
    4. line-searched steps that stagnate send the run back to the safe iterate for classical steps.
    """

    def __init__(self, run: RiccatiRun, options: NewtonOptions, K: np.ndarray, shifts: np.ndarray, mode: str):
        self.run, self.options, self.shifts, self.mode = run, options, shifts, mode
        self.sys, self.lam, self.hist, self.report = run.sys, run.lam, run.history, run.progress
        self.tol = run.options.tol
        forcing = FORCING[options.adi_tol] if options.inexact else None
        fixed = options.adi_tol if not isinstance(options.adi_tol, str) else EXACT_ADI_FRACTION * self.tol
        self.exact_tol = EXACT_ADI_FRACTION * self.tol if options.inexact else fixed
        line_search = forcing is not None if options.line_search is None else options.line_search
        self.policy = NewtonPolicy(forcing, line_search)
        self.Cp = run.Cp
        mass_solve = self.sys.operator.solve_plain_mass
        self.normC = projected_norm(self.Cp, np.ones(self.Cp.shape[1]), mass_solve(self.Cp))
        known = self.hist.K0_source in ("zero", "bernoulli")  # R(X0) = λCᵀC
        residual = SymmetricFactor(self.Cp, np.ones(self.Cp.shape[1]), mass_solve(self.Cp)) if known else None
        self.current = Iterate(K, residual, self.hist.steps[-1]["residual"] if self.hist.steps else 1.0)
        self.safe, self.at_safe, self.backtracked = self.current, True, False
        self.guard = StallGuard(NEWTON_STALL_STEPS, NEWTON_STALL_FACTOR, np.inf, len(self.hist.steps))
        self.Z = np.zeros((self.sys.n_v, 0))
        self.sketch = None  # residual sketch of the last accepted step (factor=False)
        self.full_step = None  # factored residual of the last accepted ADI solution
        self.converged = False

    def resume(self, state: dict) -> None:
        """Continue from a checkpoint's iterate and safe iterate."""
        self.safe = Iterate(state["K_safe"], None, float(state["res_safe"]))
        residual = SymmetricFactor(state["R_U"], state["R_d"], state["R_MinvU"])
        self.current = Iterate(state["K"], residual, self.current.res)
        self.at_safe = bool(np.array_equal(self.current.K, self.safe.K))

    def step_tolerance(self, m: int) -> float:
        """ADI tolerance of Newton step ``m``: exact, or the forcing rule (never below the exact one)."""
        if not self.policy.inexact or self.current.residual is None:  # a user K0: exact first step
            return self.exact_tol
        return max(EXACT_ADI_FRACTION * self.tol, self.policy.forcing(m, self.current.res) * self.current.res)

    def step(self, m: int) -> bool:
        """Newton step ``m``; false when the run must stop (converged, diverged or not finite)."""
        ts = time.perf_counter()
        W = np.hstack([self.Cp, self.current.K.T])
        attempt = self._solve(W, self.step_tolerance(m))
        failed_adi = attempt.adi.stalled or attempt.adi.diverged
        retried = not attempt.acceptable and attempt.step_tol > self.exact_tol and (self.at_safe or not failed_adi)
        if retried:
            why = "its ADI stalled" if attempt.adi.stalled else "it did not decrease the residual"
            length = "diverged" if attempt.adi.diverged else f"step length {attempt.step_length:.2e}"
            self.report.line(f"Newton {m:2d}: inexact step (ADI tol {attempt.step_tol:.1e}) failed ({why}, {length}); "
                             f"recomputing with ADI tol {self.exact_tol:.1e}")
            attempt = self._solve(W, self.exact_tol)
        if not attempt.acceptable and not self.at_safe:
            self.report.line(f"Newton {m:2d}: no acceptable step from this iterate; back to the last safe iterate "
                             "for exact Newton steps (on large levels method='radi' avoids this)")
            self._back_to_safe(self.policy.after_backtrack(), m)
            return True
        if attempt.adi.diverged:
            self._record(m, attempt, ts, kchange=float("nan"), fallback=False, rank=0, diverged=True)
            self.report.line(f"Newton {m:2d}: ADI diverged, the current K does not stabilise A - BK")
            return False
        return self._accept(m, attempt, W.shape[1], ts, fallback=retried or self.backtracked)

    def _solve(self, W, step_tol: float) -> _Attempt:
        sys, cur = self.sys, self.current
        store = FactorStore(sys, "ADI", FactorPolicy(keep=self.run.factor.keep))
        shifts = ADIShifts(self.shifts, renew=self.mode == "projection", avoid=singular_shifts(self.hist))
        stop = ADIStop(step_tol, self.options.adi_maxiter, self.options.adi_kchange_tol)
        adi = lradi(sys, W, shifts, stop, K=cur.K, norm0=self.normC, accumulate=sys.B, store=store)
        attempt = _Attempt(adi, step_tol, store.sketch)
        if adi.diverged:
            return attempt
        mass_solve = sys.operator.solve_plain_mass
        dK = adi.K - cur.K
        lyap_res = SymmetricFactor(adi.W, np.ones(adi.W.shape[1]), mass_solve(adi.W))
        dK_sq = SymmetricFactor(dK.T, np.ones(dK.shape[0]), mass_solve(dK.T))
        full = SymmetricFactor.combine([(1.0, lyap_res), (-1.0, dK_sq)]).compressed()
        xi, candidate, full_res = 1.0, full, full.norm() / self.normC
        if self.policy.line_search and cur.residual is not None and full_res >= self.tol:
            xi, _, _ = line_search_step(cur.residual, lyap_res, dK_sq)
            if xi != 1.0:
                candidate = SymmetricFactor.combine([(1.0 - xi, cur.residual), (xi, lyap_res),
                                                     (-xi**2, dK_sq)]).compressed()
        attempt.step_length, attempt.candidate, attempt.dK, attempt.full_step = xi, candidate, dK, full
        attempt.full_res = full_res
        attempt.res = full_res if candidate is full else candidate.norm() / self.normC
        # sufficient decrease, or a residual that meets the tolerance anyway (from an iterate
        # already below it, the step only makes the returned factor consistent with K)
        attempt.acceptable = not adi.stalled and xi >= MIN_STEP and (
            cur.residual is None or attempt.res <= max((1.0 - ARMIJO * xi) * cur.res, ITERATION_MARGIN * self.tol))
        return attempt

    def _accept(self, m: int, attempt: _Attempt, width: int, ts: float, fallback: bool) -> bool:
        adi, xi, cur = attempt.adi, attempt.step_length, self.current
        exact = attempt.step_tol <= self.exact_tol
        K = cur.K + xi * attempt.dK
        kchange = float(xi * np.linalg.norm(attempt.dK) / max(np.linalg.norm(K), np.finfo(float).tiny))
        self.current = Iterate(K, attempt.candidate, attempt.res)
        self.Z, self.sketch, self.full_step = adi.Z, attempt.sketch, attempt.full_step
        self.at_safe = xi == 1.0 and exact  # a classical Kleinman step from a stabilising K stabilises
        if self.at_safe:
            self.safe = self.current
        step = self._record(m, attempt, ts, kchange=kchange, fallback=fallback, rank=adi.steps * width)
        cap = "" if adi.converged else " (ADI not converged)"
        eta = remaining_steps(self.hist.residuals, self.tol, step["seconds"])
        self.report.line(f"Newton {m:2d}: rel. residual {attempt.res:.3e}  rel. K change {kchange:.3e}  "
                         f"ADI steps {adi.steps:4d}{cap}  step {xi:.3f}  rank {step['rank']:5d}  "
                         f"{step['seconds']:.2f} s  (elapsed {time.perf_counter() - self.started:.1f} s{eta})")
        self.report.update(residual_digits(attempt.res), step=m, residual=f"{attempt.res:.1e}")
        self._save()
        if not np.isfinite(attempt.res):
            return False
        kchange_tol = self.options.kchange_tol
        # the run returns the ADI solution X̃ (ξ = 1), so its residual decides; a line-searched
        # iterate below tol whose X̃ is not takes one more step, whose X̃ then is
        if attempt.full_res < ITERATION_MARGIN * self.tol or (kchange_tol is not None and kchange < kchange_tol):
            self.converged = True
            return False
        if self.policy.line_search and self.guard.stalled(m, attempt.res):
            # damped steps that crawl (as after an unstable eigenvalue far out): classical Kleinman
            # steps from the last safe iterate converge, monotonically after the first
            self.report.line(f"Newton {m:2d}: the line-searched steps stagnate (residual {attempt.res:.3e}, not below "
                             f"{NEWTON_STALL_FACTOR} x {self.guard.reference:.3e} for {NEWTON_STALL_STEPS} steps); "
                             "back to the last safe iterate for classical Kleinman steps")
            self._back_to_safe(CLASSICAL, m)
        if self.mode == "projection":
            # start the next Newton step from the shifts of this step's last pass
            renewed = projection_shifts(self.sys, adi.recent, K=self.current.K)
            renewed = normalize_shifts(keep_away(renewed, singular_shifts(self.hist)))
            self.shifts = renewed if renewed.size else self.shifts
        return True

    def _back_to_safe(self, policy: NewtonPolicy, m: int) -> None:
        self.policy, self.current, self.at_safe, self.backtracked = policy, self.safe, True, True
        self.guard = StallGuard(NEWTON_STALL_STEPS, NEWTON_STALL_FACTOR, np.inf, m)

    def _record(self, m, attempt, ts, *, kchange, fallback, rank, diverged=False) -> dict:
        adi = attempt.adi
        step = {"residual": float("inf") if diverged else attempt.res, "kchange": kchange, "adi_steps": adi.steps,
                "adi_residual": adi.residuals[-1] if adi.residuals else float("nan"),
                "adi_converged": False if diverged else adi.converged, "adi_tol": attempt.step_tol,
                "step_length": float("nan") if diverged else attempt.step_length, "fallback": fallback,
                "rank": rank, "seconds": time.perf_counter() - ts, "shifts": len(self.shifts)}
        if diverged:
            step["diverged"] = True
        self.hist.steps.append(step)
        return step

    def _save(self) -> None:
        cur, safe = self.current, self.safe
        self.run.save("newton", K=cur.K, shifts=self.shifts, steps=json.dumps(self.hist.steps), K_safe=safe.K,
                      res_safe=safe.res, R_U=cur.residual.U, R_d=cur.residual.d, R_MinvU=cur.residual.MinvU)

    def iterate(self) -> None:
        """Newton steps until converged, diverged, or ``maxiter``."""
        self.started = time.perf_counter()
        for m in range(len(self.hist.steps) + 1, self.options.maxiter + 1):
            if not self.step(m):
                break


def newton_adi(sys, lam: float, options: NewtonOptions, run_options: RunOptions,
               K0: np.ndarray | None = None) -> LQRResult:
    """Newton–Kleinman with LR-ADI on the saddle-point layer (Algorithm 2), exact or inexact.

    The arguments are checked by :func:`descriptorlqr.lqr`, the entry point, whose ``adi_tol``
    and ``line_search`` are described here.

    ``adi_tol`` is the ADI stopping tolerance on the Lyapunov residual relative to ``‖λCᵀC‖₂``.
    A number fixes it for every step; ``'exact'`` means ``tol / 10``, exact Newton (the paper's
    Algorithm 2): the inner error never limits the outer one.  A forcing rule gives *inexact*
    Newton (Benner, Heinkenschloss, Saak, Weichelt 2016): step ``m`` stops its ADI at
    ``η_m ‖R(X_m)‖`` (never below ``tol / 10``) with ``η_m = 0.1``, ``min(0.1, 1/(m³+1))`` or
    ``min(0.1, ‖R(X_m)‖)`` (:data:`FORCING`).  A step that fails the sufficient decrease
    ``‖R_new‖ ≤ (1 − 10⁻⁴ ξ)‖R‖`` (or has ``ξ <`` :data:`MIN_STEP`) is recomputed with the exact
    tolerance; if that fails too, or if the ADI stalls or diverges after an inexact step (which
    suggests that ``K`` no longer stabilises), the run returns to the last iterate reached by an
    exact full step (or ``K0``) and continues with exact, line-searched steps; a second such
    return drops the line search (classical Kleinman steps, which stabilise).

    The line search (:func:`~descriptorlqr.equations.line_search.line_search`) minimises
    ``‖R‖_F`` over ``ξ ∈ (0, 2]``; it is on by default for the forcing rules and off for a fixed
    ``adi_tol``.  It needs the residual of the initial iterate, known for ``K0 = 0`` and the
    Bernoulli ``K0`` (``R(X0) = λCᵀC``); for a user ``K0`` the first step is an exact full
    Kleinman step.  A checkpoint is written after every Newton step and resumed from its last
    safe iterate (checked to stabilise), with its shifts.

    Notes
    -----
    The returned factor ``S`` is the last ADI solution ``X̃``, the one the certificate checks,
    and ``K = Bᵀ X̃ M``.  The run stops when the residual of ``X̃`` meets the tolerance (not that
    of the line-searched iterate ``X_m + ξ (X̃ − X_m)``, which no factor represents): a
    line-searched iterate below it takes one more step, whose full step is then accepted.
    """
    with RiccatiRun(sys, lam, "newton-adi", run_options, title="Newton-ADI", logger=log) as run:
        hist = run.history
        resumed = run.resumed("newton")
        shifts = options.shifts
        if resumed is not None:  # K0 is checked to stabilise: the last safe iterate of the stopped run
            K0, shifts = resumed["K_safe"], ShiftOptions("given", tuple(resumed["shifts"]))
        K, _ = run.initial_feedback(K0)
        if resumed is not None:
            hist.K0_source = "checkpoint"
            hist.steps = json.loads(str(resumed["steps"]))
            run.progress.line(f"resuming from {run.options.checkpoint} after {len(hist.steps)} Newton steps")
        p, mode = run.initial_shifts(K, shifts)
        with run.phase("iteration", record="newton"):
            newton = NewtonKleinman(run, options, K, p, mode)
            if resumed is not None:
                newton.resume(resumed)
            try:
                newton.iterate()
            except FactorOutgrewMemory as exc:  # an ADI factor outgrew the memory: stop with the history so far
                raise ConvergenceError(str(exc), history=hist) from None
        hist.converged = newton.converged
        return run.finish(newton.current.K, newton.Z if run.factor.keep else None, sketch=newton.sketch,
                          recurrence=newton.full_step)
