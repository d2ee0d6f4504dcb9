"""RADI's default shift policy: projected-Hamiltonian proposals snapped to the factorisations already made.

The first pass uses the Penzl shifts (each one factorisation).  After each pass the projected
Hamiltonian proposes the next shifts (:func:`~descriptorlqr.equations.radi.hamiltonian_shifts`),
and each proposal is replaced by the nearest shift solved with so far
(:func:`~descriptorlqr.equations.shifts.snap_to_cached`), so the factorisations are reused.  Two
guards keep it at least as good as cycling the Penzl shifts:

- **New factorisations only where they pay.**  The first pass measures a factorisation against a
  solve call; only below :data:`REFACTOR_PAYS` does a proposal farther than
  :data:`CHEAP_SNAP_RADIUS` of its modulus from every cached shift get its own factorisation (up
  to the shifts that fit the cache).
- **A Penzl pass when snapping falls behind.**  A snapped pass whose residual fell per step by
  less than the last Penzl pass did (in log terms, :data:`SNAP_MIN_RATE`) is followed by a whole
  Penzl pass, and after :data:`MAX_SNAP_FAILURES` such passes the run cycles the Penzl shifts to
  the end: with the 6 shifts that fit a small cache on level 0, snapped proposals alone
  stagnated at 7.5e-5, and on level 4 (Re 500) they took 469-473 steps against Penzl's 368.
"""

from __future__ import annotations

import numpy as np

from .profile import phase_cost, phase_mark
from .shifts import snap_to_cached

__all__ = ["CachedHamiltonian", "REFACTOR_PAYS", "CHEAP_SNAP_RADIUS", "SNAP_MIN_RATE", "MAX_SNAP_FAILURES"]

#: A new shift is factorised only where a factorisation costs less than this many solve calls of
#: the iteration.  On level 1 (Re 500), where one cost 2.2 solve calls, the proposals snapped to
#: the 20 cached Penzl shifts took 208 steps (108 solve calls, 12 factorisations); a new
#: factorisation beyond 30 % of the shift's modulus from every cached one: 138 steps (74 calls, 31
#: factorisations); beyond 10 %: 127 (67, 48); every proposal its own (``'hamiltonian'``): 120
#: (65, 63).  Each extra factorisation saved at most 1.8 solve calls.  Cyclic Penzl: 316 (183, 12).
#: The threshold sits below that break-even and below the ratios measured on levels 1-2 (1.9-2.4),
#: so that the timing noise of one machine does not flip the choice from run to run.
REFACTOR_PAYS = 1.0
#: Snap radius (relative to the proposal's modulus) where factorisations cost less than that.
CHEAP_SNAP_RADIUS = 0.1
#: A snapped pass must reduce the residual per step by at least this share of the last Penzl
#: pass's log-rate, or the next pass is a Penzl pass.
SNAP_MIN_RATE = 1.0
#: After this many snapped passes that fell behind, the run cycles the Penzl shifts to the end.
#: RADI steps (level 1 at Re 100, 300, 500; level 2 at Re 100, 300, 500; level 4 at Re 500):
#: cyclic Penzl 116, 266, 316; 110, 251, 436; 368.  Snapping with a Penzl pass after each pass
#: below half the Penzl rate: 66, 328, 227; 74, –, 351; 473.  Below the full rate: 74, 277, 253;
#: 74, –, –; 469.  Giving up after two such passes (this rule): 74, 271, 306; 74, 116, 435; 382.
MAX_SNAP_FAILURES = 2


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
        Receives ``factor_solve_ratio``, ``snap_radius`` and ``penzl_passes`` (passes run with the
        Penzl shifts after the first).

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

    def _choose_radius(self) -> float:
        """The snap radius from the first pass's factorisations and solve calls (see :data:`REFACTOR_PAYS`)."""
        cost = phase_cost(self.operator, self.mark)
        if cost["factorizations"] and cost["solve_calls"]:
            ratio = (cost["factor_seconds"] / cost["factorizations"]) / (cost["solve_seconds"] / cost["solve_calls"])
        else:  # every factorisation of the first pass was cached already
            ratio = float("inf")
        radius = np.inf if ratio >= REFACTOR_PAYS else CHEAP_SNAP_RADIUS
        self.info.update(factor_solve_ratio=float(ratio), snap_radius=float(radius))
        return radius

    def state(self) -> dict:
        """Arrays for a checkpoint (:meth:`restore` reads them back)."""
        return {"snap_used": np.array(sorted(self.used, key=lambda z: (z.real, z.imag)), dtype=complex),
                "snap_radius": np.nan if self.radius is None else self.radius, "snap_penzl": self.penzl,
                "snap_penzl_rate": self.penzl_rate, "snap_pass_start": np.array(self.pass_start, dtype=float),
                "snap_snapped": self.snapped, "snap_failures": self.failures}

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
