"""Steady Navier–Stokes flow by Newton's method with Reynolds-number continuation."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import ConvergenceError
from ..linalg.backends import factorize, solve_once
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
                 path: list[float] | None = None, on_step=None,
                 scales: Callable[[float], tuple[float, float]] | None = None) -> SteadyState:
    """Solve ``ν S w + (w·∇)w − D chi = 0``, ``Dᵀ w = 0`` with Dirichlet data.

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
    scales : callable, optional
        ``scales(Re) -> (ν, s)``: the viscosity and the factor of ``boundary_values`` at a
        Reynolds number (:meth:`~descriptorlqr.flows.builder.FlowSetup.scales`); default
        ``(1 / Re, 1)``.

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
    scales = scales if scales is not None else (lambda re: (1.0 / re, 1.0))
    x = np.zeros(nu + npr)

    def residual(x, nu_re, K):
        w, chi = x[:nu], x[nu:]
        mom = nu_re * (th.S @ w) + K @ w - Dm @ chi
        return np.concatenate([mom, -(Dm.T @ w)])

    # Stokes initial guess at the first Reynolds number
    path = list(path) if path is not None else continuation_path(Re)
    viscosity, data_scale = scales(path[0])
    x[dirichlet] = data_scale * boundary_values[dirichlet]
    stokes = sp.bmat([[viscosity * th.S, -Dm], [-Dm.T, None]], format="csr")
    rhs = -(stokes @ x)
    x[unknown] = solve_once(stokes[unknown][:, unknown], rhs[unknown], backend,
                            what="the Stokes start of the steady solve")
    scale = max(np.abs(rhs[unknown]).max(), 1.0)
    history = []
    for re in path:
        previous_scale = data_scale
        viscosity, data_scale = scales(re)
        x[:nu] *= data_scale / previous_scale  # the similar flow at the new velocity scale: velocity × r,
        x[nu:] *= (data_scale / previous_scale) ** 2  # pressure × r²
        x[dirichlet] = data_scale * boundary_values[dirichlet]
        for it in range(maxiter + 1):
            K, R = th.convection_matrices(x[:nu])
            F = residual(x, viscosity, K)[unknown]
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
            J = sp.bmat([[viscosity * th.S + K + R, -Dm], [-Dm.T, None]], format="csr")
            x[unknown] -= factorize(J[unknown][:, unknown], backend).solve(F)
        if not res < tol:
            raise ConvergenceError(
                f"steady Newton did not converge at Re={re}: residual {res:.3e} after {it} iterations "
                f"(tol {tol:.1e}); try a finer mesh or smaller continuation steps",
                history=history,
            )
    return SteadyState(w=x[:nu].copy(), chi=x[nu:].copy(), Re=float(Re), residual=float(res), history=history)
