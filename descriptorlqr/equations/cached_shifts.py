"""RADI's default shift policy: projected-Hamiltonian proposals snapped to the factorisations already made.

The first pass uses the Penzl shifts (each one factorisation).  After each pass the projected
Hamiltonian proposes the next shifts (:func:`~descriptorlqr.equations.radi.hamiltonian_shifts`),
and each proposal is replaced by the nearest shift solved with so far
(:func:`~descriptorlqr.equations.shifts.snap_to_cached`), so the factorisations are reused:

- **New factorisations only where they pay.**  A factorisation's cost is measured in solve calls
  (from the solver's operation counts where it reports them, :data:`FLOP_TIME_SCALE`; else timed
  in the first pass); only below :data:`REFACTOR_PAYS` does a proposal farther than
  :data:`CHEAP_SNAP_RADIUS` of its modulus from every cached shift get its own factorisation (up
  to the shifts that fit the cache).
- **A Penzl pass when snapping falls behind.**  A snapped pass whose residual fell per step by
  less than the last Penzl pass did (in log terms, :data:`SNAP_MIN_RATE`) is followed by a whole
  Penzl pass: snapped proposals alone can stagnate (few cached shifts) or fall behind the Penzl
  shifts.
- **After** :data:`MAX_SNAP_FAILURES` **such passes, renewal or Penzl to the end.**  Where a
  factorisation costs at most :data:`RENEW_PAYS` solve calls, each later pass takes the
  Hamiltonian's proposals themselves, a new factorisation each (as ``shifts='hamiltonian'``)
  unless one lies within :data:`RENEW_SNAP_RADIUS` (:data:`WIDE_SNAP_RADIUS` where a
  factorisation costs :data:`WIDE_SNAP_FROM` solve calls or more) of a shift still cached;
  otherwise the run cycles the Penzl shifts.  Fewer steps mean a factor of fewer columns, and
  the certificate's compression costs ``O(n · columns · rank)``, so renewal pays even where the
  iteration alone breaks even.

The measurements behind the constants are in ``docs/benchmarks.md`` ("RADI's shift policy").
"""

from __future__ import annotations

import numpy as np

from .profile import phase_cost, phase_mark
from .shifts import snap_to_cached

__all__ = ["CachedHamiltonian", "REFACTOR_PAYS", "CHEAP_SNAP_RADIUS", "SNAP_MIN_RATE", "MAX_SNAP_FAILURES",
           "RENEW_PAYS", "RENEW_SNAP_RADIUS", "WIDE_SNAP_RADIUS", "WIDE_SNAP_FROM", "FLOP_TIME_SCALE"]

#: A new shift is factorised only where a factorisation costs less than this many solve calls of
#: the iteration: below the measured break-even and below the ratios of levels 1–2, so that
#: timing noise does not flip the choice from run to run.
REFACTOR_PAYS = 1.0
#: Snap radius (relative to the proposal's modulus) where factorisations cost less than that.
CHEAP_SNAP_RADIUS = 0.1
#: A snapped pass must reduce the residual per step by at least this share of the last Penzl
#: pass's log-rate, or the next pass is a Penzl pass.
SNAP_MIN_RATE = 1.0
#: After this many snapped passes that fell behind, snapping gives up (renewal or Penzl to the end).
MAX_SNAP_FAILURES = 2
#: Once snapping has given up, the passes renew their shifts (each a new factorisation) where a
#: factorisation costs at most this many solve calls, and cycle the Penzl shifts where it costs
#: more.  Renewal made the whole runs (RADI and certificate) faster on every level measured, all
#: below this ratio.
RENEW_PAYS = 10.0
#: Renewed proposals within this share of their modulus of a shift still cached (the Penzl shifts
#: and the last pass's) take its factorisation: fewer factorisations for a few more steps.
RENEW_SNAP_RADIUS = 0.3
#: Where a factorisation costs at least :data:`WIDE_SNAP_FROM` solve calls the radius is this:
#: fewer factorisations for more steps pays on the large levels, not where factorisations are cheap.
WIDE_SNAP_RADIUS = 0.6
#: Factorisation cost in solve calls from which renewed proposals snap within :data:`WIDE_SNAP_RADIUS`.
WIDE_SNAP_FROM = 3.5
#: Where the solver counts its operations (PARDISO, MUMPS), a factorisation's cost in solve calls is
#: ``FLOP_TIME_SCALE · factor flops / (substitution flops · columns per call)``, not a timing:
#: the factorisation does about three times more arithmetic per second than the substitutions.
#: Counted, a model takes one path on every machine and every MPI rank; timed, the cost follows
#: the machine's state.  The scale was fitted to PARDISO; MUMPS's count leaves out the analysis
#: each of its factorisations repeats, so a PETSc run factorises more shifts than its timing
#: would ask for.
FLOP_TIME_SCALE = 0.35


class CachedHamiltonian:
    """The shift policy of ``shifts='cached-hamiltonian'`` for one RADI run (see the module docstring).

    Parameters
    ----------
    penzl : ndarray
        The Penzl shifts (normalised): the first pass, and the fallback pass.
    operator : Operator
        Whose counters measure the cost of a factorisation against a solve in the first pass.
    max_cached : int, optional
        Shifts whose factorisations fit the cache: none are added beyond.
    info : dict, optional
        Receives ``factor_solve_ratio`` (and ``factor_solve_ratio_from``: ``'operations'`` or
        ``'timings'``; ``timed_factor_solve_ratio``), ``snap_radius``, ``penzl_passes`` (passes run with the
        Penzl shifts after the first) and, once snapping gives up, ``gave_up_snapping`` and
        ``renewed_from`` (the step from which each pass renews its shifts; absent: Penzl to the end).

    Example
    -------
    >>> policy = CachedHamiltonian(np.array([-1.0, -2.0]), None)
    >>> policy.solved(-1.0)
    >>> policy.next_pass(lambda: np.array([-1.1]), steps=2, residual=0.1)
    array([-1.+0.j])
    """

    def __init__(self, penzl: np.ndarray, operator, max_cached: int | None = None, info: dict | None = None):
        self.penzl = np.asarray(penzl, dtype=complex)
        self.operator, self.max_cached = operator, max_cached
        self.info = {} if info is None else info
        self.info.setdefault("penzl_passes", 0)
        self.used: set[complex] = set()
        self.radius: float | None = None
        self.mark = phase_mark(operator)
        self.penzl_rate = 0.0  # log residual per step of the last Penzl pass (< 0 when converging)
        self.pass_start = (0, 1.0)  # steps and residual when the current pass began
        self.snapped = False  # whether the current pass is a snapped one
        self.failures = 0  # snapped passes that fell behind the Penzl pass before them
        self.ratio = float("inf")  # factorisation / solve call, measured in the first pass
        self.renewing = False  # snapping gave up and factorisations are cheap: new shifts each pass
        self.last = np.zeros(0, dtype=complex)  # the last renewed pass (still cached)

    def solved(self, shift: complex) -> None:
        """Note a shift the iteration solved with (its factorisation is cached)."""
        self.used.update((complex(shift), complex(np.conj(shift))))

    def next_pass(self, propose, *, steps: int, residual: float) -> np.ndarray:
        """The shifts of the next pass; ``propose()`` gives the Hamiltonian's (normalised) proposals."""
        start_steps, start_res = self.pass_start
        rate = np.log(max(residual, np.finfo(float).tiny) / start_res) / max(steps - start_steps, 1)
        self.pass_start = (steps, residual)
        if not self.snapped:
            self.penzl_rate = rate
        elif rate > SNAP_MIN_RATE * self.penzl_rate:  # the snapped pass fell behind the Penzl pass
            self.failures += 1
        if self.renewing:
            return self._renewed(propose)
        if self.failures >= MAX_SNAP_FAILURES and self.ratio <= RENEW_PAYS:
            self.renewing, self.snapped = True, False
            self.info.update(gave_up_snapping=True, renewed_from=int(steps))
            return self._renewed(propose)
        if self.failures >= MAX_SNAP_FAILURES or (self.snapped and rate > SNAP_MIN_RATE * self.penzl_rate):
            self.snapped = False
            self.info["penzl_passes"] += 1
            self.info["gave_up_snapping"] = self.failures >= MAX_SNAP_FAILURES
            return self.penzl
        if self.radius is None:
            self.radius = self._choose_radius()
        full = self.max_cached is not None and len(self.used) >= self.max_cached
        new = snap_to_cached(propose(), list(self.used), np.inf if full else self.radius)
        self.snapped = bool(new.size)
        return new if new.size else self.penzl

    def _renewed(self, propose) -> np.ndarray:
        """The Hamiltonian's proposals, each snapped to a cached shift only when close (Penzl where none)."""
        kept = np.concatenate([self.penzl, self.last])
        radius = WIDE_SNAP_RADIUS if self.ratio >= WIDE_SNAP_FROM else RENEW_SNAP_RADIUS
        new = snap_to_cached(propose(), kept, radius)
        self.last = new if new.size else self.penzl
        return self.last

    def _choose_radius(self) -> float:
        """The snap radius from the first pass's factorisations and solve calls (see :data:`REFACTOR_PAYS`).

        A factorisation's cost in solve calls is counted from the solver's operations where it
        reports them (:data:`FLOP_TIME_SCALE`), else timed in the first pass.
        """
        cost = phase_cost(self.operator, self.mark)
        if cost["factorizations"] and cost["solve_calls"]:
            timed = (cost["factor_seconds"] / cost["factorizations"]) / (cost["solve_seconds"] / cost["solve_calls"])
        else:  # every factorisation of the first pass was cached already
            timed = float("inf")
        counted = self._counted_ratio(cost)
        self.ratio = float(timed if counted is None else counted)
        source = "timings" if counted is None else "operations"
        radius = np.inf if self.ratio >= REFACTOR_PAYS else CHEAP_SNAP_RADIUS
        self.info.update(factor_solve_ratio=self.ratio, factor_solve_ratio_from=source,
                         timed_factor_solve_ratio=float(timed), snap_radius=float(radius))
        return radius

    def _counted_ratio(self, cost: dict) -> float | None:
        """:data:`FLOP_TIME_SCALE` times a factorisation's operations over a solve call's; ``None`` uncounted."""
        if self.operator is None or not cost["solve_calls"]:  # no operator (a bare policy) or no call to divide by
            return None
        factors = self.operator.factor_cost()
        if not factors.factor_flops or not factors.substitution_flops:
            return None
        columns = cost["solved_columns"] / cost["solve_calls"]
        return FLOP_TIME_SCALE * factors.factor_flops / (factors.substitution_flops * columns)

    def state(self) -> dict:
        """Arrays for a checkpoint (:meth:`restore` reads them back)."""
        return {"snap_used": np.array(sorted(self.used, key=lambda z: (z.real, z.imag)), dtype=complex),
                "snap_radius": np.nan if self.radius is None else self.radius, "snap_penzl": self.penzl,
                "snap_penzl_rate": self.penzl_rate, "snap_pass_start": np.array(self.pass_start, dtype=float),
                "snap_snapped": self.snapped, "snap_failures": self.failures, "snap_renewing": self.renewing,
                "snap_last": self.last, "snap_ratio": self.ratio}

    def restore(self, state) -> None:
        """Continue from the arrays of :meth:`state` (a checkpoint without them leaves the policy fresh)."""
        if "snap_used" not in state:
            return
        self.used = {complex(z) for z in state["snap_used"]}
        self.radius = None if np.isnan(state["snap_radius"]) else float(state["snap_radius"])
        self.penzl = np.asarray(state["snap_penzl"], dtype=complex)
        self.penzl_rate = float(state["snap_penzl_rate"])
        self.pass_start = (int(state["snap_pass_start"][0]), float(state["snap_pass_start"][1]))
        self.snapped = bool(state["snap_snapped"])
        self.failures = int(state["snap_failures"])
        self.renewing = bool(state.get("snap_renewing", False))
        self.last = np.asarray(state.get("snap_last", np.zeros(0)), dtype=complex)
        self.ratio = float(state.get("snap_ratio", np.inf))
