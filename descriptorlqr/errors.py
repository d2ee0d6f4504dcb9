"""Exception classes.

``ControlArgument`` and ``ControlDimension`` have the meaning and the base classes (``TypeError``,
``ValueError``) of python-control's classes of the same names, but are not subclasses of them:
importing python-control takes seconds, and only the dense methods need it.
"""

from __future__ import annotations

__all__ = ["ControlArgument", "ControlDimension", "ConvergenceError", "ShiftError", "SolverError", "StabilityError"]


class ControlArgument(TypeError):
    """An argument is invalid; the message names it (as python-control's ``ControlArgument``)."""


class ControlDimension(ValueError):
    """Matrix dimensions do not fit; the message names the matrix (as python-control's ``ControlDimension``)."""


class SolverError(RuntimeError):
    """A sparse factorisation or solve failed (e.g. a singular saddle-point matrix)."""


class ShiftError(SolverError):
    """A shifted solve is inaccurate because the factorised matrix is (nearly) singular at this shift.

    Attributes
    ----------
    shift : complex
        The shift ``q`` of the factorised matrix ``A + qM`` (or ``Aᵀ + qM``).
    """

    def __init__(self, message: str, shift: complex):
        super().__init__(message)
        self.shift = shift


class StabilityError(ControlArgument):
    """A feedback that was required to stabilise the system does not, or none can (not stabilisable).

    Attributes
    ----------
    history : object or None
        The history of the run that produced the feedback, where there is one.
    result : object or None
        The result that failed the check.
    """

    def __init__(self, message: str, history=None, result=None):
        super().__init__(message)
        self.history = history
        self.result = result


class ConvergenceError(RuntimeError):
    """An iteration did not reach its tolerance.

    Attributes
    ----------
    history : object
        The iteration history up to the failure (residuals, steps, timings).
    result : object or None
        The last iterate, where one exists (e.g. the last feedback ``K``).
    """

    def __init__(self, message: str, history=None, result=None):
        super().__init__(message)
        self.history = history
        self.result = result
