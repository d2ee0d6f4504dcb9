"""Steady Navier–Stokes flow by Newton's method with Reynolds-number continuation."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from ..linalg.backends import factorize
from .taylor_hood import TaylorHood

__all__ = ["SteadyState", "solve_steady", "continuation_path"]

log = logging.getLogger(__name__)


@dataclass
class SteadyState:
    """Steady velocity ``w`` and pressure ``chi`` on all DOFs, with the Newton history."""

    w: np.ndarray
    chi: np.ndarray
    Re: float
    residual: float
    history: list = field(default_factory=list)


def continuation_path(Re: float, start: float = 25.0) -> list[float]:
    """Reynolds numbers of the continuation: doubling from ``start``, then steps of 100, up to ``Re``."""
    path, r = [], start
    while r < min(Re, 100.0):
        path.append(r)
        r *= 2
    r = 100.0
    while r < Re:
        path.append(r)
        r += 100.0
    path.append(float(Re))
    return sorted(set(p for p in path if p <= Re))


def solve_steady(th: TaylorHood, dirichlet: np.ndarray, boundary_values: np.ndarray, Re: float, *,
                 tol: float = 1e-10, maxiter: int = 20, backend: str = "auto",
                 path: list[float] | None = None, on_step=None) -> SteadyState:
    """Solve ``(1/Re) S w + (w·∇)w − D chi = 0``, ``Dᵀ w = 0`` with Dirichlet data.

    Parameters
    ----------
    th : TaylorHood
        Bases and constant matrices.
    dirichlet : ndarray of int
        Velocity DOFs with prescribed values.
    boundary_values : ndarray
        Velocity vector on all DOFs whose entries at ``dirichlet`` are the prescribed values.
    Re : float
        Target Reynolds number.
    tol : float
        Stop when the residual's max norm, relative to that of the Stokes initial guess' forcing,
        is below ``tol``.
    path : list of float, optional
        Continuation Reynolds numbers (default :func:`continuation_path`).
    on_step : callable, optional
        Called as ``on_step(Re, iteration, residual)`` after each residual evaluation (progress).

    Raises
    ------
    ConvergenceError
        If Newton's method does not converge at some continuation step (carries the history).
    """
    if not np.isfinite(Re) or Re <= 0:
        raise ValueError(f"Re must be positive and finite, got {Re}")
    nu, npr = th.velocity.N, th.pressure.N
    free = np.setdiff1d(np.arange(nu), dirichlet)
    unknown = np.concatenate([free, nu + np.arange(npr)])
    Dm = th.D
    x = np.zeros(nu + npr)
    x[dirichlet] = boundary_values[dirichlet]

    def residual(x, re, K=None):
        w, chi = x[:nu], x[nu:]
        if K is None:
            K, _ = th.convection_matrices(w)
        mom = th.S @ w / re + K @ w - Dm @ chi
        return np.concatenate([mom, -(Dm.T @ w)])

    # Stokes initial guess at the first Reynolds number
    path = list(path) if path is not None else continuation_path(Re)
    stokes = sp.bmat([[th.S / path[0], -Dm], [-Dm.T, None]], format="csr")
    rhs = -(stokes @ x)
    x[unknown] = factorize(stokes[unknown][:, unknown], backend).solve(rhs[unknown])
    scale = max(np.abs(rhs[unknown]).max(), 1.0)
    history = []
    for re in path:
        for it in range(maxiter + 1):
            K, R = th.convection_matrices(x[:nu])
            F = residual(x, re, K)[unknown]
            res = np.abs(F).max() / scale
            history.append({"Re": re, "iteration": it, "residual": float(res)})
            log.info("steady Newton Re=%g it=%d residual=%.3e", re, it, res)
            if on_step is not None:
                on_step(re, it, res)
            if not np.isfinite(res):
                break
            if res < tol:
                break
            if it == maxiter:
                break
            J = sp.bmat([[th.S / re + K + R, -Dm], [-Dm.T, None]], format="csr")
            x[unknown] -= factorize(J[unknown][:, unknown], backend).solve(F)
        if not res < tol:
            raise ConvergenceError(
                f"steady Newton did not converge at Re={re}: residual {res:.3e} after {it} iterations "
                f"(tol {tol:.1e}); try a finer mesh or smaller continuation steps",
                history=history,
            )
    return SteadyState(w=x[:nu].copy(), chi=x[nu:].copy(), Re=float(Re), residual=float(res), history=history)
