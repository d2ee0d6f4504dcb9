"""Exception classes.

``ControlArgument`` and ``ControlDimension`` have the meaning and the base classes (``TypeError``,
``ValueError``) of python-control's classes of the same names, but are not subclasses of them:
importing python-control takes seconds, and only the dense methods need it.
"""

from __future__ import annotations

__all__ = ["ControlArgument", "ControlDimension", "ConvergenceError", "ShiftError", "SolverError", "StabilityError"]


class ControlArgument(TypeError):
    """An argument is invalid; the message names it (as python-control's ``ControlArgument``).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> try:
    ...     random_ode(5).lqr(lam=-1.0)
    ... except ControlArgument as exc:
    ...     print(exc)
    lam must be a positive finite number, got -1.0
    """


class ControlDimension(ValueError):
    """Matrix dimensions do not fit; the message names the matrix (as python-control's ``ControlDimension``).

    Examples
    --------
    >>> import numpy as np
    >>> from descriptorlqr.synthetic import random_ode
    >>> try:
    ...     random_ode(5).lqr(K0=np.zeros((1, 5)), method="newton-adi")
    ... except ControlDimension as exc:
    ...     print(exc)
    K0 must have shape (n_r, n_v) = (2, 5), got (1, 5)
    """


class SolverError(RuntimeError):
    """A sparse factorisation or solve failed (e.g. a singular saddle-point matrix).

    Examples
    --------
    The shift-and-invert search factorises ``A − σM``, singular when ``σ`` is an eigenvalue:

    >>> from descriptorlqr.synthetic import far_diagonal_ode
    >>> try:
    ...     far_diagonal_ode(unstable=30.0).eigs(k=2, sigma=30.0)
    ... except SolverError as exc:
    ...     print(str(exc)[:45])
    saddle-point matrix (T, q=-30.0) could not be
    """


class ShiftError(SolverError):
    """A shifted solve is inaccurate because the factorised matrix is (nearly) singular at this shift.

    The Riccati iterations catch it and move the shift; it reaches the caller of the
    saddle-point layer only.

    Parameters
    ----------
    message : str
        What failed.
    shift : complex
        The shift ``q`` of the factorised matrix ``A + qM`` (or ``Aᵀ + qM``), kept as ``.shift``.

    Examples
    --------
    >>> err = ShiftError("the feedback solve does not refine", shift=-0.5)
    >>> isinstance(err, SolverError), err.shift
    (True, -0.5)
    """

    def __init__(self, message: str, shift: complex):
        super().__init__(message)
        self.shift = shift


class StabilityError(ControlArgument):
    """A feedback that was required to stabilise the system does not, or none can (not stabilisable).

    Parameters
    ----------
    message : str
        What is unstable (the message names the eigenvalue).
    history : object, optional
        The history of the run that produced the feedback, where there is one (``.history``).
    result : object, optional
        The result that failed the check (``.result``).

    Examples
    --------
    >>> from descriptorlqr.synthetic import unstabilizable_ode
    >>> try:
    ...     unstabilizable_ode(20, unreachable=0.5).stabilize()
    ... except StabilityError as exc:
    ...     print(str(exc)[:48])
    the unstable eigenvalue 0.5+0j cannot be reached
    """

    def __init__(self, message: str, history=None, result=None):
        super().__init__(message)
        self.history = history
        self.result = result


class ConvergenceError(RuntimeError):
    """An iteration did not reach its tolerance.

    Parameters
    ----------
    message : str
        Which iteration failed and how far it got.
    history : object, optional
        The iteration history up to the failure (residuals, steps, timings), kept as ``.history``.
    result : object, optional
        The last iterate, where one exists (e.g. the last ``LQRResult``), kept as ``.result``.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, seed=0)
    >>> try:
    ...     sys.lyap(sys.C.T, maxiter=2)
    ... except ConvergenceError as exc:
    ...     print(exc.history.converged, exc.result.Z.shape[0])
    False 20
    """

    def __init__(self, message: str, history=None, result=None):
        super().__init__(message)
        self.history = history
        self.result = result
