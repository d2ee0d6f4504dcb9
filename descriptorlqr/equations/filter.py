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

from ..errors import ControlArgument, ControlDimension
from ..validation import as_dense, checked_arguments, positive
from .api import lqr
from .results import LQRResult
from .weights import psd_factor, spd_factor

__all__ = ["lqe", "NOT_FOR_LQE"]


#: Keywords of :func:`~descriptorlqr.lqr` that have no meaning for the filter: its weights are the noise intensities.
NOT_FOR_LQE = ("Q", "R", "lam", "N", "Qy", "Q_factor", "integral_action", "K0")


@checked_arguments
def lqe(sys, QN=None, RN=None, NN=None, *, Bw: np.ndarray | None = None, qw: float | None = None,
        rv: float | None = None, **kwargs):
    """Observer gain of the index-2 system, in the style of ``control.lqe``.

    The returned tuple also has ``.history`` (that of the dual Riccati solve).

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The system; or python-control's ``A, G, C`` in its place (``G`` is the noise input,
        ``lqe(A, G, C, QN, RN[, NN])``; :mod:`descriptorlqr.interop`).
    QN : float or ndarray, (k, k), optional
        Process-noise covariance (symmetric positive semidefinite), instead of ``qw``: the noise
        term is ``Bw QN Bwᵀ``.
    RN : float or ndarray, (n_a, n_a), optional
        Measurement-noise covariance (SPD), instead of ``rv``: ``L = M P Cᵀ RN⁻¹``.
    NN : ndarray, (k, n_a), optional
        Cross covariance of process and measurement noise: ``L = (M P Cᵀ + Bw NN) RN⁻¹``
        (the cross term of the dual LQR problem).
    Bw : ndarray, (n_v, k), optional
        Process-noise input (default ``sys.B``: disturbances enter like the actuation, as in
        ``control.lqe(sys, ...)``).  Not in the matrix form, whose ``G`` it is.
    qw : float, optional
        Process-noise intensity (``QN = qw I``; default 1).  Not together with ``QN``.
    rv : float, optional
        Measurement-noise intensity (``RN = rv I``; default 1).  Not together with ``RN``.
    **kwargs
        Passed to :func:`~descriptorlqr.lqr` on the dual system (``method``, ``tol``, ...); not
        its weights (``Q``, ``R``, ``lam``, ``N``) nor ``K0`` (a feedback of the dual system).

    Returns
    -------
    L : ndarray, (n_v, n_a)
        Observer gain (a force: ``Π L = L``).
    P : LowRankFactor or ndarray
        ``P ≈ P.Z P.Zᵀ``; python-control's dense ``P`` when the system came as matrices or a
        ``StateSpace``.
    E : ndarray
        Finite eigenvalues of the observer pencil with ``A − L C``, sorted by decreasing real part
        (all of them for small systems, the rightmost found for large ones, as in :func:`~descriptorlqr.lqr`).

    Raises
    ------
    ControlArgument
        If the process noise is given both as ``qw`` and ``QN`` (or the measurement noise as
        ``rv`` and ``RN``), a keyword of ``lqr`` without meaning here is given, or an argument
        is invalid (named in the message).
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
    return _lqe(sys, Bw, qw, rv, QN, RN, NN, kwargs)


def _lqe(sys, Bw, qw, rv, QN, RN, NN, kwargs: dict) -> LQRResult:
    """:func:`lqe` once the system and its noise are known."""
    if QN is not None and qw is not None:
        raise ControlArgument("give the process noise either as qw or as QN, not both")
    if RN is not None and rv is not None:
        raise ControlArgument("give the measurement noise either as rv or as RN, not both")
    foreign = [name for name in NOT_FOR_LQE if name in kwargs]
    if foreign:
        raise ControlArgument(f"lqe() takes no {foreign}: the filter's weights are the noise intensities "
                              "(qw or QN, rv or RN), and K0 would be a feedback of the dual system")
    qw = 1.0 if qw is None else positive("qw", qw)
    rv = 1.0 if rv is None else positive("rv", rv)
    if QN is None and RN is None and NN is None:
        Kd, P, E = res = lqr(sys.dual(Bw, qw, rv), lam=1.0, **kwargs)
        res.history.fingerprints["system"] = sys.fingerprint()  # the plant, not its dual
        return LQRResult(Kd.T / np.sqrt(rv), P, E, res.history)
    Bw = sys.B if Bw is None else as_dense("Bw", Bw, sys.n_v, rows=True)
    # Bw QN Bwᵀ = (Bw F)(Bw F)ᵀ with QN = F Fᵀ; qw I is QN = qw I
    noise = Bw @ psd_factor("QN", QN, Bw.shape[1]) if QN is not None else np.sqrt(qw) * Bw
    RN = rv * np.eye(sys.noutputs) if RN is None else RN
    spd_factor("RN", RN, sys.noutputs)  # refused under its own name, not as the dual problem's R
    if NN is not None:
        if np.shape(NN) != (Bw.shape[1], sys.noutputs):
            raise ControlDimension(f"NN must have shape (k, n_a) = {(Bw.shape[1], sys.noutputs)}, got {np.shape(NN)}")
        NN = Bw @ as_dense("NN", NN, Bw.shape[1], rows=True)  # the dual problem's cross term
    Kd, P, E = res = lqr(sys.dual(noise), R=RN, N=NN, **kwargs)  # Kd = RN⁻¹(C P M + NNᵀ Bwᵀ): L = Kdᵀ
    res.history.fingerprints["system"] = sys.fingerprint()  # the plant, not its dual
    return LQRResult(Kd.T, P, E, res.history)
