"""Names and default steps of the time-stepping schemes of :func:`descriptorlqr.flows.simulate.simulate`.

A module of its own, without numerical imports, so that the command line can offer them without
importing the simulation (``descriptorlqr --help`` stays fast).
"""

from __future__ import annotations

import math
import numbers

__all__ = ["SCHEMES", "DEFAULT_STEP", "default_step", "run_step"]

#: The time-stepping schemes (the first is the default).
SCHEMES = ("semi-implicit", "imex")

#: Default ``dt`` per scheme.  IMEX: inside the convective step limit of levels 0-1.
#: Semi-implicit: chosen from the accuracy measurement of ``benchmarks/time_stepping.py``
#: (``docs/benchmarks.md``, "Time stepping").
DEFAULT_STEP = {"semi-implicit": 0.02, "imex": 0.01}


def default_step(scheme: str) -> float:
    """The default time step of a scheme.

    Parameters
    ----------
    scheme : {'semi-implicit', 'imex'}
        A name of :data:`SCHEMES`.

    Returns
    -------
    float
        Its default ``dt`` (:data:`DEFAULT_STEP`).

    Raises
    ------
    ValueError
        If ``scheme`` is not a name of :data:`SCHEMES`.

    Examples
    --------
    >>> default_step("imex")
    0.01
    """
    if scheme not in SCHEMES:
        raise ValueError(f"scheme must be one of {', '.join(repr(s) for s in SCHEMES)}, got {scheme!r}")
    return DEFAULT_STEP[scheme]


def run_step(scheme: str, T: float, time_scale: float = 1.0, dt: float | None = None) -> float:
    """The step of a run to ``T``: ``dt`` if given, else the default shortened to end exactly at ``T``.

    Parameters
    ----------
    scheme : {'semi-implicit', 'imex'}
        A name of :data:`SCHEMES`.
    T : float
        The end time.
    time_scale : float
        The flow's time unit (the default step is :func:`default_step` times it).
    dt : float, optional
        The caller's step, returned as it is (:func:`~descriptorlqr.flows.simulate.simulate`
        refuses it when ``T`` is not a whole number of steps).

    Returns
    -------
    float
        ``dt``, or ``T / ceil(T / (default_step(scheme) · time_scale))``; the default itself when
        ``T`` is not a positive finite number (which the simulation then refuses).

    Raises
    ------
    ValueError
        If ``scheme`` is not a name of :data:`SCHEMES`.

    Examples
    --------
    >>> run_step("semi-implicit", 1.0), run_step("semi-implicit", 0.05), run_step("imex", 1.0, dt=0.3)
    (0.02, 0.016666666666666666, 0.3)
    """
    step = default_step(scheme) * time_scale
    if dt is not None:
        return dt
    if isinstance(T, bool) or not (isinstance(T, numbers.Real) and math.isfinite(T) and T > 0):
        return step
    return T / math.ceil(T / step * (1.0 - 1e-12))
