"""Where a Riccati run spends its time: saddle-point solves, factorisations and the rest, per phase.

A run records in ``history.profile``, for each phase of ``history.timings``
(``initial_feedback``, ``shifts``, ``radi``, ``newton`` or ``dense``, ``certificate``,
``closed_loop``), its wall time and what the operator's counters (``operator.stats``) gained in
it: solve calls, solved columns and their seconds, factorisations and their seconds.  The rest
of the wall time, ``other_seconds``, is dense linear algebra, sparse products and Python.  The
*floor* of a phase is ``solve_seconds + factor_seconds``: the time of its solves and
factorisations alone, which only fewer solves or factorisations lower.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

__all__ = ["PhaseMark", "phase_mark", "phase_cost", "record_phase", "profile_floor"]


@dataclass(frozen=True)
class PhaseMark:
    """The clock and the operator's counters when a phase began."""

    clock: float
    solve_calls: int
    solved_columns: int
    solve_seconds: float
    factorizations: int
    factor_seconds: float


def _counters(operator) -> tuple[int, int, float, int, float]:
    """The counters of ``operator.stats.as_dict()`` (the operator interface); zero where it has none."""
    stats = getattr(operator, "stats", None)
    d = stats.as_dict() if stats is not None else {}
    return (int(d.get("solve_calls", 0)), int(d.get("solved_columns", 0)), float(d.get("solve_seconds", 0.0)),
            int(d.get("factorizations", 0)), float(d.get("factor_seconds", 0.0)))


def phase_mark(operator) -> PhaseMark:
    """Start a phase: the time now and the counters of ``operator.stats.as_dict()`` (zero where absent).

    Example
    -------
    >>> import numpy as np
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.5], seed=0)
    >>> mark = phase_mark(sys.operator)
    >>> _ = sys.operator.solve(-1.0, np.ones((20, 1)))
    >>> cost = phase_cost(sys.operator, mark)
    >>> cost["solve_calls"], cost["factorizations"]
    (1, 1)
    """
    return PhaseMark(time.perf_counter(), *_counters(operator))


def phase_cost(operator, mark: PhaseMark) -> dict:
    """What the phase begun at ``mark`` cost: wall seconds, solves, factorisations and the rest.

    Returns
    -------
    dict
        ``seconds``, ``solve_calls``, ``solved_columns``, ``solve_seconds``, ``factorizations``,
        ``factor_seconds`` and ``other_seconds = seconds − solve_seconds − factor_seconds``.
    """
    seconds = time.perf_counter() - mark.clock
    calls, columns, solve_s, facs, factor_s = _counters(operator)
    solve_s, factor_s = solve_s - mark.solve_seconds, factor_s - mark.factor_seconds
    return {"seconds": seconds, "solve_calls": calls - mark.solve_calls,
            "solved_columns": columns - mark.solved_columns, "solve_seconds": solve_s,
            "factorizations": facs - mark.factorizations, "factor_seconds": factor_s,
            "other_seconds": seconds - solve_s - factor_s}


def record_phase(hist, phase: str, operator, mark: PhaseMark) -> None:
    """The cost of the phase begun at ``mark`` into ``hist.profile`` and its wall time into ``hist.timings``."""
    hist.profile[phase] = phase_cost(operator, mark)
    hist.timings[phase] = hist.profile[phase]["seconds"]


def profile_floor(profile: dict) -> dict:
    """Totals over the phases of ``profile`` and the floor ``solve_seconds + factor_seconds``.

    Example
    -------
    >>> profile_floor({"K0": {"seconds": 2.0, "solve_seconds": 1.0, "factor_seconds": 0.5,
    ...                       "solve_calls": 10, "solved_columns": 10, "factorizations": 2}})["floor_seconds"]
    1.5
    """
    keys = ("seconds", "solve_calls", "solved_columns", "solve_seconds", "factorizations", "factor_seconds")
    total = {k: sum(p.get(k, 0) for p in profile.values()) for k in keys}
    total["floor_seconds"] = total["solve_seconds"] + total["factor_seconds"]
    total["other_seconds"] = total["seconds"] - total["floor_seconds"]
    return total
