"""Filter Riccati equation (Kalman observer gain) for the index-2 system, by duality.

With process noise entering through ``Bw`` (default ``B``, intensity ``qw``) and measurement
noise of intensity ``rv`` on the ``n_a`` outputs, the filter GARE on ``ker Gᵀ`` is

    A P M + M P Aᵀ + qw Bw Bwᵀ − M P Cᵀ C P M / rv = 0,     L = M P Cᵀ / rv,

and the observer reads ``M x̂' = A x̂ + G p + B u + L (y − C x̂)``, ``Gᵀ x̂ = 0``.  It is the
control GARE of the dual system ``(M, Aᵀ, G, Cᵀ/√rv, √qw Bwᵀ)``, whose saddle-point solves are
the non-transposed ones of the original system, so the same machinery (Bernoulli start,
Newton–ADI or RADI) applies unchanged.
"""

from __future__ import annotations

import numpy as np

from ..validation import checked_arguments
from .api import lqr
from .results import LQRResult

__all__ = ["lqe"]


@checked_arguments
def lqe(sys, Bw: np.ndarray | None = None, qw: float = 1.0, rv: float = 1.0, **kwargs):
    """Observer gain of the index-2 system, in the style of ``control.lqe``.

    Parameters
    ----------
    sys : DescriptorSystem
    Bw : ndarray, (n_v, k), optional
        Process-noise input (default ``sys.B``: disturbances enter like the actuation).
    qw, rv : float
        Process- and measurement-noise intensities (``Q = qw I``, ``R = rv I``).
    **kwargs
        Passed to :func:`~descriptorlqr.lqr` on the dual system (``method``, ``tol``, ...).

    Returns
    -------
    L : ndarray, (n_v, n_a)
        Observer gain (a force: ``Π L = L``).
    P : LowRankFactor
        ``P ≈ P.Z P.Zᵀ``.
    E : ndarray
        Finite eigenvalues of the observer pencil with ``A − L C``, sorted by decreasing real part
        (all of them for small systems, the rightmost found for large ones, as in :func:`~descriptorlqr.lqr`).

    The returned tuple also has ``.history`` (that of the dual Riccati solve).
    """
    dual = sys.dual(Bw, qw, rv)
    Kd, P, E = res = lqr(dual, lam=1.0, **kwargs)
    L = Kd.T / np.sqrt(rv)
    return LQRResult(L, P, E, res.history)
