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
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla

from ..errors import ConvergenceError
from ..linalg.lowrank import projected_norm
from .cached_shifts import CachedHamiltonian
from .certify import ITERATION_MARGIN, ResidualSketch
from .iteration import FactorOutgrewMemory, StallGuard
from .line_search import SymmetricFactor
from .options import RADIOptions, RunOptions
from .results import LQRResult
from .run import FactorStore, RiccatiRun, singular_shifts
from .shift_cycle import ShiftCycle
from .shifts import keep_away, normalize_shifts

__all__ = ["radi", "radi_lqr", "radi_step", "hamiltonian_shifts", "RADIShifts", "RADIIterate"]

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
    eigenvalues do not depend on the basis of the span, and a basis orthonormal only to about
    ``eps / BASIS_DROP`` costs the proposals digits they do not need.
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


class RADIShifts(ShiftCycle):
    """RADI's shift cycle and what it becomes after each pass (``mode``, see :func:`radi_lqr`).

    ``'cached-hamiltonian'`` asks :class:`~descriptorlqr.equations.cached_shifts.CachedHamiltonian`,
    ``'hamiltonian'`` takes the projected Hamiltonian's proposals (each a new factorisation: the
    shifts they replace are released), ``'penzl'`` and ``'given'`` cycle the first shifts.  The
    proposals come from the last two blocks of the factor and are kept away from ``avoid``
    (points where ``Aᵀ + qM`` is singular).

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    shifts : array_like
        The first pass (the Penzl or given shifts).
    mode : str
        ``'cached-hamiltonian'``, ``'hamiltonian'``, ``'penzl'`` or ``'given'``.
    max_cached : int, optional
        Shifts whose factorisations fit the cache (``'cached-hamiltonian'`` adds none beyond).
    info : dict, optional
        Receives what the cached policy chose (the history's ``shift_strategy``).
    avoid : array_like
        Points where the matrix without the feedback is singular.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> RADIShifts(random_ode(8, seed=0), [-1.0, -2.0], "penzl").state()["mode"]
    'penzl'
    """

    def __init__(self, sys, shifts, mode: str, *, max_cached: int | None = None, info: dict | None = None, avoid=()):
        super().__init__(shifts)
        self.sys, self.mode, self.avoid = sys, mode, avoid
        self.initial = set(self.shifts.tolist())  # kept cached: the closed-loop check solves with the smallest
        self.policy = (CachedHamiltonian(self.shifts, sys.operator, max_cached, info)
                       if mode == "cached-hamiltonian" else None)
        self.recent = deque(maxlen=2)  # the last two blocks, for the Hamiltonian shifts

    def solved(self, shift: complex) -> None:
        """Note the shift just solved with (its factorisation is cached)."""
        if self.policy is not None:
            self.policy.solved(shift)

    def next_pass(self, K: np.ndarray, R: np.ndarray, *, steps: int, residual: float) -> None:
        """Renew the shifts for the next pass (with ``K`` and residual factor ``R`` after ``steps`` steps)."""
        new, renewing = None, False
        if self.recent and self.mode in ("cached-hamiltonian", "hamiltonian"):
            def propose():
                proposals = hamiltonian_shifts(self.sys, np.hstack(self.recent), K, R)
                return normalize_shifts(keep_away(proposals, self.avoid))

            if self.policy is not None:
                new, renewing = self.policy.next_pass(propose, steps=steps, residual=residual), self.policy.renewing
            else:
                new, renewing = propose(), True
            if new.size and renewing:
                for old in set(self.shifts.tolist()) - set(new.tolist()) - self.initial:  # used once: free them
                    self.sys.operator.release(old)
        self.renew(new)

    def state(self) -> dict:
        """The arrays that let a resumed run continue with these shifts."""
        recent = list(self.recent)
        return {"shifts": self.shifts, "i": self.i, "mode": self.mode,
                "recent": np.hstack(recent) if recent else np.zeros((self.sys.n_v, 0)),
                "recent_widths": np.array([b.shape[1] for b in recent], dtype=int),
                **(self.policy.state() if self.policy is not None else {})}

    def restore(self, state: dict) -> None:
        """Continue from :meth:`state` (the shifts themselves are given to the constructor)."""
        self.i = int(state["i"])
        if self.policy is not None:
            self.policy.restore(state)
        if "recent_widths" in state and state["recent_widths"].size:
            self.recent.extend(np.split(state["recent"], np.cumsum(state["recent_widths"])[:-1], axis=1))


@dataclass
class RADIUpdate:
    """What one RADI step adds: to ``R``, ``M⁻¹R`` and ``K``, and the factor's new block with its mass product."""

    dR: np.ndarray
    dMinvR: np.ndarray
    dK: np.ndarray
    block: np.ndarray
    mass: np.ndarray
    columns: np.ndarray  # the step's solution, real (its real and imaginary parts for a complex shift)


def radi_step(sys, V: np.ndarray, s: complex, width: int) -> RADIUpdate:
    """The RADI step at shift ``s`` from ``V = (Aᵀ − KᵀBᵀ + sM)⁻¹ R`` (``width`` columns of ``R``).

    A real shift is one step; a complex shift and its conjugate are two, in real arithmetic
    (BBKS18, sec. 4.2): the real and imaginary parts of ``V`` together, with the block matrix
    ``Ỹ`` of the pair.  In both cases ``R ← R + √(−2 Re s) M V Ỹ⁻¹ [I; 0]``, ``K ← K + (M V Ỹ⁻¹ F)ᵀ``
    and the factor gains ``V L⁻ᵀ`` with ``Ỹ = L Lᵀ``.
    """
    B, w = sys.B, width
    V = V * np.sqrt(-2.0 * s.real)
    if s.imag == 0:
        s = s.real
        VV = V.real
        F = VV.T @ B
        Yt = np.eye(w) - (F @ F.T) / (2.0 * s)
    else:
        Vr, Vi = V.real, V.imag
        VrB, ViB = Vr.T @ B, Vi.T @ B
        sa = abs(s)
        F1 = np.vstack([-s.real / sa * VrB - s.imag / sa * ViB, s.imag / sa * VrB - s.real / sa * ViB])
        F = np.vstack([VrB, ViB])
        F3 = np.vstack([s.imag / sa * np.eye(w), s.real / sa * np.eye(w)])
        Yt = (sla.block_diag(np.eye(w), 0.5 * np.eye(w)) - (F1 @ F1.T) / (4 * s.real)
              - (F @ F.T) / (4 * s.real) - (F3 @ F3.T) / 2)
        VV = np.hstack([Vr, Vi])
    scale = np.sqrt(-2.0 * s.real)
    Yi = np.linalg.inv(Yt)
    MVV = sys.operator.apply_M(VV)
    EVY = MVV @ Yi
    L = _inv_chol_t(Yt)
    return RADIUpdate(scale * EVY[:, :w], scale * (VV @ Yi[:, :w]), (EVY @ F).T, VV @ L, MVV @ L, VV)


def _inv_chol_t(Y: np.ndarray) -> np.ndarray:
    """``L⁻ᵀ`` for the Cholesky factor ``Y = L Lᵀ`` of a small symmetric positive definite block."""
    L = sla.cholesky(0.5 * (Y + Y.T), lower=True)
    return sla.solve_triangular(L, np.eye(Y.shape[0]), lower=True).T


@dataclass
class RADIIterate:
    """RADI's state: the feedback, the residual factor ``R`` (``R(X) = R Rᵀ``) and ``M⁻¹R``, the residual history."""

    K: np.ndarray
    R: np.ndarray
    MinvR: np.ndarray
    norm0: float
    guard: StallGuard
    residuals: list = field(default_factory=list)
    steps: int = 0

    @classmethod
    def start(cls, sys, Cp: np.ndarray, K0: np.ndarray, stall_steps: int) -> RADIIterate:
        """The start from ``K0`` with ``R = Cp`` (``R(X0) = λCᵀC`` for ``K0 = 0`` and the Bernoulli feedback)."""
        R = np.array(Cp, dtype=float)
        MinvR = sys.operator.solve_plain_mass(R)  # updated by the recurrence: no further solves with M
        return cls(np.array(K0, dtype=float), R, MinvR, projected_norm(R, np.ones(R.shape[1]), MinvR),
                   StallGuard(stall_steps))

    @classmethod
    def resumed(cls, state: dict, stall_steps: int) -> RADIIterate:
        """The iterate a checkpoint holds."""
        guard = StallGuard(stall_steps, reference=float(state["best"]), reference_step=int(state["best_step"]))
        return cls(state["K"], state["R"], state["MinvR"], float(state["norm0"]), guard,
                   list(state["residuals"]), int(state["steps"]))

    def apply(self, update: RADIUpdate, width: int) -> float:
        """Take the step; returns the new relative residual (projected coordinates)."""
        self.R = self.R + update.dR
        self.MinvR = self.MinvR + update.dMinvR
        self.K = self.K + update.dK
        self.steps += width
        self.residuals.append(projected_norm(self.R, np.ones(self.R.shape[1]), self.MinvR) / self.norm0)
        return self.residuals[-1]

    def state(self) -> dict:
        """The arrays that let a resumed run continue exactly here."""
        return {"K": self.K, "R": self.R, "MinvR": self.MinvR, "norm0": self.norm0, "best": self.guard.reference,
                "best_step": self.guard.reference_step, "residuals": np.array(self.residuals), "steps": self.steps}


def radi(sys, Cp: np.ndarray, K0: np.ndarray, shifts: RADIShifts, store, *, tol: float, maxiter: int,
         state: dict | None = None, run=None, stall_steps: int | None = None) -> RADIIterate:
    """RADI from the feedback ``K0`` with residual factor ``Cp`` (projected, ``√λ ΠCᵀ``), until ``tol`` or ``maxiter``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    Cp : ndarray, (n_v, n_a)
        The projected right-hand side factor.
    K0 : ndarray, (n_r, n_v)
        Zero or the Bernoulli feedback (``R(X0) = λCᵀC``).
    shifts : RADIShifts
        The shifts and their renewal.
    store : FactorStore
        Where the factor's blocks go (kept, sketched, or dropped for the sketch).
    tol : float
        Stop when ``‖R Rᵀ‖ ≤ tol · ‖Cp Cpᵀ‖`` (projected coordinates).
    maxiter : int
        Steps at most (a complex pair counts two).
    state : dict, optional
        A checkpoint's arrays to continue from (``Cp`` and ``K0`` are then not used).
    run : RiccatiRun, optional
        Gets each step's residual (the progress) and saves the checkpoint when one is due and
        when the run stops unconverged.
    stall_steps : int, optional
        Stop when the residual has not improved on its best value for this many steps (default
        ``max(200, 10 · shifts)``: early on the residual is not monotone; with inaccurate solves the
        recurrence stagnates and then grows).

    Returns
    -------
    RADIIterate
        ``K``, the residual factor and the residual history.
    """
    stall_steps = max(200, 10 * shifts.shifts.size) if stall_steps is None else stall_steps
    if state is None:
        it = RADIIterate.start(sys, Cp, K0, stall_steps)
    else:
        it = RADIIterate.resumed(state, stall_steps)
        shifts.restore(state)
    width = it.R.shape[1]
    while it.steps < maxiter:
        if shifts.pass_done:
            shifts.next_pass(it.K, it.R, steps=it.steps, residual=it.residuals[-1] if it.residuals else 1.0)
        V, s = shifts.solve(sys, it.R, transpose=True, K=it.K)
        shifts.solved(s)
        update = radi_step(sys, V, s, width)
        steps = 1 if s.imag == 0 else 2
        store.add(update.block, it.steps + steps, mass=update.mass)
        shifts.recent.append(update.columns)
        res = it.apply(update, shifts.advance(s))
        if run is not None:
            run.report_step(it.steps, res)
        if not np.isfinite(res) or res <= tol:
            break
        stalled = it.guard.stalled(it.steps, res)
        if run is not None and run.save_due():
            run.save("radi", **it.state(), **shifts.state(), **store.sketch_state())
        if stalled:
            log.warning("RADI stagnated: residual %.2e has not improved on %.2e (step %d) for %d steps",
                        res, it.guard.reference, it.guard.reference_step, it.steps - it.guard.reference_step)
            break
    if run is not None and not it.residuals[-1] <= tol:  # stopped unconverged: resumable
        run.save("radi", **it.state(), **shifts.state(), **store.sketch_state())
    return it


def radi_lqr(sys, lam: float, options: RADIOptions, run_options: RunOptions) -> LQRResult:
    """LQR by RADI: the Bernoulli ``K0``, the shifts, :func:`radi`, the certificate.

    ``options.shifts`` ``'cached-hamiltonian'`` (the default) starts with Penzl shifts and after
    each pass takes the projected-Hamiltonian shifts, each replaced by the nearest shift already
    factorised (:mod:`~descriptorlqr.equations.cached_shifts`); ``'penzl'`` cycles the Penzl
    shifts; ``'hamiltonian'`` renews them after each pass, each a new factorisation.  RADI takes
    no user ``K0``: it needs ``R(X0) = λCᵀC``, which holds for ``K0 = 0`` and the Bernoulli
    feedback.  A checkpoint (``factor=False``) is resumed where it stopped, skipping ``K0`` and
    the shifts (``K0_source = 'checkpoint'``).  The arguments are checked by :func:`descriptorlqr.lqr`.
    """
    with RiccatiRun(sys, lam, "radi", run_options, title="RADI", logger=log) as run:
        hist = run.history
        state = run.resumed("radi")
        sketch = None if run.factor.keep else ResidualSketch(sys)
        head = None
        if state is None:
            K, bern = run.initial_feedback()
            p, mode = run.initial_shifts(K, options.shifts)
            head = bern.factor()  # X0 = Z0 Z0ᵀ: the factor's first columns
            if sketch is not None:
                sketch.add(head)
        else:
            K, p, mode = state["K"], state["shifts"], str(state["mode"])
            hist.K0_source, hist.shifts, hist.open_loop_unstable = "checkpoint", p, state["open_loop_unstable"]
            sketch.restore(state)
            run.progress.line(f"resuming RADI from {run.options.checkpoint} after {int(state['steps'])} steps "
                              f"(rel. residual {state['residuals'][-1]:.3e})")

        def dropped(step, held):
            hist.factor_dropped = {"step": step, "bytes": held}

        store = FactorStore(sys, "RADI", run.factor, head=head if run.factor.keep else None, sketch=sketch,
                            on_drop=dropped)
        strategy = {"mode": mode}
        shifts = RADIShifts(sys, p, mode, max_cached=hist.shift_memory.get("fit"), info=strategy,
                            avoid=singular_shifts(hist))
        with run.phase("iteration", record="radi"):
            try:
                it = radi(sys, run.Cp, K, shifts, store, tol=ITERATION_MARGIN * run.options.tol,
                          maxiter=options.maxiter, state=state, run=run)
            except FactorOutgrewMemory as exc:  # the factor outgrew the memory: stop with the history so far
                raise ConvergenceError(str(exc), history=hist) from None
        Z, last = store.factor(), it.residuals[-1]
        rank = sum(b.shape[1] for b in Z) if Z is not None else 0
        hist.steps.append({"residual": last, "kchange": float("nan"), "adi_steps": it.steps, "adi_residual": last,
                           "adi_converged": last <= ITERATION_MARGIN * run.options.tol, "rank": rank,
                           "seconds": hist.timings["radi"], "shifts": len(p), "radi_residuals": it.residuals,
                           "shift_strategy": strategy})
        hist.converged = bool(last <= ITERATION_MARGIN * run.options.tol)
        run.progress.line(f"RADI: {it.steps} steps, rel. residual {last:.3e}, rank {rank}, "
                          f"{hist.timings['radi']:.2f} s")
        recurrence = None if Z is not None else SymmetricFactor(it.R, np.ones(it.R.shape[1]),
                                                                  sys.operator.solve_plain_mass(it.R))
        return run.finish(it.K, Z, sketch=store.sketch, recurrence=recurrence)
