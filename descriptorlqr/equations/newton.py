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

from ..checkpoint import save_checkpoint
from ..errors import ControlArgument, ConvergenceError
from ..linalg.lowrank import projected_norm
from ..progress import Progress, residual_digits
from ..spectrum import check_shifts
from .certify import ITERATION_MARGIN, ResidualSketch, finish_lqr
from .iteration import FactorOutgrewMemory, StallGuard, load_checkpoint, remaining_steps
from .line_search import SymmetricFactor
from .line_search import line_search as line_search_step
from .lyapunov import ADIResult, lradi
from .profile import phase_mark, record_phase
from .results import LQRHistory, LQRResult
from .shifts import keep_away, normalize_shifts, projection_shifts
from .start import initial_feedback, shift_setup, singular_shifts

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
#: Sufficient-decrease constant of the line search: ``‖R_new‖ ≤ (1 − α ξ) ‖R_old‖``.
ARMIJO = 1e-4
#: Shorter line-search steps count as failed (on level 6 a stalled ADI gave ξ ≈ 0).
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

    def __init__(self, sys, lam, *, K, hist, policy, exact_tol, tol, kchange_tol, shifts, mode, adi_maxiter,
                 adi_kchange_tol, factor, report, checkpoint):
        self.sys, self.lam, self.hist, self.policy = sys, lam, hist, policy
        self.exact_tol, self.tol, self.kchange_tol = exact_tol, tol, kchange_tol
        self.shifts, self.mode = shifts, mode
        self.adi_maxiter, self.adi_kchange_tol = adi_maxiter, adi_kchange_tol
        self.factor, self.report, self.checkpoint = factor, report, checkpoint
        mass_solve = sys.operator.solve_plain_mass
        self.Cp = np.sqrt(lam) * sys.project_dual(sys.C.T)
        self.normC = projected_norm(self.Cp, np.ones(self.Cp.shape[1]), mass_solve(self.Cp))
        known = hist.K0_source in ("zero", "bernoulli")  # R(X0) = λCᵀC
        residual = SymmetricFactor(self.Cp, np.ones(self.Cp.shape[1]), mass_solve(self.Cp)) if known else None
        self.current = Iterate(K, residual, hist.steps[-1]["residual"] if hist.steps else 1.0)
        self.safe, self.at_safe, self.backtracked = self.current, True, False
        self.guard = StallGuard(NEWTON_STALL_STEPS, NEWTON_STALL_FACTOR, np.inf, len(hist.steps))
        self.Z = np.zeros((sys.n_v, 0))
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
        sketch = None if self.factor else ResidualSketch(sys)
        adi = lradi(sys, W, self.shifts, K=cur.K, tol=step_tol, norm0=self.normC, maxiter=self.adi_maxiter,
                    accumulate=sys.B, ktol=self.adi_kchange_tol, renew_shifts=self.mode == "projection",
                    keep_factor=self.factor, avoid=singular_shifts(self.hist), sketch=sketch)
        attempt = _Attempt(adi, step_tol, sketch)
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
        attempt.res = full_res if candidate is full else candidate.norm() / self.normC
        attempt.acceptable = not adi.stalled and xi >= MIN_STEP and (
            cur.residual is None or attempt.res <= (1.0 - ARMIJO * xi) * cur.res)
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
        if attempt.res < ITERATION_MARGIN * self.tol or (self.kchange_tol is not None and kchange < self.kchange_tol):
            self.converged = True
            return False
        if self.policy.line_search and self.guard.stalled(m, attempt.res):
            # damped steps that crawl (an unstable eigenvalue far out: step lengths 0.004): classical
            # Kleinman steps from the last safe iterate converge, monotonically after the first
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
        if self.checkpoint is None:
            return
        cur, safe = self.current, self.safe
        save_checkpoint(self.checkpoint, kind="newton", lam=self.lam, K=cur.K, shifts=self.shifts,
                        steps=json.dumps(self.hist.steps), K_safe=safe.K, res_safe=safe.res, R_U=cur.residual.U,
                        R_d=cur.residual.d, R_MinvU=cur.residual.MinvU)

    def run(self, maxiter: int) -> None:
        """Newton steps until converged, diverged, or ``maxiter``."""
        self.started = time.perf_counter()
        for m in range(len(self.hist.steps) + 1, maxiter + 1):
            if not self.step(m):
                break


def newton_adi(sys, lam: float = 1.0, *, K0: np.ndarray | None = None, tol: float = 1e-10,
               kchange_tol: float | None = None, maxiter: int = 30, adi_tol: float | str = "quadratic",
               line_search: bool | None = None, adi_maxiter: int = 2000, adi_kchange_tol: float | None = None,
               shifts="penzl", num_shifts: int = 20, verbose: bool = False, progress: bool | None = None,
               on_failure: str = "raise", search_shifts=(), checkpoint=None,
               factor: bool = True) -> LQRResult:
    """Newton–Kleinman with LR-ADI on the saddle-point layer (Algorithm 2), exact or inexact.

    The arguments are checked by :func:`descriptorlqr.lqr`, the entry point; the ones only this
    method takes are described here.

    Parameters
    ----------
    sys : DescriptorSystem
    lam : float
        Output weight ``λ`` in the cost (2.9).
    K0 : ndarray, optional
        Initial feedback stabilising ``A − BK0`` on ``ker Gᵀ``.  Default: zero if the open
        loop is stable, else the Bernoulli feedback of section 2.7 (recorded in the history).
    tol : float
        Stop when the relative residual ``‖R(X)‖₂ / ‖λCᵀC‖₂`` is below ``tol``.
    kchange_tol : float, optional
        Also stop when ``‖K_m − K_{m−1}‖_F / ‖K_m‖_F`` is below this (the paper's rule); the
        result counts as converged only if its certified residual meets ``tol`` as well.
    maxiter : int
        Newton steps at most.
    adi_tol : float or {'quadratic', 'superlinear', 'linear', 'exact'}
        ADI stopping tolerance on the Lyapunov residual relative to ``‖λCᵀC‖₂``.  A number
        fixes it for every step; ``'exact'`` means ``tol / 10``, exact Newton (the paper's
        Algorithm 2): the inner error never limits the outer one.  A forcing rule gives
        *inexact* Newton (Benner, Heinkenschloss, Saak, Weichelt 2016): step ``m`` stops its
        ADI at ``η_m ‖R(X_m)‖`` (never below ``tol / 10``) with ``η_m = 0.1``,
        ``min(0.1, 1/(m³+1))`` or ``min(0.1, ‖R(X_m)‖)`` (see :data:`FORCING`; with
        ``η_1 = 1/2`` the first step did not stabilise on level 0; with ``η_1 = 0.1`` it did not
        on levels 4 and 6 either, where the run falls back as follows).  A step that fails the
        sufficient decrease ``‖R_new‖ ≤ (1 − 10⁻⁴ ξ)‖R‖`` (or has ``ξ < 10⁻³``) is recomputed
        with the exact tolerance; if that fails too, or if the ADI stalls or diverges after an
        inexact step (which suggests that ``K`` no longer stabilises), the run returns to the
        last iterate reached by an exact full step (or ``K0``) and continues with exact,
        line-searched steps; a second such return drops the line search (classical Kleinman
        steps, which stabilise).  The default ``'quadratic'`` is the fastest measured on levels
        1-2 (``docs/benchmarks.md``); on the large levels RADI or a coarse-level ``K0`` is faster.
    line_search : bool, optional
        Exact line search on the Newton step (:func:`~descriptorlqr.equations.line_search.line_search`,
        minimising ``‖R‖_F`` over ``ξ ∈ (0, 2]``).  Default: on for the forcing rules, off for a
        fixed ``adi_tol``.  It needs the residual of the initial iterate, known for ``K0 = 0``
        and the Bernoulli ``K0`` (``R(X0) = λCᵀC``).  For a user ``K0`` (say, a coarse-level
        feedback) the first step is an exact full Kleinman step: its residual is unknown, and an
        inexact first step (forcing ``0.1``) would throw away most of a good ``K0``.
    adi_maxiter : int
        ADI steps per Newton step at most.  The stall guard (ADI residual not halved in 150
        steps) ends a hopeless ADI earlier; with few shifts the ADI needs many steps (level 6,
        7 shifts: 600 steps reached 5e-9, and the Newton residual stayed at that level).
    adi_kchange_tol : float, optional
        Also stop each ADI run when the relative change of the accumulated K is below this
        (the paper's ``tol_ADI``, line 9 of Algorithm 2).
    shifts : {'penzl', 'projection'} or array_like
        ADI shifts: Penzl's heuristic once for the initial closed loop, projection shifts
        renewed each Newton step, or given values (used cyclically).
    on_failure : {'raise', 'warn'}
        Non-convergence raises :class:`ConvergenceError` (with history and last ``K``) or warns.
    checkpoint : path, optional
        ``.npz`` written after every Newton step (``K``, the factored residual, the last safe
        iterate, shifts, history).  If it exists and fits ``sys`` and ``lam``, the run continues
        from it (``K0_source = 'checkpoint'``; the safe iterate is checked to stabilise), so a
        killed long run resumes where it stopped; the shifts are reused.
    factor : bool
        Return the factor ``S`` of the last Newton iterate (else ``S`` is ``None`` and only the
        ``K`` accumulated during ADI is kept, saving ``n_v × rank`` doubles).

    Notes
    -----
    The returned factor ``S`` is the last ADI solution ``X̃``, the one the certificate checks,
    and ``K = Bᵀ X̃ M``; when the last step length ``ξ`` (recorded per step as ``step_length``) is
    not 1 this differs from the line-searched iterate ``K_m + ξ (K̃ − K_m)`` by ``(1 − ξ) ‖ΔK‖``.
    """
    resumed = load_checkpoint(checkpoint, sys, lam, "newton")
    if resumed is not None:  # K0 is checked to stabilise: the last safe iterate of the stopped run
        K0, shifts = resumed["K_safe"], resumed["shifts"]
    forcing = None
    choices = ["exact", *FORCING]
    if isinstance(adi_tol, str) and adi_tol == "exact":
        adi_tol = EXACT_ADI_FRACTION * tol
    elif isinstance(adi_tol, str):
        if adi_tol not in FORCING:
            raise ControlArgument(f"adi_tol must be a number in (0, 1) or one of {choices}, got {adi_tol!r}")
        forcing = FORCING[adi_tol]
    elif not (np.isscalar(adi_tol) and 0 < adi_tol < 1):
        raise ControlArgument(f"adi_tol must be a number in (0, 1) or one of {choices}, got {adi_tol!r}")
    policy = NewtonPolicy(forcing, forcing is not None if line_search is None else bool(line_search))
    with Progress("Newton-ADI", residual_digits(tol), logger=log, show=progress, verbose=verbose,
                  unit="digit") as report:
        hist = LQRHistory(method="newton-adi")
        K, _ = initial_feedback(sys, K0, search_shifts, report, hist)
        if resumed is not None:
            hist.K0_source = "checkpoint"
            hist.steps = json.loads(str(resumed["steps"]))
            report.line(f"resuming from {checkpoint} after {len(hist.steps)} Newton steps")
        report.phase("shifts")
        p, mode = shift_setup(sys, K, shifts, num_shifts, hist)

        mark = phase_mark(sys.operator)
        run = NewtonKleinman(sys, lam, K=K, hist=hist, policy=policy,
                             exact_tol=adi_tol if forcing is None else EXACT_ADI_FRACTION * tol, tol=tol,
                             kchange_tol=kchange_tol, shifts=p, mode=mode, adi_maxiter=adi_maxiter,
                             adi_kchange_tol=adi_kchange_tol, factor=factor, report=report,
                             checkpoint=checkpoint)
        if resumed is not None:
            run.resume(resumed)
        report.phase("iteration")
        try:
            run.run(maxiter)
        except FactorOutgrewMemory as exc:  # an ADI factor outgrew the memory: stop with the history so far
            record_phase(hist, "newton", sys.operator, mark)
            raise ConvergenceError(str(exc), history=hist) from None
        hist.converged = run.converged
        record_phase(hist, "newton", sys.operator, mark)
        report.phase("certificate")
        return finish_lqr(sys, run.current.K, run.Z if factor else None, hist, Cp=run.Cp, tol=tol,
                          on_failure=on_failure, sketch=run.sketch, recurrence=run.full_step,
                          check_shifts=(*check_shifts(hist.shifts), *np.atleast_1d(search_shifts)), what="Newton-ADI")
