"""How far a certified Riccati solution can be from the exact one: a forward-error estimate.

A small residual says that ``X`` solves a nearby equation; how far ``X`` is from the exact
solution depends on the closed-loop Lyapunov operator ``Ω(E) = F̂ E + E F̂ᵀ``,
``F̂ = (Â − B̂K̂)ᵀ``.  To first order ``ΔX = Ω⁻¹(R̂)``, so

    ‖ΔX‖ / ‖X‖  ≲  ‖Ω⁻¹‖ · max(‖R̂‖, rounding floor) / ‖X‖.

``1/‖Ω⁻¹‖`` is ``sep(F̂, −F̂ᵀ)``, at most twice the distance ``δ`` of the closed-loop spectrum
from the imaginary axis (the stable half of the Hamiltonian's spectrum is the closed loop's).
On systems with at most :data:`SEP_DENSE_MAX_STATES` states ``‖Ω⁻¹‖`` is estimated by a few
power steps on ``Ω⁻ᵀΩ⁻¹`` (dense Lyapunov solves, as SLICOT's ``SB02RD`` estimates ``sep``);
on larger ones from ``δ`` of the closed-loop check, ``‖Ω⁻¹‖ ≥ 1/(2δ)``, exact for a normal
closed loop and an underestimate for a non-normal one.  The estimate is for ``X``; ``K = B̂ᵀX̂``
changes by at most ``‖B̂‖ ‖ΔX‖``.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from ..linalg.threads import openblas_all_threads

__all__ = ["forward_error", "SEP_DENSE_MAX_STATES", "SEP_POWER_STEPS"]

#: Systems with at most this many states get the power estimate of ``‖Ω⁻¹‖`` (each step two dense
#: Lyapunov solves, ``O(n³)``); larger ones the estimate from the closed-loop spectrum.
SEP_DENSE_MAX_STATES = 250
#: Power steps on ``Ω⁻ᵀΩ⁻¹`` (the estimate is a lower bound of ``‖Ω⁻¹‖_F`` that a few steps settle
#: to a digit).
SEP_POWER_STEPS = 4


def _inverse_lyapunov_norm(F: np.ndarray, seed: int = 0) -> float:
    """Power estimate of ``‖Ω⁻¹‖_F`` for ``Ω(E) = F E + E Fᵀ`` on symmetric ``E``."""
    rng = np.random.default_rng(seed)
    E = rng.standard_normal(F.shape)
    E = E + E.T
    estimate = 0.0
    for _ in range(SEP_POWER_STEPS):
        E /= np.linalg.norm(E)
        Y = sla.solve_continuous_lyapunov(F, E)        # Ω⁻¹(E)
        estimate = float(np.linalg.norm(Y))
        if not np.isfinite(estimate):
            return float("inf")
        E = sla.solve_continuous_lyapunov(F.T, Y)      # Ω⁻ᵀ(Ω⁻¹(E))
    return estimate


def forward_error(sys, K: np.ndarray, cert, closed_loop: np.ndarray) -> dict:
    """The estimate above, for the history: ``x_error``, ``k_error``, ``inverse_norm``, ``gap``, ``method``.

    Parameters
    ----------
    sys : DescriptorSystem
    K : ndarray, (n_r, n_v)
        The certified feedback.
    cert : Certificate
        Its certificate (residual, floor and norms on the scale of ``‖ĈĈᵀ‖``); no solve is made here.
    closed_loop : ndarray
        Closed-loop eigenvalues found by the closed-loop check (all of them on small systems).

    Returns
    -------
    dict
        ``gap`` is ``δ``; ``inverse_norm`` the estimate of ``‖Ω⁻¹‖``; ``x_error`` and ``k_error``
        the relative forward-error estimates of ``X`` and ``K``; ``method`` ``'power'`` or ``'gap'``.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.5], seed=0)
    >>> sys.lqr(lam=1.0).history.conditioning["x_error"] < 1e-10
    True
    """
    gap = float(-np.max(closed_loop.real)) if closed_loop.size else float("nan")
    if sys.nstates <= SEP_DENSE_MAX_STATES:
        with openblas_all_threads():
            p = sys.projected()
            inverse_norm = _inverse_lyapunov_norm((p.A - p.B @ (K @ p.T)).T)
        method = "power"
    else:
        inverse_norm = 1.0 / (2.0 * gap) if gap > 0 else float("inf")
        method = "gap"
    absolute = max(cert.residual, cert.floor) * cert.reference
    x_error = inverse_norm * absolute / max(cert.x_norm, np.finfo(float).tiny)
    k_error = cert.b_norm * inverse_norm * absolute / max(cert.xb_norm, np.finfo(float).tiny)
    return {"gap": gap, "inverse_norm": float(inverse_norm), "x_error": float(x_error), "k_error": float(k_error),
            "method": method}
