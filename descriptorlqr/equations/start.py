"""How both Riccati drivers begin: the initial feedback, and shifts that keep off singular points and fit the cache."""

from __future__ import annotations

import logging

import numpy as np

from ..errors import ControlArgument, StabilityError
from ..spectrum import closed_loop_spectrum
from .bernoulli import bernoulli
from .profile import phase_mark, record_phase
from .shifts import keep_away, normalize_shifts, penzl_shifts

__all__ = ["initial_feedback", "shift_setup", "singular_shifts"]

log = logging.getLogger(__name__)

#: Share of the cache budget a shift cycle is sized to fill: the factorisations the eigenvalue
#: searches and the closed-loop check make besides the cycle's need the rest.
CACHE_FILL = 0.9


def initial_feedback(sys, K0, search_shifts, report, hist):
    """``K0`` as given (checked to stabilise), or zero / Bernoulli; records the choice in ``hist``.

    ``report`` is the run's :class:`~descriptorlqr.progress.Progress`.
    """
    mark = phase_mark(sys.operator)
    bern = None
    report.phase("K0")
    if K0 is None:
        bern = bernoulli(sys, search_shifts=search_shifts)
        K = bern.K0
        hist.open_loop_unstable = bern.eigenvalues
        hist.K0_source = "bernoulli" if bern.eigenvalues.size else "zero"
        if bern.eigenvalues.size:
            report.line(f"open loop has {bern.eigenvalues.size} unstable eigenvalue(s) "
                        f"{np.round(bern.eigenvalues, 4)}; K0 from the Bernoulli equation")
    else:
        K = sys.project_dual(K0.T).T  # only the Leray part of K0 acts on ker Gᵀ
        hist.K0_source = "user"
        spec = closed_loop_spectrum(sys, K, shifts=search_shifts)
        if spec.unstable.size:
            raise StabilityError(f"K0 does not stabilise the system: closed-loop eigenvalues "
                                 f"{np.round(spec.unstable, 6)} have non-negative real part")
    record_phase(hist, "initial_feedback", sys.operator, mark)
    return K, bern


def shift_setup(sys, K, shifts, num_shifts, hist):
    mark = phase_mark(sys.operator)
    if isinstance(shifts, str):
        if shifts not in ("penzl", "projection", "hamiltonian", "cached-hamiltonian"):
            raise ControlArgument("shifts must be 'penzl', 'projection', 'hamiltonian', 'cached-hamiltonian' or an "
                                  f"array, got {shifts!r}")
        p = penzl_shifts(sys, K=K, num=_shifts_that_fit(sys, num_shifts, hist))
        mode = shifts
    else:
        p = np.asarray(shifts, dtype=complex)
        mode = "given"
    p = normalize_shifts(keep_away(p, singular_shifts(hist)))
    hist.shifts = p
    record_phase(hist, "shifts", sys.operator, mark)
    return p, mode


def singular_shifts(hist) -> np.ndarray:
    """Shifts ``q`` where ``Aᵀ + qM`` is singular, as far as known: ``−λ`` for the open-loop unstable ``λ``."""
    lam = np.asarray(hist.open_loop_unstable, dtype=complex)
    return -np.concatenate([lam, lam.conj()])


def _shifts_that_fit(sys, num_shifts: int, hist) -> int:
    """``num_shifts``, reduced so that the factorisations of all shifts fit the cache budget.

    A cyclic shift sequence longer than the cache would miss on every solve (LRU evicts exactly
    the factor needed next).  One real factorisation (at ``q = 0``, which the Ritz values
    need anyway) measures the unit; a complex pair takes two shifts and ``complex_ratio`` units
    (2 where the values double; MUMPS's real form 3.7), so ``num`` shifts need about
    ``num · complex_ratio / 2`` units.  The shared PARDISO analyses of the real and the complex
    shifts (about the same size) are held besides.
    """
    cost = sys.operator.factor_cost()
    unit, reserved = cost.factor_bytes * cost.complex_ratio / 2, 2 * cost.shared_bytes
    fit = int((CACHE_FILL * cost.budget_bytes - reserved) // max(unit, 1))
    num = max(2, min(num_shifts, fit))
    hist.shift_memory = {"factor_bytes": cost.factor_bytes, "complex_ratio": cost.complex_ratio,
                         "budget_bytes": cost.budget_bytes, "num_shifts": num, "fit": max(fit, 2)}
    if num < num_shifts:
        log.warning("using %d instead of %d shifts: %d shifts of %.2f GiB each fit the %.1f GiB cache budget",
                    num, num_shifts, fit, unit / 2**30, cost.budget_bytes / 2**30)
    return num
