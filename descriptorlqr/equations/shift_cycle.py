"""The shifts of an ADI-type iteration in passes: the current one, moved left where its solve fails, renewed.

LR-ADI and RADI walk through their shifts in passes; a complex shift and its conjugate partner
(adjacent) take one solve and two steps.  After each pass the iteration may give new shifts
(projection or Hamiltonian shifts, :meth:`ShiftCycle.renew`).  A shift whose feedback solve
fails (:class:`~descriptorlqr.errors.ShiftError`: the matrix without the feedback is nearly
singular there) is moved left and the solve repeated (:func:`solve_moving_shift`).
"""

from __future__ import annotations

import logging

import numpy as np

from ..errors import ShiftError
from ..operators import feedback_update
from .shifts import move_left, normalize_shifts

__all__ = ["ShiftCycle", "solve_moving_shift", "MAX_SHIFT_MOVES"]

log = logging.getLogger(__name__)

#: A shift whose feedback solve fails is moved left at most this many times before the run stops.
MAX_SHIFT_MOVES = 8


def solve_moving_shift(sys, shifts: np.ndarray, i: int, rhs: np.ndarray, *, transpose: bool, K):
    """``(solve at shifts[i], shifts)``; a shift whose feedback solve fails is moved left and retried.

    The shift and its conjugate partner are moved left by
    :data:`~descriptorlqr.equations.shifts.SHIFT_MOVE` of their modulus (up to
    :data:`MAX_SHIFT_MOVES` times); the returned array holds the moved values.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    shifts : ndarray
        The shifts (normalised).
    i : int
        The shift to solve with.
    rhs : ndarray, (n_v, k)
        The right-hand side.
    transpose : bool
        Solve with ``Aᵀ − KᵀBᵀ + qM`` (else ``A − BK + qM``).
    K : ndarray or None
        The feedback.

    Returns
    -------
    V : ndarray
        The solution.
    shifts : ndarray
        ``shifts``, with ``shifts[i]`` (and its partner) moved if its solve failed.

    Raises
    ------
    ShiftError
        If the solve fails at every moved shift.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(8, seed=0)
    >>> V, p = solve_moving_shift(sys, np.array([-1.0 + 0j]), 0, sys.B, transpose=True, K=None)
    >>> V.shape, p
    ((8, 2), array([-1.+0.j]))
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


class ShiftCycle:
    """Shifts used in passes: :meth:`solve` at the current one, :meth:`advance` past it, :meth:`renew` after a pass.

    Parameters
    ----------
    shifts : array_like
        Stable shifts (normalised here: conjugate pairs adjacent).

    Attributes
    ----------
    shifts : ndarray
        The shifts of the current pass (moved ones included).
    i : int
        Position of the current shift in the pass.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> cycle = ShiftCycle([-1.0, -2.0 + 1.0j])
    >>> V, s = cycle.solve(random_ode(8, seed=0), np.ones((8, 1)), transpose=True, K=None)
    >>> cycle.advance(s), cycle.i, cycle.pass_done
    (1, 1, False)
    """

    def __init__(self, shifts):
        self.shifts = normalize_shifts(np.asarray(shifts, dtype=complex))
        self.i = 0

    @property
    def pass_done(self) -> bool:
        """Whether every shift of the pass has been used."""
        return self.i >= self.shifts.size

    def renew(self, new: np.ndarray | None = None) -> None:
        """Start the next pass, with the shifts ``new`` if they are given and not empty."""
        if new is not None and new.size:
            self.shifts = new
        self.i = 0

    def solve(self, sys, rhs: np.ndarray, *, transpose: bool, K) -> tuple[np.ndarray, complex]:
        """``(V, s)``: the solve at the current shift ``s`` (moved left if its solve failed)."""
        V, self.shifts = solve_moving_shift(sys, self.shifts, self.i, rhs, transpose=transpose, K=K)
        return V, self.shifts[self.i]

    def advance(self, s: complex) -> int:
        """Move past the shift ``s`` just used (a complex pair counts two); the steps it took."""
        width = 1 if s.imag == 0 else 2
        self.i += width
        return width
