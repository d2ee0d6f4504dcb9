"""Flexible GMRES: the Krylov solver of the semi-implicit time step (its preconditioner: a factorised step matrix)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.linalg import solve_triangular

__all__ = ["fgmres"]


def fgmres(op: Callable, precond: Callable, b: np.ndarray, rtol: float, maxiter: int,
           x0: np.ndarray | None = None) -> tuple[np.ndarray, int, bool]:
    """Flexible GMRES (right preconditioning, no restart) for ``op(x) = b`` from ``x0`` (default 0).

    Classical Gram–Schmidt with one reorthogonalisation.

    Parameters
    ----------
    op : callable
        ``x ↦ A x``.
    precond : callable
        ``v ↦ P⁻¹ v``, an approximate inverse of ``A`` (right preconditioner).
    b : ndarray
        Right-hand side.
    rtol : float
        Relative residual ``‖b − op(x)‖ / ‖b‖`` at which the iteration stops.
    maxiter : int
        Largest number of iterations (the Krylov basis has at most that many vectors).
    x0 : ndarray, optional
        Initial guess.

    Returns
    -------
    x : ndarray
        The approximate solution.
    iterations : int
        Iterations made (0 when ``x0`` already meets ``rtol``).
    converged : bool
        Whether the residual estimate reached ``rtol ‖b‖``.

    Examples
    --------
    >>> A = np.diag([1.0, 2.0, 4.0])
    >>> x, its, ok = fgmres(lambda v: A @ v, lambda v: v, np.ones(3), 1e-12, 10)
    >>> x.round(12).tolist(), its, ok
    ([1.0, 0.5, 0.25], 3, True)
    """
    bnorm = float(np.linalg.norm(b))
    if x0 is None:
        x0, r0 = np.zeros_like(b), b
    else:
        r0 = b - op(x0)
    beta = float(np.linalg.norm(r0))
    if beta <= rtol * bnorm:
        return x0, 0, True
    rtol = rtol * bnorm / beta  # relative to ‖r0‖ below
    V = np.zeros((maxiter + 1, b.size))
    Z = np.zeros((maxiter, b.size))
    H = np.zeros((maxiter + 1, maxiter))
    cs, sn = np.zeros(maxiter), np.zeros(maxiter)
    g = np.zeros(maxiter + 1)
    g[0] = beta
    V[0] = r0 / beta
    k = 0
    for k in range(maxiter):
        Z[k] = precond(V[k])
        w = op(Z[k])
        h = V[:k + 1] @ w
        w -= V[:k + 1].T @ h
        h2 = V[:k + 1] @ w
        w -= V[:k + 1].T @ h2
        h += h2
        hk1 = float(np.linalg.norm(w))
        for i in range(k):  # earlier rotations
            h[i], h[i + 1] = cs[i] * h[i] + sn[i] * h[i + 1], -sn[i] * h[i] + cs[i] * h[i + 1]
        r = np.hypot(h[k], hk1)
        cs[k], sn[k] = (h[k] / r, hk1 / r) if r > 0 else (1.0, 0.0)
        H[:k + 1, k] = h
        H[k, k] = r
        g[k + 1] = -sn[k] * g[k]
        g[k] = cs[k] * g[k]
        if abs(g[k + 1]) <= rtol * beta or hk1 == 0.0:
            break
        V[k + 1] = w / hk1
    m = k + 1
    y = solve_triangular(H[:m, :m], g[:m])
    return x0 + Z[:m].T @ y, m, bool(abs(g[m]) <= rtol * beta or hk1 == 0.0)

