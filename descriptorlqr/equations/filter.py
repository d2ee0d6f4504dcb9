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

from ..errors import ControlArgument
from ..validation import as_dense, checked_arguments
from .api import lqr
from .results import LQRResult
from .weights import spd_factor

__all__ = ["lqe"]


@checked_arguments
def lqe(sys, Bw: np.ndarray | None = None, qw: float = 1.0, rv: float = 1.0, *, QN=None, RN=None, **kwargs):
    """Observer gain of the index-2 system, in the style of ``control.lqe``.

    The returned tuple also has ``.history`` (that of the dual Riccati solve).

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    Bw : ndarray, (n_v, k), optional
        Process-noise input (default ``sys.B``: disturbances enter like the actuation).
    qw, rv : float
        Process- and measurement-noise intensities (``QN = qw I``, ``RN = rv I``).
    QN : ndarray, (k, k), optional
        Process-noise covariance (SPD), instead of ``qw``: the noise term is ``Bw QN Bwᵀ``.
    RN : ndarray, (n_a, n_a), optional
        Measurement-noise covariance (SPD), instead of ``rv``: ``L = M P Cᵀ RN⁻¹``.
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

    Raises
    ------
    ControlArgument
        If the process noise is given both as ``qw`` and ``QN`` (or the measurement noise as
        ``rv`` and ``RN``), or an argument is invalid (named in the message).
    ControlDimension
        If ``Bw``, ``QN`` or ``RN`` has the wrong shape.
    ConvergenceError
        If the dual Riccati solve misses its tolerance.
    StabilityError
        If the system is not detectable from ``C`` (its dual is not stabilisable).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.3], seed=0)
    >>> L, P, E = lqe(sys, QN=np.diag([1.0, 2.0]), RN=0.1 * np.eye(3))
    >>> L.shape, bool(E.real.max() < 0)
    ((20, 3), True)
    """
    if QN is not None and qw != 1.0:
        raise ControlArgument("give the process noise either as qw or as QN, not both")
    if RN is not None and rv != 1.0:
        raise ControlArgument("give the measurement noise either as rv or as RN, not both")
    if QN is None and RN is None:
        dual = sys.dual(Bw, qw, rv)
        Kd, P, E = res = lqr(dual, lam=1.0, **kwargs)
        return LQRResult(Kd.T / np.sqrt(rv), P, E, res.history)
    Bw = sys.B if Bw is None else as_dense("Bw", Bw, sys.n_v, rows=True)
    if QN is not None:
        Bw = Bw @ spd_factor("QN", QN, Bw.shape[1])  # Bw QN Bwᵀ = (Bw L)(Bw L)ᵀ
    Kd, P, E = res = lqr(sys.dual(Bw), R=RN, **kwargs)  # Kd = RN⁻¹ C P M: L = Kdᵀ
    return LQRResult(Kd.T, P, E, res.history)
