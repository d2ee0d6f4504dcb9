"""Where the steady flow loses stability: the critical Reynolds number of a flow model (Hopf point)."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from ..errors import ControlArgument, ConvergenceError
from ..spectrum import eigs_near
from .model import FlowModel

__all__ = ["CriticalReynolds", "critical_reynolds", "rightmost_eigenvalue"]

log = logging.getLogger(__name__)


@dataclass
class CriticalReynolds:
    """The critical Reynolds number and the eigenvalue crossing the imaginary axis there.

    Parameters
    ----------
    Re : float
        The critical Reynolds number (where the rightmost finite eigenvalue has real part 0).
    eigenvalue : complex
        The rightmost eigenvalue interpolated to ``Re`` (``Im`` is the Hopf frequency).
    evaluations : list of tuple
        ``(Re, rightmost eigenvalue)`` of every model built.

    Examples
    --------
    >>> CriticalReynolds(48.0, 8.1j, [(40.0, -0.2 + 7.7j), (60.0, 0.4 + 9.6j)]).Re
    48.0
    """

    Re: float
    eigenvalue: complex
    evaluations: list = field(default_factory=list)


def rightmost_eigenvalue(model: FlowModel, k: int = 6) -> complex:
    """The finite eigenvalue with the largest real part among those nearest the model's search shifts.

    Parameters
    ----------
    model : FlowModel
        The flow.
    k : int
        Eigenvalues per search shift.

    Returns
    -------
    complex
        The rightmost of them, with non-negative imaginary part.

    Raises
    ------
    SolverError
        If a shift-and-invert factorisation fails.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> lam = rightmost_eigenvalue(dl.von_karman(level=0, Re=300))
    >>> bool(lam.real > 0 and 3.8 < lam.imag < 4.6)
    True
    """
    lam = eigs_near(model.sys, k=k)
    best = lam[np.argmax(lam.real)]
    return complex(best.real, abs(best.imag))


def critical_reynolds(build: Callable[[float], FlowModel], bracket: tuple[float, float], *, rtol: float = 1e-3,
                      maxiter: int = 12, k: int = 6) -> CriticalReynolds:
    """Critical Reynolds number by regula falsi (Illinois) on the real part of the rightmost eigenvalue.

    Parameters
    ----------
    build : callable
        ``build(Re) -> FlowModel`` (e.g. ``lambda Re: dl.cylinder(level=1, Re=Re)``).
    bracket : tuple of float
        ``(Re_stable, Re_unstable)``: the flow must be stable at the first and unstable at the second.
    rtol : float
        Stop when the bracket is narrower than ``rtol · Re``.
    maxiter : int
        Models built after the two of the bracket.
    k : int
        Eigenvalues per search shift.

    Returns
    -------
    CriticalReynolds
        ``Re``, the crossing eigenvalue and every evaluation.

    Raises
    ------
    ControlArgument
        If the bracket does not change the sign of the rightmost real part, or is not increasing.
    ConvergenceError
        If ``maxiter`` models do not narrow the bracket to ``rtol``.

    Examples
    --------
    The vortex street of the teaching mesh loses stability near Re 291 (five models of about 2 s;
    ``tests/test_model.py`` runs it):

    >>> import descriptorlqr as dl
    >>> crit = critical_reynolds(lambda Re: dl.von_karman(level=0, Re=Re), (200.0, 300.0))  # doctest: +SKIP
    >>> round(crit.Re, 1), round(crit.eigenvalue.imag, 2)  # doctest: +SKIP
    (290.9, 4.2)
    """
    lo, hi = map(float, bracket)
    if not 0 < lo < hi:
        raise ControlArgument(f"bracket must be (Re_stable, Re_unstable) with 0 < Re_stable < Re_unstable, "
                              f"got {bracket}")
    evaluations = []

    def growth(Re: float) -> complex:
        lam = rightmost_eigenvalue(build(Re), k=k)
        evaluations.append((Re, lam))
        log.info("critical_reynolds: Re %.6g, rightmost eigenvalue %.5f%+.5fj", Re, lam.real, lam.imag)
        return lam

    f_lo, f_hi = growth(lo), growth(hi)
    if not (f_lo.real < 0 < f_hi.real):
        raise ControlArgument(f"bracket {bracket} does not bracket the loss of stability: rightmost real parts "
                              f"{f_lo.real:.4g} at Re {lo:g} and {f_hi.real:.4g} at Re {hi:g}")
    side = 0
    for _ in range(maxiter):
        Re = (lo * f_hi.real - hi * f_lo.real) / (f_hi.real - f_lo.real)
        if hi - lo < rtol * Re:
            break
        f = growth(Re)
        if f.real < 0:
            lo, f_lo = Re, f
            if side == -1:
                f_hi = complex(f_hi.real / 2, f_hi.imag)
            side = -1
        else:
            hi, f_hi = Re, f
            if side == 1:
                f_lo = complex(f_lo.real / 2, f_lo.imag)
            side = 1
        if abs(f.real) < 1e-9:
            lo = hi = Re
            break
    else:
        raise ConvergenceError(f"critical_reynolds: bracket ({lo:g}, {hi:g}) after {maxiter} models is wider than "
                               f"rtol {rtol:g}", history=evaluations)
    Re = (lo * f_hi.real - hi * f_lo.real) / (f_hi.real - f_lo.real) if hi > lo else lo
    near = sorted(evaluations, key=lambda e: abs(e[0] - Re))[:2]
    (r0, l0), (r1, l1) = near
    imag = l0.imag + (l1.imag - l0.imag) * (Re - r0) / (r1 - r0) if r1 != r0 else l0.imag
    return CriticalReynolds(float(Re), complex(0.0, imag), evaluations)
