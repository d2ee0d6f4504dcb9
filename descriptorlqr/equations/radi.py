"""RADI for the projected GARE (Benner, Bujanović, Kürschner, Saak 2018), and its LQR driver :func:`radi_lqr`.

Solves ``λ CᵀC + Aᵀ X M + M X A − M X B Bᵀ X M = 0`` on ``ker Gᵀ`` as ``X = Z Y⁻¹ Zᵀ``
with the residual in factored form, ``R(X) = R Rᵀ``, at every step — no outer Newton loop.
An unstable system starts from the Bernoulli feedback ``K0 = Bᵀ X0 M``: since ``X0`` solves the
Bernoulli GARE exactly, ``R(X0) = λ CᵀC`` and the iteration continues on the stable closed loop
``A − BK0`` with the same residual factor.  Complex shift pairs are handled in real
arithmetic (one complex solve per pair).
"""

from __future__ import annotations

import logging
import time
from collections import deque

import numpy as np
import scipy.linalg as sla

from ..checkpoint import save_checkpoint
from ..errors import ControlArgument, ConvergenceError, ShiftError
from ..linalg.lowrank import projected_norm
from ..operators import feedback_update
from ..progress import Progress, residual_digits
from ..spectrum import check_shifts
from .cached_shifts import CachedHamiltonian
from .certify import ITERATION_MARGIN, ResidualSketch, finish_lqr
from .iteration import FactorMemoryGuard, FactorOutgrewMemory, StallGuard, load_checkpoint
from .line_search import SymmetricFactor
from .profile import phase_mark, record_phase
from .results import LQRHistory, LQRResult
from .shifts import keep_away, move_left, normalize_shifts
from .start import initial_feedback, shift_setup, singular_shifts

__all__ = ["radi", "radi_lqr", "hamiltonian_shifts", "solve_moving_shift"]

log = logging.getLogger(__name__)

#: Directions of the recent factor columns whose Gram weight is below this share of the largest
#: are left out of the projected Hamiltonian (:func:`hamiltonian_shifts`).
BASIS_DROP = 1e-10


def hamiltonian_shifts(sys, Q: np.ndarray, K: np.ndarray, R: np.ndarray, num: int = 8) -> np.ndarray:
    """Stable eigenvalues of the Hamiltonian projected onto ``span Q``, most influential first.

    The influence of an eigenvector ``[x; y]`` is ``‖y‖² / |yᴴ Ep x|`` (BBKS18, sec. 4.3).

    The basis is ``Q T`` with ``T`` from the eigendecomposition of the Gram matrix of ``Q``'s
    normalised columns (directions below :data:`BASIS_DROP` of the largest weight dropped), and
    the projections are ``Tᵀ (Qᵀ A Q) T``: no orthonormal copy of ``Q``.  The pencil's
    eigenvalues do not depend on the basis of the span; a basis orthonormal only to about
    ``eps / BASIS_DROP`` costs the proposals digits they do not need (level 4: the Householder QR
    took 1.3 of RADI's 23 s).
    """
    gram = Q.T @ Q
    scale = 1.0 / np.sqrt(np.maximum(np.diag(gram), np.finfo(float).tiny))  # the columns normalised
    mu, U = np.linalg.eigh(scale[:, None] * gram * scale)
    keep = mu > BASIS_DROP * mu.max(initial=0.0)
    T = scale[:, None] * U[:, keep] / np.sqrt(mu[keep])
    Fp = T.T @ (Q.T @ sys.operator.apply_A(Q, transpose=True) - (Q.T @ K.T) @ (sys.B.T @ Q)) @ T
    QB = T.T @ (Q.T @ sys.B)
    QR = T.T @ (Q.T @ R)
    Ep = T.T @ (Q.T @ sys.operator.apply_M(Q)) @ T
    H = np.block([[Fp, -QB @ QB.T], [-QR @ QR.T, -Fp.T]])
    E = sla.block_diag(Ep, Ep)
    w, V = sla.eig(H, E)
    ok = np.isfinite(w) & (w.real < 0)
    w, V = w[ok], V[:, ok]
    n = T.shape[1]
    coupling = np.abs(np.sum(V[n:].conj() * (Ep @ V[:n]), 0))
    infl = np.linalg.norm(V[n:], axis=0) ** 2 / np.maximum(coupling, np.finfo(float).tiny)
    order = np.argsort(-infl)
    return normalize_shifts(w[order][:num])


def radi(sys, Cp: np.ndarray, K0: np.ndarray, shifts, *, tol: float = 1e-10, maxiter: int = 2000,
         norm0: float | None = None, renew: str | None = None, progress=None, keep_factor: bool = True,
         stall_steps: int | None = None, state: dict | None = None, on_checkpoint=None,
         checkpoint_seconds: float = 60.0, factor_head: np.ndarray | None = None, avoid=(), sketch=None,
         max_cached: int | None = None, info: dict | None = None, on_full=None):
    """Run RADI from the feedback ``K0`` with residual factor ``Cp`` (projected, ``√λ ΠCᵀ``).

    Parameters
    ----------
    sys : DescriptorSystem
    Cp : ndarray, (n_v, n_a)
    K0 : ndarray, (n_r, n_v)
        Zero or the Bernoulli feedback (with ``R(X0) = λCᵀC``).
    shifts : array_like
        Initial shifts (stable, conjugate pairs adjacent), used cyclically.
    tol : float
        Stop when ``‖R Rᵀ‖ ≤ tol * norm0`` (projected coordinates).
    renew : {None, 'hamiltonian', 'cached-hamiltonian'}
        Replace the shifts after each pass by projected-Hamiltonian shifts (``'hamiltonian'``: each
        a new factorisation), or by the cached shifts nearest them (``'cached-hamiltonian'``, see
        :mod:`~descriptorlqr.equations.cached_shifts`).
    progress : callable, optional
        Called as ``progress(step, relres)`` after each step.
    keep_factor : bool
        Keep the factor blocks (``Z``); without them only ``K`` and ``R`` are formed, which
        saves ``n_v × rank`` doubles (the largest array of a large-level run).
    stall_steps : int, optional
        Stop when the residual has not improved on its best value for this many steps
        (default ``max(200, 10 · len(shifts))``; early on the residual is not monotone, on level
        2 it stayed above its step-13 value for 60 steps): with inaccurate solves the residual
        recurrence stagnates and then grows (seen on level 4 before the solves were refined).
    state : dict, optional
        Resume from a state written by ``on_checkpoint`` (``Cp`` and ``K0`` are then ignored);
        only without ``keep_factor``.
    on_checkpoint : callable, optional
        Called as ``on_checkpoint(state)`` at most every ``checkpoint_seconds`` and when the
        run stops unconverged, with the iteration state (``K``, ``R``, ``MinvR``, shifts, counters).
    factor_head : ndarray, (n_v, k), optional
        Columns the returned factor starts with (the Bernoulli factor ``Z0`` with
        ``X0 = Z0 Z0ᵀ``).
    sketch : ResidualSketch, optional
        Gets every block of the factor (:class:`~descriptorlqr.equations.certify.ResidualSketch`).
    max_cached : int, optional
        Shifts whose factorisations fit the cache: ``'cached-hamiltonian'`` adds none beyond.
    info : dict, optional
        Receives what :class:`~descriptorlqr.equations.cached_shifts.CachedHamiltonian` chose.
    on_full : callable, optional
        With ``keep_factor``: when the factor outgrows
        :class:`~descriptorlqr.equations.iteration.FactorMemoryGuard` (at its ``auto`` share), ``on_full(step, bytes)``
        makes a :class:`~descriptorlqr.equations.certify.ResidualSketch`, which gets ``factor_head`` and
        every block so far, and the run goes on without the factor (``Z`` is then ``None``).
        Without ``on_full`` it raises :class:`~descriptorlqr.equations.iteration.FactorOutgrewMemory`.
    avoid : array_like
        Points where ``Aᵀ + qM`` is singular (``−λ`` for the open-loop unstable eigenvalues ``λ``):
        renewed shifts are kept away from them (:func:`~descriptorlqr.equations.shifts.keep_away`).
        A shift whose feedback solve fails anyway (:class:`~descriptorlqr.errors.ShiftError`) is
        moved left and the step repeated.

    Returns
    -------
    K, Z, R, residuals, steps
        Feedback, the real factor's column blocks with ``X = Z Zᵀ`` for ``Z = hstack(blocks)``
        (``factor_head`` first; ``None`` without ``keep_factor``), residual factor, residual
        history relative to ``norm0``, number of steps.
    """
    if state is not None and keep_factor:
        raise ValueError("a RADI state holds K and the residual factor only: resume with keep_factor=False")
    shifts = normalize_shifts(np.asarray(shifts, dtype=complex))
    initial = set(shifts.tolist())  # kept cached: the closed-loop check solves with the smallest of them
    policy = CachedHamiltonian(shifts, sys.operator, max_cached, info) if renew == "cached-hamiltonian" else None
    mass_solve = sys.operator.solve_plain_mass
    blocks = []  # the factor's column blocks V_j L_j⁻ᵀ (X = Σ V_j Y_j⁻¹ V_jᵀ, Y_j = L_j L_jᵀ)
    recent = deque(maxlen=2)  # the last two blocks, for the Hamiltonian shifts
    stall_steps = max(200, 10 * shifts.size) if stall_steps is None else stall_steps
    if state is None:
        R = np.array(Cp, dtype=float)
        MinvR = mass_solve(R)  # updated by the recurrence, no further solves with M
        norm0 = projected_norm(R, np.ones(R.shape[1]), MinvR) if norm0 is None else norm0
        K = np.array(K0, dtype=float)
        residuals, i, steps = [], 0, 0
        guard = StallGuard(stall_steps)
    else:
        R, MinvR, K, shifts = state["R"], state["MinvR"], state["K"], state["shifts"]
        norm0 = float(state["norm0"])
        guard = StallGuard(stall_steps, reference=float(state["best"]), reference_step=int(state["best_step"]))
        residuals, i, steps = list(state["residuals"]), int(state["i"]), int(state["steps"])
        if policy is not None:
            policy.restore(state)
        if "recent_widths" in state and state["recent_widths"].size:
            recent.extend(np.split(state["recent"], np.cumsum(state["recent_widths"])[:-1], axis=1))
    w = R.shape[1]
    memory = FactorMemoryGuard("RADI", keep=keep_factor, held=0 if factor_head is None else factor_head.nbytes,
                               auto=on_full is not None)
    last_save = time.perf_counter()
    while steps < maxiter:
        if i >= shifts.size:
            def propose(K=K, R=R):
                return normalize_shifts(keep_away(hamiltonian_shifts(sys, np.hstack(recent), K, R), avoid))

            new, renewing = np.zeros(0, dtype=complex), False
            if policy is not None and recent:
                new, renewing = policy.next_pass(propose, steps=steps, residual=residuals[-1]), policy.renewing
            elif renew == "hamiltonian" and recent:
                new, renewing = propose(), True
            if new.size:
                if renewing:
                    for old in set(shifts.tolist()) - set(new.tolist()) - initial:  # used once: free them
                        sys.operator.release(old)
                shifts = new
            i = 0
        V, shifts = solve_moving_shift(sys, shifts, i, R, transpose=True, K=K)
        s = shifts[i]
        if policy is not None:
            policy.solved(s)
        V = V * np.sqrt(-2.0 * s.real)
        if s.imag == 0:
            s = s.real
            V = V.real
            VB = V.T @ sys.B
            Yt = np.eye(w) - (VB @ VB.T) / (2.0 * s)
            Yi = np.linalg.inv(Yt)
            MV = sys.operator.apply_M(V)
            EVY = MV @ Yi
            R = R + np.sqrt(-2.0 * s) * EVY
            MinvR = MinvR + np.sqrt(-2.0 * s) * (V @ Yi)
            K = K + (EVY @ VB).T
            L = _inv_chol_t(Yt)
            sketch, keep_factor = _keep(blocks, sketch, V @ L, memory, steps + 1, keep_factor, on_full,
                                         factor_head, mass=MV @ L)
            recent.append(V)
            steps += 1
            i += 1
        else:
            Vr, Vi = V.real, V.imag
            VrB, ViB = Vr.T @ sys.B, Vi.T @ sys.B
            sa = abs(s)
            F1 = np.vstack([-s.real / sa * VrB - s.imag / sa * ViB, s.imag / sa * VrB - s.real / sa * ViB])
            F2 = np.vstack([VrB, ViB])
            F3 = np.vstack([s.imag / sa * np.eye(w), s.real / sa * np.eye(w)])
            Yt = (sla.block_diag(np.eye(w), 0.5 * np.eye(w)) - (F1 @ F1.T) / (4 * s.real)
                  - (F2 @ F2.T) / (4 * s.real) - (F3 @ F3.T) / 2)
            VV = np.hstack([Vr, Vi])
            Yi = np.linalg.inv(Yt)
            MVV = sys.operator.apply_M(VV)
            EVY = MVV @ Yi
            R = R + np.sqrt(-2.0 * s.real) * EVY[:, :w]
            MinvR = MinvR + np.sqrt(-2.0 * s.real) * (VV @ Yi[:, :w])
            K = K + (EVY @ F2).T
            L = _inv_chol_t(Yt)
            sketch, keep_factor = _keep(blocks, sketch, VV @ L, memory, steps + 2, keep_factor, on_full,
                                         factor_head, mass=MVV @ L)
            recent.append(VV)
            steps += 2
            i += 2
        res = projected_norm(R, np.ones(w), MinvR) / norm0
        residuals.append(res)
        if progress is not None:
            progress(steps, res)
        if not np.isfinite(res) or res <= tol:
            break
        stalled = guard.stalled(steps, res)
        if on_checkpoint is not None and time.perf_counter() - last_save >= checkpoint_seconds:
            on_checkpoint(_state(K, R, MinvR, shifts, norm0, guard, residuals, i, steps, policy, recent))
            last_save = time.perf_counter()
        if stalled:
            log.warning("RADI stagnated: residual %.2e has not improved on %.2e (step %d) for %d steps",
                        res, guard.reference, guard.reference_step, steps - guard.reference_step)
            break
    if on_checkpoint is not None and not residuals[-1] <= tol:  # stopped unconverged: resumable
        on_checkpoint(_state(K, R, MinvR, shifts, norm0, guard, residuals, i, steps, policy, recent))
    if not keep_factor:
        return K, None, R, residuals, steps
    head = [] if factor_head is None else [np.asarray(factor_head, dtype=float)]
    return K, head + blocks, R, residuals, steps


#: A shift whose feedback solve fails is moved left at most this many times before the run stops.
MAX_SHIFT_MOVES = 8


def solve_moving_shift(sys, shifts: np.ndarray, i: int, rhs: np.ndarray, *, transpose: bool, K):
    """``(solve at shifts[i], shifts)``; a shift whose feedback solve fails is moved left and retried.

    :class:`~descriptorlqr.errors.ShiftError` means that the matrix without the feedback is
    nearly singular at the shift; the shift and its conjugate partner are moved left by
    :data:`~descriptorlqr.equations.shifts.SHIFT_MOVE` of their modulus (up to
    :data:`MAX_SHIFT_MOVES` times) and the returned array holds the moved values.
    """
    for _ in range(MAX_SHIFT_MOVES):
        try:
            return sys.operator.solve(shifts[i], rhs, transpose=transpose,
                                      update=feedback_update(K, sys.B, transpose)), shifts
        except ShiftError:
            s = shifts[i]
            shifts = move_left(shifts, i)
            log.warning("the feedback solve at shift %s failed; shift moved to %s", f"{s:.6g}", f"{shifts[i]:.6g}")
    raise ShiftError(f"the feedback solves failed at {MAX_SHIFT_MOVES} shifts moved left from {shifts[i]:.6g}",
                     shift=shifts[i])


def _keep(blocks: list, sketch, block: np.ndarray, memory: FactorMemoryGuard, steps: int, keep_factor: bool,
          on_full, head, mass: np.ndarray | None = None):
    """Hand a new factor block to the block list (if ``keep_factor``) and the sketch; ``(sketch, keep_factor)`` after.

    ``mass`` is ``M block``, which the step has made (the sketch needs it; on level 6 multiplying
    again took 40 ms a step).

    When the list outgrows ``memory``: :class:`FactorOutgrewMemory`, or with ``on_full`` the sketch
    ``on_full(steps, bytes)`` makes gets ``head`` and every block, and the list is emptied (the run
    goes on without it).
    """
    if keep_factor:
        blocks.append(block)
        try:
            memory.add(block, steps)
        except FactorOutgrewMemory:
            if on_full is None:
                raise
            log.warning("RADI step %d: the factor holds %.2f GiB, more than %.0f %% of the memory available at the "
                        "start; going on without it (factor='auto'), the certificate will be the sketch estimate",
                        steps, memory.held / 2**30, 100 * memory.share)
            sketch = on_full(steps, memory.held)
            for b in ([] if head is None else [head]) + blocks:
                sketch.add(b)
            blocks.clear()
            return sketch, False
        if sketch is not None:
            sketch.add(block, mass)
        return sketch, True
    if sketch is not None:
        sketch.add(block, mass)
    return sketch, False


def _state(K, R, MinvR, shifts, norm0, guard, residuals, i, steps, policy, recent) -> dict:
    """The arrays that let :func:`radi` continue exactly where it stopped."""
    return {"K": K, "R": R, "MinvR": MinvR, "shifts": shifts, "norm0": norm0, "best": guard.reference,
            "best_step": guard.reference_step, "residuals": np.array(residuals), "i": i, "steps": steps,
            "recent": np.hstack(list(recent)) if recent else np.zeros((K.shape[1], 0)),
            "recent_widths": np.array([b.shape[1] for b in recent], dtype=int),
            **(policy.state() if policy is not None else {})}


def _inv_chol_t(Y: np.ndarray) -> np.ndarray:
    """``L⁻ᵀ`` for the Cholesky factor ``Y = L Lᵀ`` of a small symmetric positive definite block."""
    L = sla.cholesky(0.5 * (Y + Y.T), lower=True)
    return sla.solve_triangular(L, np.eye(Y.shape[0]), lower=True).T


def radi_lqr(sys, lam: float = 1.0, *, tol: float = 1e-10, maxiter: int = 3000, shifts="cached-hamiltonian",
             num_shifts: int = 20, verbose: bool = False, progress: bool | None = None, on_failure: str = "raise",
             search_shifts=(), factor: bool | str = "auto", checkpoint=None) -> LQRResult:
    """LQR by RADI (see :mod:`descriptorlqr.equations.radi`); arguments as in :func:`descriptorlqr.lqr`.

    ``shifts='cached-hamiltonian'`` (the default) starts with Penzl shifts and after each pass
    takes the projected-Hamiltonian shifts, each replaced by the nearest shift already factorised
    (new factorisations only where one costs less than :mod:`~descriptorlqr.equations.cached_shifts` solve calls);
    ``'penzl'`` cycles the Penzl shifts; ``'hamiltonian'`` renews them from the projected
    Hamiltonian after each pass, each a new factorisation.  RADI takes no user ``K0``: it needs
    ``R(X0) = λCᵀC``, which holds for ``K0 = 0`` and the Bernoulli feedback.  ``maxiter``
    counts RADI steps (a complex pair counts two).  ``factor=False`` keeps only ``K`` (``S`` is
    ``None``): the factor is the largest array of a large-level run, and the certificate is
    the estimate of :class:`~descriptorlqr.equations.certify.ResidualSketch`; ``'auto'`` keeps
    the factor until it outgrows :class:`~descriptorlqr.equations.iteration.FactorMemoryGuard`
    and then goes on as ``False`` (``history.factor_dropped`` says when), ``True`` raises there
    instead.  With a ``checkpoint``, ``'auto'`` is ``False``.  A run whose
    residual stagnates stops early and is reported as not converged (see ``stall_steps`` in
    :func:`~descriptorlqr.equations.radi.radi`).  ``checkpoint`` (a path, with ``factor=False``)
    saves ``K``, the residual factor, the sketch and the history every minute; an existing
    checkpoint for this system and ``lam`` is resumed, skipping the initial feedback and the
    shifts (``K0_source = 'checkpoint'``).
    """
    if checkpoint is not None and factor is True:
        raise ControlArgument("a RADI checkpoint keeps K and the residual factor only: pass factor=False with it")
    auto = factor == "auto" and checkpoint is None
    factor = auto or factor is True  # kept from the start; 'auto' may drop it
    with Progress("RADI", residual_digits(tol), logger=log, show=progress, verbose=verbose, unit="digit") as report:
        hist = LQRHistory(method="radi")
        state = load_checkpoint(checkpoint, sys, lam, "radi")
        sketch = None if factor else ResidualSketch(sys)
        late_sketch = []  # the sketch that replaces a dropped factor ('auto')

        def on_full(step, held):
            hist.factor_dropped = {"step": step, "bytes": held}
            late_sketch.append(ResidualSketch(sys))
            return late_sketch[0]

        bern = None
        if state is None:
            K, bern = initial_feedback(sys, None, search_shifts, report, hist)
            report.phase("shifts")
            p, mode = shift_setup(sys, K, shifts, num_shifts, hist)
            if sketch is not None:
                sketch.add(bern.factor())
        else:
            K, p, mode = state["K"], state["shifts"], str(state["mode"])
            hist.K0_source, hist.shifts = "checkpoint", p
            hist.open_loop_unstable = state["open_loop_unstable"]
            sketch.restore(state)
            report.line(f"resuming RADI from {checkpoint} after {int(state['steps'])} steps "
                        f"(rel. residual {state['residuals'][-1]:.3e})")

        def save(st):
            save_checkpoint(checkpoint, kind="radi", lam=lam, mode=mode, open_loop_unstable=hist.open_loop_unstable,
                            **st, **sketch.state())

        mark = phase_mark(sys.operator)
        Cp = np.sqrt(lam) * sys.project_dual(sys.C.T)
        t0 = mark.clock
        last = [0, 1.0, 0.0]  # step, residual and time of the last report

        def on_step(step, res):
            report.update(residual_digits(res), step=step, residual=f"{res:.1e}")
            if step - last[0] >= 50:
                now = time.perf_counter() - t0
                rate = np.log(res / last[1]) / (step - last[0])  # log residual per step, < 0 when converging
                seconds_per_step = (now - last[2]) / (step - last[0])
                eta = f", ~{np.log(tol / res) / rate * seconds_per_step:.0f} s to go" if rate < 0 else ""
                last[:] = [step, res, now]
                report.line(f"RADI step {step:5d}: rel. residual {res:.3e}  {now:.2f} s{eta}")

        head = bern.factor() if factor and bern is not None else None  # the Bernoulli part of the factor
        report.phase("iteration")
        strategy = {"mode": mode}
        renew = mode if mode in ("hamiltonian", "cached-hamiltonian") else None
        try:
            K, Z, R, residuals, steps = radi(sys, Cp, K, p, tol=ITERATION_MARGIN * tol, maxiter=maxiter,
                                             keep_factor=factor, factor_head=head, renew=renew,
                                             max_cached=hist.shift_memory.get("fit"), info=strategy,
                                             progress=on_step, avoid=singular_shifts(hist), sketch=sketch,
                                             state=state, on_checkpoint=save if checkpoint is not None else None,
                                             on_full=on_full if auto else None)
        except FactorOutgrewMemory as exc:  # the factor outgrew the memory: stop with the history so far
            record_phase(hist, "radi", sys.operator, mark)
            raise ConvergenceError(str(exc), history=hist) from None
        record_phase(hist, "radi", sys.operator, mark)
        if late_sketch:
            sketch = late_sketch[0]
        rank = sum(b.shape[1] for b in Z) if Z is not None else 0
        hist.steps.append({"residual": residuals[-1], "kchange": float("nan"), "adi_steps": steps,
                           "adi_residual": residuals[-1], "adi_converged": residuals[-1] <= ITERATION_MARGIN * tol,
                           "rank": rank, "seconds": hist.timings["radi"], "shifts": len(p),
                           "radi_residuals": residuals, "shift_strategy": strategy})
        hist.converged = bool(residuals[-1] <= ITERATION_MARGIN * tol)
        report.line(f"RADI: {steps} steps, rel. residual {residuals[-1]:.3e}, rank {rank}, "
                    f"{hist.timings['radi']:.2f} s")
        report.phase("certificate")
        recurrence = None if Z is not None else SymmetricFactor(R, np.ones(R.shape[1]),
                                                                  sys.operator.solve_plain_mass(R))
        return finish_lqr(sys, K, Z, hist, Cp=Cp, tol=tol, on_failure=on_failure, sketch=sketch, recurrence=recurrence,
                          check_shifts=(*check_shifts(hist.shifts), *np.atleast_1d(search_shifts)), what="RADI")
