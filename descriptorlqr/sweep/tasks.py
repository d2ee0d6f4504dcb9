"""The tasks of a sweep: one row's model and solve (:class:`SweepTask`) and a grid of them (:class:`SweepGrid`).

A task is checked when it is made and named by its :attr:`SweepTask.key`, under which its row
stands in the sweep file; :func:`_task_list` turns what :func:`~descriptorlqr.sweep.run_sweep`
is given into the tasks, each key once.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ..choices import BACKENDS, METHODS
from ..equations.options import METHOD_OPTIONS, method_keywords
from ..flows.catalog import MODELS

#: The keywords only some methods take (:func:`~descriptorlqr.equations.options.method_keywords`).
METHOD_KEYWORDS = {method: frozenset(method_keywords(method)) for method in METHOD_OPTIONS}
#: ``lqr`` keywords a task may set besides its own fields (JSON scalars, so that a row can be run
#: again from its file).  ``lam``, ``method``, ``tol``, ``backend``, ``progress`` and
#: ``on_failure`` are the task's or the sweep's own; a checkpoint would be shared by every row.
TASK_OPTIONS = frozenset({"factor"}).union(*METHOD_KEYWORDS.values())


def _num(x: float) -> str:
    """``x`` as short as it reads back exactly (``300``, ``1e-10``, ``0.1``)."""
    short = f"{x:g}"
    return short if float(short) == x else repr(float(x))


def _positive(name: str, value, *, below_one: bool = False) -> float:
    ok = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value) and value > 0
    if not ok or (below_one and value >= 1):
        what = "a number in (0, 1)" if below_one else "a positive finite number"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return float(value)


def _integer(name: str, value, minimum: int, hint: str = "") -> int:
    """``value`` as an int if it is an integer (not a bool) ``>= minimum``; the error names ``name``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}{hint}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class SweepTask:
    """One row of a sweep: a flow model and the LQR solve on it.

    Parameters
    ----------
    level : int
        Refinement level (``≥ 0``).
    Re : float
        Reynolds number.
    lam : float
        Output weight ``λ`` of ``lqr``.
    method : {'radi', 'newton-adi', 'dense', 'auto'}
        The ``lqr`` method.
    tol : float
        Relative Riccati residual tolerance in (0, 1).
    model : str
        A model of :data:`~descriptorlqr.flows.catalog.MODELS` (``'von-karman'``, ``'cylinder'``).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver of the model.
    options : mapping
        Further ``lqr`` keywords (:data:`TASK_OPTIONS`: ``maxiter``, ``shifts``, ``factor`` and the
        method options such as ``adi_tol`` or ``kchange_tol``), JSON scalars; kept sorted by name.

    Raises
    ------
    ValueError
        For an argument out of range, an unknown model, method or backend, or an option that is not
        in :data:`TASK_OPTIONS` or not a JSON scalar (the message names it).

    Examples
    --------
    >>> task = SweepTask(level=1, Re=300, options={"adi_tol": "exact"}, method="newton-adi")
    >>> task.key
    "von-karman level=1 Re=300 lam=1 newton-adi tol=1e-10 adi_tol='exact'"
    >>> SweepTask.from_params(task.params()) == task
    True
    """

    level: int
    Re: float
    lam: float = 1.0
    method: str = "radi"
    tol: float = 1e-10
    model: str = "von-karman"
    backend: str = "auto"
    options: Mapping[str, Any] | tuple = ()

    def __post_init__(self):
        level = _integer("level", self.level, 0)
        for name, choices in (("model", sorted(MODELS)), ("method", METHODS), ("backend", BACKENDS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {list(choices)}, got {getattr(self, name)!r}")
        try:
            options = dict(self.options)
        except (TypeError, ValueError):
            raise ValueError(f"options must be a mapping of lqr keywords, got {self.options!r}") from None
        unknown = sorted(set(options) - TASK_OPTIONS)
        if unknown:
            raise ValueError(f"option(s) {unknown} are not sweep options; a task takes {sorted(TASK_OPTIONS)}")
        foreign = sorted(set(options) - {"factor"} - METHOD_KEYWORDS.get(self.method, TASK_OPTIONS))
        if self.method != "auto" and foreign:
            raise ValueError(f"option(s) {foreign} are not used by method {self.method!r}")
        for name, value in options.items():
            if not (value is None or isinstance(value, str | bool | int)
                    or (isinstance(value, float) and math.isfinite(value))):
                raise ValueError(f"option {name} must be a string, a finite number, a bool or None, got {value!r}")
        for name, value in (("level", level), ("Re", _positive("Re", self.Re)),
                            ("lam", _positive("lam", self.lam)), ("tol", _positive("tol", self.tol, below_one=True)),
                            ("options", tuple(sorted(options.items())))):
            object.__setattr__(self, name, value)

    @property
    def key(self) -> str:
        """The row's name in the sweep file: every field, numbers as short as they read back exactly."""
        parts = [self.model, f"level={self.level}", f"Re={_num(self.Re)}", f"lam={_num(self.lam)}", self.method,
                 f"tol={_num(self.tol)}"]
        if self.backend != "auto":
            parts.append(f"backend={self.backend}")
        parts += [f"{k}={_num(v) if isinstance(v, float) else repr(v)}" for k, v in self.options]
        return " ".join(parts)

    def params(self) -> dict:
        """The fields as a JSON-able dict (``options`` a dict), as a row stores them.

        Returns
        -------
        dict
            ``model``, ``level``, ``Re``, ``lam``, ``method``, ``tol``, ``backend``, ``options``.

        Examples
        --------
        >>> SweepTask(level=0, Re=100).params()["Re"]
        100.0
        """
        return {"model": self.model, "level": self.level, "Re": self.Re, "lam": self.lam, "method": self.method,
                "tol": self.tol, "backend": self.backend, "options": dict(self.options)}

    @classmethod
    def from_params(cls, params: Mapping) -> SweepTask:
        """The task of a row's ``params`` (the inverse of :meth:`params`).

        Parameters
        ----------
        params : mapping
            The fields, as :meth:`params` returns them.

        Returns
        -------
        SweepTask
            The task.

        Raises
        ------
        ValueError
            If a field is out of range (as the constructor).
        TypeError
            If a field is missing or unknown.

        Examples
        --------
        >>> SweepTask.from_params({"level": 0, "Re": 60.0}).key
        'von-karman level=0 Re=60 lam=1 radi tol=1e-10'
        """
        return cls(**params)


def _values(name: str, values) -> tuple:
    if isinstance(values, str | bytes) or not isinstance(values, Iterable):
        raise ValueError(f"{name} must be a sequence of values, got {values!r}")
    values = tuple(values)
    if not values:
        raise ValueError(f"{name} is empty: a sweep needs at least one value of each of levels, re, lams and methods")
    return values


@dataclass(frozen=True)
class SweepGrid:
    """The Cartesian product ``levels × re × lams × methods`` with settings shared by its rows.

    Parameters
    ----------
    levels : sequence of int
        Refinement levels.
    re : sequence of float
        Reynolds numbers.
    lams : sequence of float
        Output weights ``λ``.
    methods : sequence of str
        ``lqr`` methods.
    tol, model, backend, options
        As in :class:`SweepTask`, for every row.

    Raises
    ------
    ValueError
        If a sequence is empty or not a sequence (the message names it); a bad value is refused by
        :meth:`tasks`.

    Examples
    --------
    >>> grid = SweepGrid(levels=[1], re=[100, 300], lams=[1, 2])
    >>> [t.key for t in grid.tasks()][:2]
    ['von-karman level=1 Re=100 lam=1 radi tol=1e-10', 'von-karman level=1 Re=100 lam=2 radi tol=1e-10']
    """

    levels: Sequence[int]
    re: Sequence[float]
    lams: Sequence[float] = (1.0,)
    methods: Sequence[str] = ("radi",)
    tol: float = 1e-10
    model: str = "von-karman"
    backend: str = "auto"
    options: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        for name in ("levels", "re", "lams", "methods"):
            object.__setattr__(self, name, _values(name, getattr(self, name)))
        object.__setattr__(self, "options", dict(self.options))

    def tasks(self) -> list[SweepTask]:
        """The rows, levels outermost, then Re, λ and method.

        Returns
        -------
        list of SweepTask
            One task per combination.

        Raises
        ------
        ValueError
            For a value out of range (as :class:`SweepTask`).

        Examples
        --------
        >>> len(SweepGrid(levels=[1, 2], re=[100, 300, 500]).tasks())
        6
        """
        return [SweepTask(level=level, Re=Re, lam=lam, method=method, tol=self.tol, model=self.model,
                          backend=self.backend, options=self.options)
                for level in self.levels for Re in self.re for lam in self.lams for method in self.methods]

    def describe(self) -> dict:
        """The grid as a JSON-able dict (recorded in the sweep file).

        Returns
        -------
        dict
            The fields, sequences as lists.

        Examples
        --------
        >>> SweepGrid(levels=[0], re=[60]).describe()["re"]
        [60]
        """
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return {name: list(v) if isinstance(v, tuple) else v for name, v in values.items()}



def _task_list(tasks) -> list[SweepTask]:
    """The tasks, each key once (first occurrence kept), checked."""
    if isinstance(tasks, SweepGrid):
        tasks = tasks.tasks()
    if isinstance(tasks, str | bytes) or not isinstance(tasks, Iterable):
        raise ValueError(f"tasks must be a SweepGrid or SweepTasks, got {tasks!r}")
    unique = {}
    for task in tasks:
        if not isinstance(task, SweepTask):
            raise ValueError(f"tasks must be a SweepGrid or SweepTasks, got an item {task!r}")
        unique.setdefault(task.key, task)
    if not unique:
        raise ValueError("tasks is empty: a sweep needs at least one task")
    return list(unique.values())

