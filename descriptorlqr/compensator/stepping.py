"""How a compensator is stepped in time: the flow's BDF scheme, with the new measurement implicit in the loop.

A compensator ``E s' = A_c s + B_c c``, ``u = C_c s`` is driven by the measurement without the
control's feedthrough, ``c = y − D u``.  It is stepped by the scheme of the flow simulation's
linear part: BDF1 for the first step (and after a change of ``dt``), BDF2 after,

    (1/dt E − A_c) s¹ = E s⁰ / dt + B_c c¹,
    (3/(2dt) E − A_c) sⁿ⁺¹ = E (2sⁿ − ½sⁿ⁻¹) / dt + B_c cⁿ⁺¹,

so the next control is ``uⁿ⁺¹ = aⁿ + H cⁿ⁺¹``: ``aⁿ`` from the compensator's past (one solve;
:meth:`SteppedCompensator.predict`, with the next step's measurement noise), ``H = C_c S⁻¹ B_c``
its direct gain (``n_a`` solves per scheme and step size, kept;
:meth:`~SteppedCompensator.direct_gain`), and :meth:`~SteppedCompensator.observe` takes the new
measurement.  The flow simulation takes the direct part implicitly in its step, as a state
feedback (:class:`~descriptorlqr.flows.simulate.controllers.MeasureAtNewTime`).  For the
full-order observer of a linear plant stepped by the same scheme the separation principle then
holds step by step: the estimation error obeys the scheme applied to ``A − LC``, and the plant
the scheme applied to ``A − BK``, driven by the error.

Why not the simpler loop, the compensator stepped on its own with the measurement of the step
before (implicit Euler driven by ``yⁿ``, as before 2026-12-25): its output injection ``L C`` is
then explicit, and on the DFG cylinder at Re 100 (dt 0.005 s) the loop kept ‖y‖ at half its peak
where the continuous loop decays at rate 1 (``docs/benchmarks.md``, "LQG on the cylinder").
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

__all__ = ["SteppedCompensator"]


class SteppedCompensator(ABC):
    """BDF stepping of ``E s' = A_c s + B_c (y − D u)``, ``u = C_c s``, shared by both compensators.

    Subclasses give the state's size and the four operations below; ``D``, ``noise`` and
    ``seed`` are set by their constructors before :meth:`reset`.

    Examples
    --------
    A loop of one's own that takes the new measurement implicitly (``y = x``, no feedthrough):

    >>> from descriptorlqr.compensator import ReducedCompensator
    >>> comp = ReducedCompensator(-np.eye(1), np.ones((1, 1)), -np.ones((1, 1)))
    >>> x = 1.0
    >>> for _ in range(3):
    ...     H = comp.direct_gain(0.1, first=comp.starting)
    ...     a = comp.predict(0.1)
    ...     x = (x / 0.1 + a[0]) / (1 / 0.1 - H[0, 0])   # implicit Euler of x' = u with u = a + H x
    ...     comp.observe(np.array([x]), a + H[0] * x)
    >>> round(float(x), 4)   # x' = u, ξ' = −ξ + x, u = −ξ: eigenvalues −0.5 ± 0.87i
    0.9488
    """

    D: np.ndarray
    noise: float
    seed: int

    @property
    @abstractmethod
    def order(self) -> int:
        """State dimension of the compensator."""

    @abstractmethod
    def _state_size(self) -> int:
        """Length of the stored state vector."""

    @abstractmethod
    def _apply_E(self, s: np.ndarray) -> np.ndarray:
        """``E s``."""

    @abstractmethod
    def _solve(self, c: float, rhs: np.ndarray) -> np.ndarray:
        """``(c E − A_c)⁻¹ rhs`` (columns; ``c`` is ``1/dt`` or ``3/(2dt)``)."""

    @abstractmethod
    def _input_matrix(self) -> np.ndarray:
        """``B_c``."""

    @abstractmethod
    def _output(self, s: np.ndarray) -> np.ndarray:
        """``C_c s`` (the control of the state ``s``; columns)."""

    def reset(self) -> None:
        """Zero state, restart the noise sequence; the next step is a BDF1 step.

        Examples
        --------
        >>> from descriptorlqr.compensator import ReducedCompensator
        >>> comp = ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2)))
        >>> _ = comp.step(np.ones(3), np.zeros(1), dt=0.1)
        >>> comp.reset()
        >>> comp.xi
        array([0., 0.])
        """
        self._s = np.zeros(self._state_size())
        self._s_old = None  # None: the next step is BDF1
        self._dt = None
        self._pending = None
        self._gains = {}
        self.rng = np.random.default_rng(self.seed)

    def control(self) -> np.ndarray:
        """The control ``u = C_c s`` of the current state.

        Returns
        -------
        ndarray, (n_r,)
            The control.

        Examples
        --------
        >>> from descriptorlqr.compensator import ReducedCompensator
        >>> ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2))).control()
        array([0.])
        """
        return self._output(self._s)

    @property
    def starting(self) -> bool:
        """Whether the next step is a BDF1 step (the first after :meth:`reset`)."""
        return self._s_old is None

    def direct_gain(self, dt: float, *, first: bool = False) -> np.ndarray:
        """``H = C_c S⁻¹ B_c``: the next control's dependence on the next measurement ``c = y − D u``.

        Parameters
        ----------
        dt : float
            The step.
        first : bool
            The gain of a BDF1 step (the first), else of a BDF2 step.

        Returns
        -------
        ndarray, (n_r, n_a)
            ``H``.

        Examples
        --------
        >>> from descriptorlqr.compensator import ReducedCompensator
        >>> comp = ReducedCompensator(-np.eye(1), np.ones((1, 2)), np.ones((1, 1)))
        >>> comp.direct_gain(0.5).round(4), comp.direct_gain(0.5, first=True).round(4)
        (array([[0.25, 0.25]]), array([[0.3333, 0.3333]]))
        """
        return self._gain((1.0 if first else 1.5) / dt)[1]

    def predict(self, dt: float) -> np.ndarray:
        """``aⁿ + H η``: the next control is this plus ``H cⁿ⁺¹`` (:meth:`direct_gain`), ``c = y − D u``.

        Draws the measurement noise ``η`` of the next step; :meth:`observe` must follow.  A step
        after :meth:`reset` or with a new ``dt`` is a BDF1 step.

        Parameters
        ----------
        dt : float
            The step.

        Returns
        -------
        ndarray, (n_r,)
            The next control's part from the past (and the noise).

        Examples
        --------
        >>> from descriptorlqr.compensator import ReducedCompensator
        >>> comp = ReducedCompensator(-np.eye(1), np.ones((1, 2)), np.ones((1, 1)))
        >>> comp.predict(0.5)   # at rest, without noise
        array([0.])
        """
        if dt != self._dt:
            self._s_old, self._dt = None, dt
        if self._s_old is None:
            c, history = 1.0 / dt, self._s / dt
        else:
            c, history = 1.5 / dt, (2.0 * self._s - 0.5 * self._s_old) / dt
        Y, H = self._gain(c)
        base = self._solve(c, self._apply_E(history))
        eta = self.noise * self.rng.standard_normal(H.shape[1]) if self.noise else np.zeros(H.shape[1])
        self._pending = (base, eta, Y)
        return self._output(base) + H @ eta

    def observe(self, y: np.ndarray, u: np.ndarray) -> None:
        """Complete the step of :meth:`predict` with the new measurement ``y`` and the control ``u`` applied.

        Parameters
        ----------
        y : ndarray, (n_a,)
            The measured output at the new time (the noise of :meth:`predict` is added here).
        u : ndarray, (n_r,)
            The control at the new time (its feedthrough ``D u`` is removed from ``y``).

        Raises
        ------
        RuntimeError
            Without a :meth:`predict` before.

        Examples
        --------
        >>> from descriptorlqr.compensator import ReducedCompensator
        >>> comp = ReducedCompensator(-np.eye(1), np.ones((1, 2)), np.ones((1, 1)))
        >>> u = comp.predict(0.5) + comp.direct_gain(0.5, first=True) @ np.ones(2)   # y = (1, 1), D = 0
        >>> comp.observe(np.ones(2), u)
        >>> bool(np.allclose(comp.control(), u))
        True
        """
        if self._pending is None:
            raise RuntimeError("observe() completes the step of predict(dt): call predict first")
        base, eta, Y = self._pending
        c = np.asarray(y, dtype=float) + eta - self.D @ np.asarray(u, dtype=float)
        self._s_old, self._s = self._s, base + Y @ c
        self._pending = None

    def step(self, y: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """One step with ``y`` taken as the measurement at the new time: :meth:`predict`, then :meth:`observe`.

        For a loop of one's own that measures before it steps the plant (one step of delay);
        ``simulate`` takes the new measurement implicitly instead (module docstring).

        Parameters
        ----------
        y : ndarray, (n_a,)
            Measured output (noise added here).
        u : ndarray, (n_r,)
            The control applied (its feedthrough ``D u`` is removed from ``y``).
        dt : float
            Step size.

        Returns
        -------
        ndarray, (n_r,)
            The next control.

        Examples
        --------
        >>> from descriptorlqr.compensator import ReducedCompensator
        >>> comp = ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2)))
        >>> comp.step(np.ones(3), np.zeros(1), dt=0.1).round(4)
        array([0.5455])
        """
        self.predict(dt)
        self.observe(y, u)
        return self.control()

    def _gain(self, c: float) -> tuple[np.ndarray, np.ndarray]:
        """``(Y, H)`` with ``Y = (c E − A_c)⁻¹ B_c``, ``H = C_c Y`` (kept for the last two coefficients)."""
        if c not in self._gains:
            Y = self._solve(c, self._input_matrix())
            self._gains = {**dict(list(self._gains.items())[-1:]), c: (Y, self._output(Y))}
        return self._gains[c]
