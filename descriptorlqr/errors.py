"""Exception classes.

``ControlArgument`` and ``ControlDimension`` are subclasses of python-control's classes of the
same names (``except control.ControlArgument`` catches them) without importing python-control,
which takes seconds: its ``exception`` module is a standard-library-only file, loaded on its own
under its own name (``control.exception``), so that a later ``import control`` finds it and uses
the same classes (``benchmarks/import_time.py``: a few milliseconds).  Without python-control
the bases are ``TypeError`` and ``ValueError``, as python-control's are.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from types import ModuleType

__all__ = ["ControlArgument", "ControlDimension", "ConvergenceError", "ShiftError", "SolverError", "StabilityError"]


def _python_control_exceptions() -> ModuleType | None:
    """python-control's ``control.exception`` module, loaded without the rest of python-control; ``None`` without it."""
    loaded = sys.modules.get("control.exception")
    if loaded is not None:
        return loaded
    try:
        package = importlib.util.find_spec("control")
    except (ImportError, ValueError):
        return None
    if package is None or not package.submodule_search_locations:
        return None
    path = os.path.join(next(iter(package.submodule_search_locations)), "exception.py")
    spec = importlib.util.spec_from_file_location("control.exception", path)
    if spec is None or not os.path.isfile(path):
        return None
    module = importlib.util.module_from_spec(spec)
    sys.modules["control.exception"] = module
    try:
        spec.loader.exec_module(module)
    except Exception:  # a python-control we do not know: stand alone rather than break the import
        del sys.modules["control.exception"]
        return None
    if not (_subclass(getattr(module, "ControlArgument", None), TypeError)
            and _subclass(getattr(module, "ControlDimension", None), ValueError)):
        del sys.modules["control.exception"]
        return None
    _bind_when_imported(module)
    return module


def _subclass(cls, base: type) -> bool:
    return isinstance(cls, type) and issubclass(cls, base)


class _BindingLoader:
    """The loader of the ``control`` package, which also binds the early ``control.exception`` to it.

    The import system binds a submodule to its package only when it loads it; this one was
    loaded first, so the package's loader binds it once the package has run.
    """

    def __init__(self, loader, exceptions: ModuleType):
        self._loader, self._exceptions = loader, exceptions

    def __getattr__(self, name: str):
        return getattr(self._loader, name)

    def create_module(self, spec):
        return self._loader.create_module(spec)

    def exec_module(self, package: ModuleType) -> None:
        self._loader.exec_module(package)
        package.exception = self._exceptions


class _BindOnImport:
    """A ``sys.meta_path`` finder: finds ``control`` once, with a :class:`_BindingLoader`, then leaves."""

    def __init__(self, exceptions: ModuleType):
        self._exceptions = exceptions

    def find_spec(self, name, path=None, target=None):
        if name != "control":
            return None
        sys.meta_path.remove(self)
        spec = importlib.util.find_spec(name)
        if spec is not None and spec.loader is not None:
            spec.loader = _BindingLoader(spec.loader, self._exceptions)
        return spec


def _bind_when_imported(exceptions: ModuleType) -> None:
    """Make ``control.exception`` an attribute of the ``control`` package, now or when it is imported."""
    if "control" in sys.modules:
        sys.modules["control"].exception = exceptions
    else:
        sys.meta_path.insert(0, _BindOnImport(exceptions))


_PYTHON_CONTROL = _python_control_exceptions()
_ARGUMENT_BASE = TypeError if _PYTHON_CONTROL is None else _PYTHON_CONTROL.ControlArgument
_DIMENSION_BASE = ValueError if _PYTHON_CONTROL is None else _PYTHON_CONTROL.ControlDimension


class ControlArgument(_ARGUMENT_BASE):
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


class ControlDimension(_DIMENSION_BASE):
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
