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

import numpy as np

from ..errors import ControlArgument
from ..linalg.lowrank import factored_norm
from ..spectrum import check_shifts
from .certify import ITERATION_MARGIN, ResidualSketch, finish_lqr
from .iteration import load_checkpoint, progress, remaining_steps, save_checkpoint
from .line_search import SymmetricFactor
from .line_search import line_search as line_search_step
from .lyapunov import lradi
from .results import LQRHistory, LQRResult
from .shifts import keep_away, normalize_shifts, projection_shifts
from .start import initial_feedback, shift_setup, singular_shifts

__all__ = ["newton_adi", "FORCING"]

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
#: its value this many steps before; the run then continues with classical Kleinman steps.
NEWTON_STALL_FACTOR, NEWTON_STALL_STEPS = 0.5, 3


def newton_adi(sys, lam: float = 1.0, *, K0: np.ndarray | None = None, tol: float = 1e-10,
               kchange_tol: float | None = None, maxiter: int = 30, adi_tol: float | str = "quadratic",
               line_search: bool | None = None, adi_maxiter: int = 2000, adi_kchange_tol: float | None = None,
               shifts="penzl", num_shifts: int = 20, verbose: bool = False,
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
        1-2 (see the guide); on the large levels RADI or a coarse-level ``K0`` is faster.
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
    line_search = forcing is not None if line_search is None else bool(line_search)
    hist = LQRHistory(method="newton-adi")
    K, _ = initial_feedback(sys, K0, search_shifts, verbose, hist)
    if resumed is not None:
        hist.K0_source = "checkpoint"
        hist.steps = json.loads(str(resumed["steps"]))
        progress(f"resuming from {checkpoint} after {len(hist.steps)} Newton steps", verbose)

    mass_solve = sys.operator.solve_plain_mass
    Cp = np.sqrt(lam) * sys.project_dual(sys.C.T)
    residual = None  # factored R(X_m), when known
    if hist.K0_source in ("zero", "bernoulli"):
        residual = SymmetricFactor(Cp, np.ones(Cp.shape[1]), mass_solve(Cp))
    normC = factored_norm(Cp, np.ones(Cp.shape[1]), mass_solve)
    res = hist.steps[-1]["residual"] if hist.steps else 1.0
    p, mode = shift_setup(sys, K, shifts, num_shifts, hist)

    t0 = time.perf_counter()
    Z, last_sketch, full_step = np.zeros((sys.n_v, 0)), None, None  # full_step: R(X̃) of the last ADI solution
    exact_tol = adi_tol if forcing is None else EXACT_ADI_FRACTION * tol
    # Exact full (classical Kleinman) steps from a stabilising K stabilise again; inexact or
    # line-searched ones need not.  Keep the last iterate reached by such a safe step.
    safe_state, at_safe = (K, residual, res), True
    backtracked = False
    if resumed is not None:
        safe_state = (K, None, float(resumed["res_safe"]))
        K = resumed["K"]
        residual = SymmetricFactor(resumed["R_U"], resumed["R_d"], resumed["R_MinvU"])
        at_safe = bool(np.array_equal(K, safe_state[0]))
    for m in range(len(hist.steps) + 1, maxiter + 1):
        ts = time.perf_counter()
        W = np.hstack([Cp, K.T])
        unknown = residual is None  # a user K0: exact first step
        step_tol = exact_tol if forcing is None or unknown else max(EXACT_ADI_FRACTION * tol, forcing(m, res) * res)
        for _attempt in range(2):
            sketch = None if factor else ResidualSketch(sys)
            adi = lradi(sys, W, p, K=K, tol=step_tol, norm0=normC, maxiter=adi_maxiter, accumulate=sys.B,
                        ktol=adi_kchange_tol, renew_shifts=mode == "projection", keep_factor=factor,
                        avoid=singular_shifts(hist), sketch=sketch)
            ok = False
            if not adi.diverged:
                xi, candidate, new_res, dK, full = _newton_update(sys, adi, K, residual, normC, tol, line_search)
                ok = not adi.stalled and xi >= MIN_STEP and (
                    residual is None or new_res <= (1.0 - ARMIJO * xi) * res)
            if ok or step_tol <= exact_tol or (not at_safe and (adi.stalled or adi.diverged)):
                break  # (an ADI that fails after an inexact step suggests K no longer stabilises)
            why = "its ADI stalled" if adi.stalled else "it did not decrease the residual"
            progress(f"Newton {m:2d}: inexact step (ADI tol {step_tol:.1e}) failed ({why}, "
                      f"{'diverged' if adi.diverged else f'step length {xi:.2e}'}); recomputing with ADI tol "
                      f"{exact_tol:.1e}", verbose)
            step_tol = exact_tol
        if not ok and not at_safe:
            # an inexact or line-searched step since the last safe iterate may not have stabilised A − BK
            progress(f"Newton {m:2d}: no acceptable step from this iterate; back to the last safe iterate "
                      "for exact Newton steps (on large levels method='radi' avoids this)", verbose)
            # exact steps from here on, still line-searched (Benner, Byers 1998); a second
            # backtrack drops the line search too: classical Kleinman steps, which stabilise
            line_search = line_search and forcing is not None
            (K, residual, res), at_safe, backtracked, forcing = safe_state, True, True, None
            continue
        if adi.diverged:
            hist.steps.append({"residual": float("inf"), "kchange": float("nan"), "adi_steps": adi.steps,
                               "adi_residual": adi.residuals[-1], "adi_converged": False, "adi_tol": step_tol,
                               "step_length": float("nan"), "fallback": False, "rank": 0,
                               "seconds": time.perf_counter() - ts, "shifts": len(p), "diverged": True})
            progress(f"Newton {m:2d}: ADI diverged, the current K does not stabilise A - BK", verbose)
            break
        # (an exact full step from a safe iterate is accepted without decrease: classical Kleinman)
        fallback = backtracked or (forcing is not None and not unknown and step_tol <= exact_tol)
        Knew = K + xi * dK
        kchange = float(xi * np.linalg.norm(dK) / max(np.linalg.norm(Knew), np.finfo(float).tiny))
        K, Z, residual, res, last_sketch, full_step = Knew, adi.Z, candidate, new_res, sketch, full
        rank = adi.steps * W.shape[1]
        at_safe = xi == 1.0 and step_tol <= exact_tol
        if at_safe:
            safe_state = (K, residual, res)
        step = {"residual": res, "kchange": kchange, "adi_steps": adi.steps,
                "adi_residual": adi.residuals[-1] if adi.residuals else float("nan"),
                "adi_converged": adi.converged, "adi_tol": step_tol, "step_length": xi,
                "fallback": fallback, "rank": rank,
                "seconds": time.perf_counter() - ts, "shifts": len(p)}
        hist.steps.append(step)
        cap = "" if adi.converged else " (ADI not converged)"
        eta = remaining_steps(hist.residuals, tol, step["seconds"])
        progress(f"Newton {m:2d}: rel. residual {res:.3e}  rel. K change {kchange:.3e}  "
                 f"ADI steps {adi.steps:4d}{cap}  step {xi:.3f}  rank {rank:5d}  {step['seconds']:.2f} s"
                 f"  (elapsed {time.perf_counter() - t0:.1f} s{eta})", verbose)
        if checkpoint is not None:
            save_checkpoint(checkpoint, kind="newton", lam=lam, K=K, shifts=p, steps=json.dumps(hist.steps),
                            K_safe=safe_state[0], res_safe=safe_state[2], R_U=residual.U, R_d=residual.d,
                            R_MinvU=residual.MinvU)
        if not np.isfinite(res):
            break
        if res < ITERATION_MARGIN * tol or (kchange_tol is not None and kchange < kchange_tol):
            hist.converged = True
            break
        recent = hist.residuals[-NEWTON_STALL_STEPS - 1:]
        if line_search and len(recent) > NEWTON_STALL_STEPS and res > NEWTON_STALL_FACTOR * recent[0]:
            # damped steps that crawl (an unstable eigenvalue far out: step lengths 0.004): classical
            # Kleinman steps from the last safe iterate converge, monotonically after the first
            progress(f"Newton {m:2d}: the line-searched steps stagnate (residual {res:.3e} after "
                      f"{recent[0]:.3e} {NEWTON_STALL_STEPS} steps before); back to the last safe iterate for "
                      "classical Kleinman steps", verbose)
            line_search, forcing, backtracked = False, None, True
            K, residual, res = safe_state
            at_safe = True
        if mode == "projection":
            # start the next Newton step from the shifts of this step's last pass
            last = normalize_shifts(keep_away(projection_shifts(sys, adi.recent, K=K), singular_shifts(hist)))
            p = last if last.size else p
    hist.timings["newton"] = time.perf_counter() - t0
    return finish_lqr(sys, K, Z if factor else None, hist, Cp=Cp, tol=tol, on_failure=on_failure,
                      sketch=last_sketch, recurrence=full_step,
                      check_shifts=(*check_shifts(hist.shifts), *np.atleast_1d(search_shifts)), what="Newton-ADI")


def _newton_update(sys, adi, K, residual, normC, tol, search):
    """Step length, factored new residual, its relative norm, ``ΔK`` and the residual of the full step."""
    mass_solve = sys.operator.solve_plain_mass
    dK = adi.K - K
    lyap_res = SymmetricFactor(adi.W, np.ones(adi.W.shape[1]), mass_solve(adi.W))
    dK_sq = SymmetricFactor(dK.T, np.ones(dK.shape[0]), mass_solve(dK.T))
    candidate = SymmetricFactor.combine([(1.0, lyap_res), (-1.0, dK_sq)]).compressed()
    new_res = candidate.norm() / normC
    if search and residual is not None and new_res >= tol:
        xi, _, _ = line_search_step(residual, lyap_res, dK_sq)
        if xi != 1.0:
            full = candidate
            candidate = SymmetricFactor.combine([(1.0 - xi, residual), (xi, lyap_res), (-xi**2, dK_sq)]).compressed()
            return xi, candidate, candidate.norm() / normC, dK, full
    return 1.0, candidate, new_res, dK, candidate
