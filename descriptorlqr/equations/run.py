"""What every Riccati run shares, so that the drivers keep only their algorithm.

A :class:`RiccatiRun` owns one run's progress (bar and log lines), its history and profile, the
initial feedback ``K0`` and the first shifts, the checkpoint file, the factor policy
(:class:`FactorPolicy`: ``factor=`` interpreted in one place, carried out by
:class:`FactorStore`), and the certified end (:func:`~descriptorlqr.equations.certify.finish_lqr`).
Newton–Kleinman, RADI and the dense method each make one and call it; their algorithms never
read the keyword options.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import time
from dataclasses import dataclass

import numpy as np

from ..checkpoint import save_checkpoint
from ..errors import ControlArgument, StabilityError
from ..progress import Progress, residual_digits
from ..spectrum import check_shifts, closed_loop_spectrum
from .bernoulli import bernoulli_feedback
from .certify import ResidualSketch, finish_lqr
from .iteration import FactorMemoryGuard, FactorOutgrewMemory, load_checkpoint
from .options import RunOptions, ShiftOptions
from .profile import phase_mark, record_phase
from .results import LQRHistory, LQRResult
from .shifts import keep_away, normalize_shifts, penzl_shifts

__all__ = ["RiccatiRun", "FactorPolicy", "FactorStore", "singular_shifts", "CACHE_FILL", "CHECKPOINT_SECONDS"]

log = logging.getLogger(__name__)

#: Share of the cache budget a shift cycle is sized to fill: the factorisations the eigenvalue
#: searches and the closed-loop check make besides the cycle's need the rest.
CACHE_FILL = 0.9
#: An iteration with a checkpoint file saves its state at most this often (and when it stops unconverged).
CHECKPOINT_SECONDS = 60.0


@dataclass(frozen=True)
class FactorPolicy:
    """What a run does with the low-rank factor ``Z`` of its solution: the meaning of ``factor=``.

    Attributes
    ----------
    keep : bool
        The factor is kept from the start: returned as ``S`` and certified from it.
    may_drop : bool
        It is given up for the sketch estimate when it outgrows the memory guard
        (RADI's ``factor='auto'`` without a checkpoint); otherwise a full factor stops the run.

    Example
    -------
    >>> FactorPolicy.of("auto", "radi", checkpoint=None), FactorPolicy.of("auto", "newton-adi", checkpoint=None)
    (FactorPolicy(keep=True, may_drop=True), FactorPolicy(keep=True, may_drop=False))
    """

    keep: bool
    may_drop: bool = False

    @classmethod
    def of(cls, factor: bool | str, method: str, checkpoint) -> FactorPolicy:
        """The policy of ``factor`` for ``method`` (``'auto'`` is ``True``, except that RADI may drop it).

        A RADI checkpoint holds ``K`` and the residual factor only, so ``factor='auto'`` keeps no
        factor with one, and ``factor=True`` is refused.
        """
        if method != "radi":
            return cls(keep=factor is not False)
        if checkpoint is not None and factor is True:
            raise ControlArgument("a RADI checkpoint keeps K and the residual factor only: pass factor=False with it")
        auto = factor == "auto" and checkpoint is None
        return cls(keep=auto or factor is True, may_drop=auto)


class FactorStore:
    """The column blocks of a factor ``X = Σ Z_j Z_jᵀ`` as an iteration makes them, kept as a policy says.

    Kept blocks are counted against the memory (:class:`~descriptorlqr.equations.iteration.FactorMemoryGuard`);
    without a kept factor every block goes to the sketch instead.  Where the policy may drop the
    factor, the first block past the guard hands ``head`` and every block to a new sketch, and
    the run goes on without them (``on_drop(step, bytes)`` is told).

    Parameters
    ----------
    sys : DescriptorSystem
        The system (the sketch's probes are made on it).
    what : str
        The iteration's name, for the memory guard's message.
    policy : FactorPolicy
        Keep, drop or never keep.
    head : ndarray, optional
        Columns the factor starts with (the Bernoulli factor).
    sketch : ResidualSketch, optional
        The sketch of a factor that is not kept (made here when needed and not given).
    on_drop : callable, optional
        Called as ``on_drop(step, bytes)`` when the factor is given up.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> store = FactorStore(random_ode(10, seed=0), "ADI", FactorPolicy(keep=True))
    >>> store.add(np.ones((10, 2)), steps=1)
    >>> len(store.factor()), store.sketch is None
    (1, True)
    """

    def __init__(self, sys, what: str, policy: FactorPolicy, *, head: np.ndarray | None = None, sketch=None,
                 on_drop=None):
        self._sys, self.policy, self.head, self.on_drop = sys, policy, head, on_drop
        self.kept = policy.keep
        self.blocks: list[np.ndarray] = []
        self.sketch = sketch if sketch is not None or policy.keep else ResidualSketch(sys)
        held = 0 if head is None else head.nbytes
        self.memory = FactorMemoryGuard(what, keep=policy.keep, held=held, auto=policy.may_drop)

    def add(self, block: np.ndarray, steps: int, mass: np.ndarray | None = None) -> None:
        """Add the columns ``block`` (``mass`` is ``M block`` if the caller has it) after ``steps`` steps."""
        if self.kept:
            self.blocks.append(block)
            try:
                self.memory.add(block, steps)
            except FactorOutgrewMemory:
                if not self.policy.may_drop:
                    raise
                self._drop(steps)
                return
        if self.sketch is not None:
            self.sketch.add(block, mass)

    def _drop(self, steps: int) -> None:
        log.warning("step %d: the factor holds %.2f GiB, more than %.0f %% of the memory available at the start; "
                    "going on without it (factor='auto'), the certificate will be the sketch estimate",
                    steps, self.memory.held / 2**30, 100 * self.memory.share)
        if self.on_drop is not None:
            self.on_drop(steps, self.memory.held)
        self.sketch = ResidualSketch(self._sys)
        for b in ([] if self.head is None else [self.head]) + self.blocks:
            self.sketch.add(b)
        self.blocks.clear()
        self.kept = False

    def sketch_state(self) -> dict:
        """The sketch's arrays for a checkpoint (none without a sketch)."""
        return {} if self.sketch is None else self.sketch.state()

    def factor(self) -> list[np.ndarray] | None:
        """The factor's blocks (``head`` first), or ``None`` when none is kept."""
        if not self.kept:
            return None
        return ([] if self.head is None else [np.asarray(self.head, dtype=float)]) + self.blocks


def singular_shifts(hist: LQRHistory) -> np.ndarray:
    """Shifts ``q`` where ``Aᵀ + qM`` is singular, as far as known: ``−λ`` for the open-loop unstable ``λ``."""
    lam = np.asarray(hist.open_loop_unstable, dtype=complex)
    return -np.concatenate([lam, lam.conj()])


#: Newton–ADI's ``K0`` (systems analysed densely) also moves the stable eigenvalues with
#: ``|Re λ| ≤ NEWTON_CLEARANCE · τ`` (``τ = ‖A‖₁/‖M‖₁``): left in ``A − BK0``, they draw ADI
#: shifts next to the points ``−λ`` where ``A + qM`` is singular, and there the feedback solves by
#: Sherman–Morrison–Woodbury lose more digits than their check allows (an ``A`` with eigenvalues
#: ``±1e-7``).  The flows' slowest modes are far outside (level 0: ``τ = 7.9``).
NEWTON_CLEARANCE = 1e-6


class RiccatiRun:
    """One Riccati run's bookkeeping; a context manager (the progress bar closes on exit).

    Parameters
    ----------
    sys : DescriptorSystem
        The system as the solvers see it (weights folded into its outputs and inputs).
    lam : float
        The output weight ``λ`` of ``λ CᵀC``.
    method : str
        ``'newton-adi'``, ``'radi'`` or ``'dense'`` (the history's method and the factor policy).
    options : RunOptions
        Tolerance, factor, checkpoint, progress, verbosity, failure mode, search shifts.
    title : str
        The bar's label and the name in messages (``'RADI'``).
    logger : logging.Logger
        Where the driver's progress lines go.

    Attributes
    ----------
    history : LQRHistory
        The evidence of the run, filled in as it goes.
    factor : FactorPolicy
        What happens to the factor.
    progress : Progress
        The bar and the lines.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> with RiccatiRun(random_ode(10, seed=0), 1.0, "radi", RunOptions(progress=False), title="RADI",
    ...                 logger=log) as run:
    ...     K, _ = run.initial_feedback()
    >>> run.history.K0_source
    'zero'
    """

    def __init__(self, sys, lam: float, method: str, options: RunOptions, *, title: str, logger: logging.Logger):
        self.sys, self.lam, self.options, self.title = sys, float(lam), options, title
        self.history = LQRHistory(method=method, backend=str(getattr(sys.operator, "backend", "")))
        self.factor = FactorPolicy.of(options.factor, method, options.checkpoint)
        self.progress = Progress(title, residual_digits(options.tol), logger=logger, show=options.progress,
                                 verbose=options.verbose, unit="digit")
        self._last_save = self._phase_start = time.perf_counter()
        self._last_line = (0, 1.0, 0.0)  # step, residual and time of the last periodic line
        self._shift_feedback = None  # the feedback whose closed loop the shifts come from, if not K0

    @functools.cached_property
    def Cp(self) -> np.ndarray:
        """``√λ Π Cᵀ``, the projected right-hand side factor (one mass solve, made when first asked for)."""
        return np.sqrt(self.lam) * self.sys.project_dual(self.sys.C.T)

    def __enter__(self) -> RiccatiRun:
        return self

    def __exit__(self, *exc) -> None:
        self.progress.close()

    @contextlib.contextmanager
    def phase(self, label: str, record: str | None = None):
        """Label the bar with ``label``; with ``record``, the phase's cost goes into the history's profile."""
        self.progress.phase(label)
        mark = phase_mark(self.sys.operator)
        self._phase_start = mark.clock
        try:
            yield mark
        finally:
            if record is not None:
                record_phase(self.history, record, self.sys.operator, mark)

    def report_step(self, step: int, residual: float, every: int = 50) -> None:
        """An iteration's step: the bar at its residual's digits; every ``every`` steps a line with the time left."""
        self.progress.update(residual_digits(residual), step=step, residual=f"{residual:.1e}")
        last_step, last_residual, last_time = self._last_line
        if step - last_step < every:
            return
        now = time.perf_counter() - self._phase_start
        rate = np.log(residual / last_residual) / (step - last_step)  # log residual per step, < 0 when converging
        seconds_per_step = (now - last_time) / (step - last_step)
        eta = f", ~{np.log(self.options.tol / residual) / rate * seconds_per_step:.0f} s to go" if rate < 0 else ""
        self._last_line = (step, residual, now)
        self.progress.line(f"{self.title} step {step:5d}: rel. residual {residual:.3e}  {now:.2f} s{eta}")

    # -- the start ---------------------------------------------------------------------------
    def initial_feedback(self, K0: np.ndarray | None = None):
        """``(K, bernoulli_result)``: ``K0`` as given (checked to stabilise), or zero / Bernoulli.

        The choice goes into ``history.K0_source`` (and the unstable eigenvalues into
        ``history.open_loop_unstable``); the Bernoulli result is ``None`` for a given ``K0``.
        """
        hist, sys = self.history, self.sys
        with self.phase("K0", record="initial_feedback"):
            if K0 is not None:
                K = sys.project_dual(K0.T).T  # only the Leray part of K0 acts on ker Gᵀ
                hist.K0_source = "user"
                spec = closed_loop_spectrum(sys, K, shifts=self.options.search_shifts)
                if spec.unstable.size:
                    raise StabilityError(f"K0 does not stabilise the system: closed-loop eigenvalues "
                                         f"{np.round(spec.unstable, 6)} have non-negative real part")
                return K, None
            # RADI starts from R(X0) = λCᵀC: the unshifted equation on the strictly unstable
            # eigenvalues; Newton takes any stabilising K0, also for those on the imaginary axis
            strict = hist.method == "radi"
            tau = abs(float(np.real(sys.operator.anchor_shift(np.float64))))
            # Newton's Lyapunov equations need a stabilising K0, so its closed loop is searched
            # for what the first search missed; RADI does not, and its result's closed loop is
            bern = bernoulli_feedback(sys, search_shifts=self.options.search_shifts, strict=strict,
                                      clearance=0.0 if strict else NEWTON_CLEARANCE * tau, verify=not strict)
            if bern.on_axis:
                # eigenvalues on the imaginary axis stay in A − BK0; the shifts come from a closed
                # loop that moves them too, whose Ritz values are off the axis
                self._shift_feedback = bernoulli_feedback(sys, strict=False).K0
            hist.open_loop_unstable = bern.eigenvalues
            hist.K0_source = ("zero" if not bern.eigenvalues.size else
                              "bernoulli-shifted" if bern.shift else "bernoulli")
            if bern.eigenvalues.size:
                self.progress.line(f"open loop has {bern.eigenvalues.size} unstable eigenvalue(s) "
                                   f"{np.round(bern.eigenvalues, 4)}; K0 from the Bernoulli equation")
        return bern.K0, bern

    def initial_shifts(self, K: np.ndarray, shifts: ShiftOptions) -> tuple[np.ndarray, str]:
        """``(shifts, mode)``: Penzl shifts of ``A − BK`` that fit the cache, or the given ones, off singular points.

        For RADI on a system with eigenvalues on the imaginary axis, which its ``K0`` leaves, the
        Penzl shifts are those of the closed loop with the shifted Bernoulli feedback, which moves them.

        ``mode`` is the strategy, or ``'given'``; the shifts go into ``history.shifts``.
        """
        with self.phase("shifts", record="shifts"):
            if shifts.strategy == "given":
                p, mode = shifts.values, "given"
            else:
                K = K if self._shift_feedback is None else self._shift_feedback
                p, mode = penzl_shifts(self.sys, K=K, num=self._shifts_that_fit(shifts.num_shifts)), shifts.strategy
            p = normalize_shifts(keep_away(p, singular_shifts(self.history)))
        self.history.shifts = p
        return p, mode

    def _shifts_that_fit(self, num_shifts: int) -> int:
        """``num_shifts``, fewer where the factorisations of all shifts would not fit the cache budget.

        A cyclic shift sequence longer than the cache would miss on every solve (LRU evicts exactly
        the factorisation needed next).  One real factorisation measures the unit; a complex pair
        takes two shifts and ``complex_ratio`` units, so ``num`` shifts need about
        ``num · complex_ratio / 2``; the shared analyses of the real and the complex shifts are held besides.
        """
        cost = self.sys.operator.factor_cost()
        unit, reserved = cost.factor_bytes * cost.complex_ratio / 2, 2 * cost.shared_bytes
        fit = int((CACHE_FILL * cost.budget_bytes - reserved) // max(unit, 1))
        num = min(num_shifts, max(2, fit))
        self.history.shift_memory = {"factor_bytes": cost.factor_bytes, "complex_ratio": cost.complex_ratio,
                                     "budget_bytes": cost.budget_bytes, "num_shifts": num, "fit": max(fit, 2)}
        if num < num_shifts:
            log.warning("using %d instead of %d shifts: %d shifts of %.2f GiB each fit the %.1f GiB cache budget",
                        num, num_shifts, fit, unit / 2**30, cost.budget_bytes / 2**30)
        return num

    # -- checkpoints ---------------------------------------------------------------------------
    @functools.cached_property
    def fingerprint(self) -> str:
        """The fingerprint of the system this run solves (weights included), which its checkpoints carry."""
        return self.sys.fingerprint()

    def resumed(self, kind: str) -> dict | None:
        """The arrays of this run's checkpoint file if it exists (checked to fit the system, ``λ`` and ``kind``)."""
        if self.options.checkpoint is None:  # no file: no fingerprint to hash
            return None
        return load_checkpoint(self.options.checkpoint, self.sys, self.lam, kind, self.fingerprint)

    def save_due(self) -> bool:
        """Whether a checkpoint is due (one is written at most every :data:`CHECKPOINT_SECONDS`)."""
        return self.options.checkpoint is not None and time.perf_counter() - self._last_save >= CHECKPOINT_SECONDS

    def save(self, kind: str, **arrays) -> None:
        """Write the checkpoint (no-op without a file): ``arrays``, ``kind``, ``λ`` and the open-loop eigenvalues."""
        if self.options.checkpoint is None:
            return
        save_checkpoint(self.options.checkpoint, kind=kind, lam=self.lam, fingerprint=self.fingerprint,
                        open_loop_unstable=self.history.open_loop_unstable, **arrays)
        self._last_save = time.perf_counter()

    # -- the end ---------------------------------------------------------------------------------
    def finish(self, K: np.ndarray, factor, *, sketch=None, recurrence=None, direct_k: bool = False) -> LQRResult:
        """The certified result (:func:`~descriptorlqr.equations.certify.finish_lqr`), or its error with the history.

        The closed-loop search looks at the mirrored ADI shifts nearest the axis and the search shifts.
        """
        self.progress.phase("certificate")
        shifts = (*check_shifts(self.history.shifts), *self.options.search_shifts)
        return finish_lqr(self.sys, K, factor, self.history, Cp=self.Cp, tol=self.options.tol,
                          on_failure=self.options.on_failure, sketch=sketch, recurrence=recurrence,
                          check_shifts=shifts, what=self.title, direct_k=direct_k)
