"""How an output-feedback controller enters the time-stepping loop: ``predict(dt)`` before a step, ``observe`` after.

The loop (:func:`~descriptorlqr.flows.simulate.loop.step_through`) asks the controller for the
next step's control from the past, steps the flow with it (plus the direct part the step matrix
holds, if any), and hands the controller the new measurement ``y = C z`` and control.

* :class:`MeasureAtNewTime` — a compensator of :mod:`descriptorlqr.compensator`, whose next
  control is ``aⁿ + H (yⁿ⁺¹ − D uⁿ⁺¹)``: with ``y = C z`` the control is
  ``uⁿ⁺¹ = ū + G zⁿ⁺¹``, ``G = (I + HD)⁻¹ H C``, ``ū = (I + HD)⁻¹ aⁿ``, and the step matrices
  take ``K = −G`` as they take a state feedback (the BDF1 first step its own ``G``).
* :class:`MeasureFirst` — any object with ``step(y, u, dt) -> u``: it measures the current state
  and sets the control of the next step (one step of delay), as a controller on a real flow that
  measures, computes and then acts.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MeasureAtNewTime", "MeasureFirst"]


class MeasureAtNewTime:
    """A compensator with its next measurement implicit in the flow's step.

    Parameters
    ----------
    compensator : SteppedCompensator
        Has ``direct_gain(dt, first=)``, ``starting``, ``predict(dt)``, ``observe(y, u)`` and the
        feedthrough ``D``.
    C : ndarray or sparse, (n_a, n_v)
        The flow's output matrix (``y = C z`` of the free velocities).
    dt : float
        The step.

    Attributes
    ----------
    direct_first, direct : ndarray, (n_r, n_v)
        ``−G`` of the first (BDF1) step and of the BDF2 steps: the state feedback the step
        matrices take.

    Examples
    --------
    >>> from descriptorlqr.compensator import ReducedCompensator
    >>> comp = ReducedCompensator(-np.eye(1), np.ones((1, 2)), np.ones((1, 1)))
    >>> loop = MeasureAtNewTime(comp, np.eye(2), 0.5)
    >>> loop.direct_first.round(4), loop.direct.round(4)
    (array([[-0.3333, -0.3333]]), array([[-0.25, -0.25]]))
    """

    def __init__(self, compensator, C, dt: float):
        self.compensator = compensator
        self._resolve, directs = {}, {}
        for first in (True, False):
            H = compensator.direct_gain(dt, first=first)
            self._resolve[first] = np.linalg.inv(np.eye(H.shape[0]) + H @ compensator.D)
            directs[first] = -(self._resolve[first] @ np.asarray((C.T @ H.T).T))
        self.direct_first, self.direct = directs[True], directs[False]

    def predict(self, dt: float) -> np.ndarray:
        """``ū = (I + HD)⁻¹ aⁿ``: the next control is ``ū − direct @ zⁿ⁺¹`` (``direct_first`` on the first step)."""
        first = self.compensator.starting
        return self._resolve[first] @ self.compensator.predict(dt)

    def observe(self, y: np.ndarray, u: np.ndarray) -> None:
        """Hand the compensator the new measurement and control."""
        self.compensator.observe(y, u)


class MeasureFirst:
    """A controller with ``step(y, u, dt) -> u``, measuring the current state before each step.

    Parameters
    ----------
    controller : object
        Has ``step(y, u, dt) -> u``.
    y0 : ndarray, (n_a,)
        The output of the initial state.
    ninputs : int
        Number of controls (the initial control is zero).

    Examples
    --------
    >>> class Proportional:
    ...     def step(self, y, u, dt):
    ...         return -0.5 * y[:1]
    >>> MeasureFirst(Proportional(), np.array([2.0]), 1).predict(0.1)
    array([-1.])
    """

    def __init__(self, controller, y0: np.ndarray, ninputs: int):
        self.controller = controller
        self._y, self._u = np.asarray(y0, dtype=float), np.zeros(ninputs)

    def predict(self, dt: float) -> np.ndarray:
        """The controller's next control from the last measurement."""
        return np.asarray(self.controller.step(self._y, self._u, dt), dtype=float)

    def observe(self, y: np.ndarray, u: np.ndarray) -> None:
        """Keep the new measurement and control for the next :meth:`predict`."""
        self._y, self._u = y, u
