"""The options of the Riccati solvers as data: a frozen dataclass per concern, each validating its own fields.

The public functions (:func:`~descriptorlqr.lqr`, :func:`~descriptorlqr.lqe`, ...) keep their
python-control-style keywords and turn them into these objects once: :class:`RunOptions` (what
every run shares) and, by :func:`method_options`, the options of the method that runs
(:class:`NewtonOptions`, :class:`RADIOptions`, :class:`DenseOptions`, with :class:`ShiftOptions`).
A keyword keeps its name all the way down (``adi_kchange_tol`` is the field ``adi_kchange_tol``),
and a keyword the chosen method would not use is refused by name.  The names of the choices are
in :mod:`descriptorlqr.choices`, which the command line reads too.
"""

from __future__ import annotations

import dataclasses
import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..choices import ADI_TOLERANCES, DEFAULT_SHIFTS, DENSE_SOLVERS, METHODS, ON_FAILURE, SHIFT_STRATEGIES
from ..errors import ControlArgument
from ..validation import complex_points, flag, positive, positive_integer

__all__ = ["ShiftOptions", "NewtonOptions", "RADIOptions", "DenseOptions", "RunOptions", "method_options",
           "method_keywords", "DEFAULT_MAXITER", "DEFAULT_NUM_SHIFTS"]

#: Steps at most when ``maxiter`` is not given: Newton steps, RADI steps (a complex pair counts two).
DEFAULT_MAXITER = {"newton-adi": 30, "radi": 3000}
#: Shifts a strategy computes at most (fewer where the factorisation cache cannot hold them).
DEFAULT_NUM_SHIFTS = 20


def _set(obj, name: str, value) -> None:
    """Store a validated value on a frozen dataclass (in ``__post_init__``)."""
    object.__setattr__(obj, name, value)


@dataclass(frozen=True)
class ShiftOptions:
    """Where the shifts of an iteration come from.

    Attributes
    ----------
    strategy : str
        ``'penzl'``, ``'projection'``, ``'hamiltonian'``, ``'cached-hamiltonian'``, or ``'given'``.
    given : tuple of complex
        The shifts of ``strategy='given'`` (open left half-plane).
    num_shifts : int
        Shifts a strategy computes at most (fewer where the factorisation cache cannot hold them).

    Example
    -------
    >>> ShiftOptions.of("radi").strategy, ShiftOptions.of("newton-adi", [-1.0, -2 + 1j]).strategy
    ('cached-hamiltonian', 'given')
    """

    strategy: str
    given: tuple = ()
    num_shifts: int = DEFAULT_NUM_SHIFTS

    @classmethod
    def of(cls, method: str, shifts="auto", num_shifts: int | None = None) -> ShiftOptions:
        """The shift options of ``method`` from the keywords ``shifts`` and ``num_shifts``."""
        if isinstance(shifts, str):
            known = SHIFT_STRATEGIES[method]
            if shifts != "auto" and shifts not in known:
                raise ControlArgument(f"shifts={shifts!r} is not a strategy of method={method!r} (it knows "
                                      f"{('auto', *known)} or an array of shifts)")
            strategy = DEFAULT_SHIFTS[method] if shifts == "auto" else shifts
            return cls(strategy, num_shifts=DEFAULT_NUM_SHIFTS if num_shifts is None else num_shifts)
        if num_shifts is not None:
            raise ControlArgument("num_shifts sets how many shifts a strategy computes: it is not used with given "
                                  "shifts")
        try:
            p = np.asarray(shifts, dtype=complex).ravel()
        except (TypeError, ValueError):
            raise ControlArgument(f"shifts must be a strategy name or complex numbers, got {shifts!r}") from None
        return cls("given", tuple(complex(z) for z in p))

    def __post_init__(self):
        _set(self, "num_shifts", positive_integer("num_shifts", self.num_shifts))
        if self.strategy == "given":
            p = np.asarray(self.given, dtype=complex)
            if p.size == 0 or not np.all(np.isfinite(p)) or np.any(p.real >= 0):
                raise ControlArgument(f"shifts must be finite and in the open left half-plane, got {p}")
        elif self.strategy not in {s for known in SHIFT_STRATEGIES.values() for s in known}:
            raise ControlArgument(f"unknown shift strategy {self.strategy!r}")

    @property
    def values(self) -> np.ndarray:
        """The given shifts as a complex array (empty for a strategy)."""
        return np.array(self.given, dtype=complex)


@dataclass(frozen=True)
class NewtonOptions:
    """Newton–Kleinman–ADI (:func:`~descriptorlqr.equations.newton.newton_adi`).

    Attributes
    ----------
    shifts : ShiftOptions
        The ADI shifts (``'penzl'``: once for the initial closed loop; ``'projection'``: renewed
        each Newton step; or given).
    maxiter : int
        Newton steps at most.
    kchange_tol : float or None
        Also stop when the relative change of ``K`` is below this (the paper's rule).
    line_search : bool or None
        Exact line search on each step; ``None``: on for the forcing rules, off for a fixed ``adi_tol``.
    adi_tol : float or str
        The inner ADI's tolerance: a number in (0, 1), ``'exact'`` or a forcing rule
        (:data:`~descriptorlqr.choices.FORCING_RULES`).
    adi_maxiter : int
        ADI steps per Newton step at most.
    adi_kchange_tol : float or None
        Also stop each ADI when the relative change of its accumulated ``K`` is below this.

    Example
    -------
    >>> NewtonOptions(ShiftOptions.of("newton-adi"), adi_tol="exact").inexact
    False
    """

    shifts: ShiftOptions
    maxiter: int = DEFAULT_MAXITER["newton-adi"]
    kchange_tol: float | None = None
    line_search: bool | None = None
    adi_tol: float | str = "quadratic"
    adi_maxiter: int = 2000
    adi_kchange_tol: float | None = None

    def __post_init__(self):
        _set(self, "maxiter", positive_integer("maxiter", self.maxiter))
        _set(self, "adi_maxiter", positive_integer("adi_maxiter", self.adi_maxiter))
        for name in ("kchange_tol", "adi_kchange_tol"):
            if getattr(self, name) is not None:
                _set(self, name, positive(name, getattr(self, name)))
        _set(self, "line_search", flag("line_search", self.line_search, optional=True))
        if isinstance(self.adi_tol, str):
            if self.adi_tol not in ADI_TOLERANCES:
                raise ControlArgument(f"adi_tol must be a number in (0, 1) or one of {list(ADI_TOLERANCES)}, "
                                      f"got {self.adi_tol!r}")
        elif isinstance(self.adi_tol, bool | np.bool_) or not isinstance(self.adi_tol, numbers.Real) \
                or not 0 < self.adi_tol < 1:
            raise ControlArgument(f"adi_tol must be a number in (0, 1) or one of {list(ADI_TOLERANCES)}, "
                                  f"got {self.adi_tol!r}")

    @property
    def inexact(self) -> bool:
        """Whether the ADI tolerance follows a forcing rule (inexact Newton)."""
        return isinstance(self.adi_tol, str) and self.adi_tol != "exact"


@dataclass(frozen=True)
class RADIOptions:
    """RADI (:func:`~descriptorlqr.equations.radi.radi_lqr`).

    Attributes
    ----------
    shifts : ShiftOptions
        The shifts (``'cached-hamiltonian'``, ``'penzl'``, ``'hamiltonian'`` or given).
    maxiter : int
        RADI steps at most (a complex pair counts two).

    Example
    -------
    >>> RADIOptions(ShiftOptions.of("radi")).maxiter
    3000
    """

    shifts: ShiftOptions
    maxiter: int = DEFAULT_MAXITER["radi"]

    def __post_init__(self):
        _set(self, "maxiter", positive_integer("maxiter", self.maxiter))


@dataclass(frozen=True)
class DenseOptions:
    """The dense method (``control.care`` on the projected model): which CARE solver starts it.

    Attributes
    ----------
    solver : {None, 'slycot', 'scipy'}
        python-control's ``method``: slycot's Schur method, SciPy's, or (``None``) slycot when it
        is installed.  ``lqr(method='slycot')`` and ``lqr(method='scipy')`` set it; the result is
        refined and certified the same way either way.

    Example
    -------
    >>> DenseOptions(solver="scipy")
    DenseOptions(solver='scipy')
    """

    solver: str | None = None

    def __post_init__(self):
        if self.solver not in (None, *DENSE_SOLVERS):
            raise ControlArgument(f"the dense CARE solver must be one of {DENSE_SOLVERS}, got {self.solver!r}")


@dataclass(frozen=True)
class RunOptions:
    """What every Riccati run shares (:class:`~descriptorlqr.equations.run.RiccatiRun` reads it).

    Attributes
    ----------
    tol : float
        Relative residual the certificate must meet, in (0, 1).
    factor : {'auto', True, False}
        Keep the low-rank factor (see :class:`~descriptorlqr.equations.run.FactorPolicy`).
    checkpoint : Path or None
        ``.npz`` file the iterative methods save their state to and resume from.
    progress : bool or None
        Progress bar: ``None`` when someone watches, else always or never.
    verbose : bool
        Print the progress lines instead of the bar.
    on_failure : {'raise', 'warn'}
        What a result that misses ``tol`` does.
    search_shifts : tuple of complex
        Where else the large-scale eigenvalue searches look.

    Example
    -------
    >>> RunOptions(tol=1e-8, verbose=True).verbose
    True
    """

    tol: float = 1e-10
    factor: bool | str = "auto"
    checkpoint: Path | None = None
    progress: bool | None = None
    verbose: bool = False
    on_failure: str = "raise"
    search_shifts: tuple = field(default=())

    def __post_init__(self):
        _set(self, "tol", positive("tol", self.tol, below_one=True))
        if not (isinstance(self.factor, bool | np.bool_) or (isinstance(self.factor, str) and self.factor == "auto")):
            raise ControlArgument(f"factor must be 'auto', True or False, got {self.factor!r}")
        _set(self, "factor", self.factor if isinstance(self.factor, str) else bool(self.factor))
        if self.checkpoint is not None:
            if not isinstance(self.checkpoint, str | os.PathLike) or Path(self.checkpoint).is_dir():
                raise ControlArgument(f"checkpoint must be the path of a file, got {self.checkpoint!r}")
            _set(self, "checkpoint", Path(self.checkpoint))
        _set(self, "progress", flag("progress", self.progress, optional=True))
        _set(self, "verbose", flag("verbose", self.verbose))
        if self.on_failure not in ON_FAILURE:
            raise ControlArgument(f"on_failure must be 'raise' or 'warn', got {self.on_failure!r}")
        _set(self, "search_shifts", complex_points("search_shifts", self.search_shifts))


#: The options class of each method.
METHOD_OPTIONS = {"newton-adi": NewtonOptions, "radi": RADIOptions, "dense": DenseOptions}


def method_keywords(method: str) -> tuple[str, ...]:
    """The keywords of ``lqr`` that only ``method`` (and methods like it) takes.

    Example
    -------
    >>> method_keywords("radi")
    ('maxiter', 'shifts', 'num_shifts')
    """
    names = [f.name for f in dataclasses.fields(METHOD_OPTIONS[method]) if f.name not in ("shifts", "solver")]
    return (*names, "shifts", "num_shifts") if method in SHIFT_STRATEGIES else tuple(names)


def method_options(method: str, *, chosen_by_auto: bool = False, shifts="auto", **keywords):
    """The options of ``method`` from ``lqr``'s method keywords (``None``: the method's default).

    A keyword given (not ``None``, ``shifts`` not ``'auto'``) that ``method`` does not take is
    refused by name, and the message says when ``method='auto'`` chose the method.

    Parameters
    ----------
    method : {'newton-adi', 'radi', 'dense'}
        The method that runs.
    chosen_by_auto : bool
        ``method='auto'`` chose it (for the message).
    shifts : str or array_like
        ``lqr``'s ``shifts``.
    **keywords
        ``lqr``'s other method keywords: ``maxiter``, ``num_shifts``, ``kchange_tol``,
        ``line_search``, ``adi_tol``, ``adi_maxiter``, ``adi_kchange_tol``.

    Returns
    -------
    NewtonOptions, RADIOptions or DenseOptions

    Raises
    ------
    ControlArgument
        If a keyword is not one of ``lqr``'s, is not used by ``method``, or is invalid.

    Example
    -------
    >>> method_options("newton-adi", adi_tol="exact", maxiter=None).adi_tol
    'exact'
    >>> method_options("radi", adi_tol=1e-3)
    Traceback (most recent call last):
    ...
    descriptorlqr.errors.ControlArgument: option(s) ['adi_tol'] are not used by method='radi'
    """
    if method not in METHOD_OPTIONS:
        raise ControlArgument(f"method must be one of {METHODS}, got {method!r}")
    every = {k for m in METHOD_OPTIONS for k in method_keywords(m)} - {"shifts"}
    unknown = set(keywords) - every
    if unknown:
        raise ControlArgument(f"unknown method option(s) {sorted(unknown)}; the methods take {sorted(every)}")
    given = {k: v for k, v in keywords.items() if v is not None}
    if not (isinstance(shifts, str) and shifts == "auto"):
        given["shifts"] = shifts
    foreign = sorted(set(given) - set(method_keywords(method)))
    if foreign:
        chosen = f" (method='auto' chose {method!r} for this system)" if chosen_by_auto else ""
        raise ControlArgument(f"option(s) {foreign} are not used by method={method!r}{chosen}")
    if method == "dense":
        return DenseOptions()
    shift_options = ShiftOptions.of(method, given.pop("shifts", "auto"), given.pop("num_shifts", None))
    return METHOD_OPTIONS[method](shift_options, **given)
