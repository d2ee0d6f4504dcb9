"""Names and default steps of the time-stepping schemes of :func:`descriptorlqr.flows.simulate.simulate`.

A module of its own, without numerical imports, so that the command line can offer them without
importing the simulation (``descriptorlqr --help`` stays fast).
"""

from __future__ import annotations

__all__ = ["SCHEMES", "DEFAULT_STEP", "default_step"]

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
