"""Weights in the style of python-control: ``Q`` (output weight or state-weight factor) and ``R``.

The large-scale solvers work with the paper's form ``½∫ λ‖y‖² + ‖u‖² dt``.  Any other weight
keeps the right-hand side of the Riccati equation low rank, so it is brought into that form by
changing the outputs and inputs of the system, never the dynamics (the operator and its cached
factorisations are shared):

* an output weight ``Q = L Lᵀ`` (SPD, ``n_a × n_a``) weighs ``yᵀ Q y = ‖Lᵀ C z‖²``: outputs ``Lᵀ C``;
* a factor ``F`` (``n_v × k``, ``k < n_v``) of a state weight weighs ``zᵀ F Fᵀ z``: outputs ``Fᵀ``;
* ``R = L_R L_Rᵀ`` (SPD, ``n_r × n_r``): inputs ``B L_R⁻ᵀ``, and ``K = L_R⁻ᵀ K̃`` from the
  feedback ``K̃`` of the scaled inputs.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ..errors import ControlArgument, ControlDimension
from ..validation import as_dense, positive

__all__ = ["Weights", "weights", "spd_factor"]

#: Relative asymmetry ``‖W − Wᵀ‖ / ‖W‖`` accepted in a weight matrix (rounding of a computed one).
SYMMETRY_TOL = 1e-12


@dataclass(frozen=True)
class Weights:
    """The weights of one LQR problem as the solvers use them.

    Attributes
    ----------
    kind : str
        ``'lam'`` (the paper's ``λ I`` on the outputs), ``'output'`` (an SPD ``Q`` on ``y``) or
        ``'state factor'`` (``Q = F Fᵀ`` on the velocity).
    lam : float
        The scalar the solvers see (``λ`` for ``'lam'``, else 1: the weight is in the outputs).
    output_factor : ndarray or None
        ``Lᵀ`` with ``Q = L Lᵀ`` (output weight), or ``Fᵀ`` (state factor): the new ``C`` is
        ``output_factor @ C`` resp. ``output_factor`` itself.
    input_factor : ndarray or None
        ``L_R`` with ``R = L_R L_Rᵀ`` (lower triangular), ``None`` for ``R = I``.
    """

    kind: str
    lam: float
    output_factor: np.ndarray | None = None
    input_factor: np.ndarray | None = None

    def system(self, sys):
        """``sys`` with the outputs and inputs of these weights (the same operator), or ``sys`` itself."""
        if self.output_factor is None and self.input_factor is None:
            return sys
        C = None
        if self.kind == "output":
            C = self.output_factor @ sys.C
        elif self.kind == "state factor":
            C = self.output_factor
        B = None if self.input_factor is None else sla.solve_triangular(self.input_factor, sys.B.T, lower=True).T
        return sys.with_io(B=B, C=C)

    def feedback(self, K_scaled: np.ndarray) -> np.ndarray:
        """The feedback ``K = L_R⁻ᵀ K̃`` of the original inputs from that of the scaled ones."""
        if self.input_factor is None:
            return K_scaled
        return sla.solve_triangular(self.input_factor, K_scaled, lower=True, trans="T")

    def scaled_feedback(self, K: np.ndarray) -> np.ndarray:
        """``K̃ = L_Rᵀ K``, the feedback of the scaled inputs that acts like ``K`` (for a user ``K0``)."""
        return K if self.input_factor is None else self.input_factor.T @ K

    def describe(self) -> dict:
        """What the history records."""
        out = {"Q": self.kind, "lam": self.lam}
        out["R"] = "identity" if self.input_factor is None else "matrix"
        return out


def spd_factor(name: str, W, n: int) -> np.ndarray:
    """Lower Cholesky factor of the symmetric positive definite ``n × n`` weight ``W``."""
    if np.shape(W) != (n, n):
        raise ControlDimension(f"{name} must be a {n} x {n} matrix, got shape {np.shape(W)}")
    W = as_dense(name, W, n, rows=True)
    scale = np.abs(W).max()
    if np.abs(W - W.T).max() > SYMMETRY_TOL * max(scale, np.finfo(float).tiny):
        raise ControlArgument(f"{name} must be symmetric")
    try:
        return np.linalg.cholesky(0.5 * (W + W.T))
    except np.linalg.LinAlgError:
        raise ControlArgument(f"{name} must be positive definite (its Cholesky factorisation fails)") from None


def weights(sys, Q=None, R=None, lam=None, N=None) -> Weights:
    """Check ``Q``, ``R``, ``lam`` and ``N`` of :func:`~descriptorlqr.lqr` and return their :class:`Weights`.

    ``Q`` is an output weight when it is ``n_a × n_a``, else a factor ``F`` of a state weight
    ``F Fᵀ`` (``n_v`` rows, fewer than ``n_v`` columns); a number ``q`` means ``q I`` on the
    outputs, the same as ``lam=q``.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(10, seed=0)
    >>> weights(sys, Q=np.diag([1.0, 2.0, 3.0])).kind, weights(sys, lam=2.0).lam
    ('output', 2.0)
    """
    if N is not None:
        raise ControlArgument("a cross term N is not supported: with N the weight Q − N R⁻¹ Nᵀ of the standard form "
                              "is indefinite in general, so the right-hand side of the Riccati equation is no longer "
                              "a low-rank positive factor; fold N into A and Q of your model first")
    if Q is not None and lam is not None:
        raise ControlArgument("give the state weight either as Q or as lam, not both")
    input_factor = None if R is None else spd_factor("R", R, sys.ninputs)
    if Q is None or isinstance(Q, numbers.Real):
        value = 1.0 if Q is None and lam is None else (lam if Q is None else Q)
        return Weights("lam", positive("Q" if Q is not None else "lam", value), input_factor=input_factor)
    shape = np.shape(Q)
    if shape == (sys.noutputs, sys.noutputs):
        return Weights("output", 1.0, spd_factor("Q", Q, sys.noutputs).T, input_factor)
    if len(shape) == 2 and shape[0] == sys.n_v and 0 < shape[1] < sys.n_v:
        F = as_dense("Q", Q, sys.n_v, rows=True)
        return Weights("state factor", 1.0, np.ascontiguousarray(F.T), input_factor)
    raise ControlDimension(f"Q must be an output weight ({sys.noutputs} x {sys.noutputs}) or a factor of a state "
                           f"weight ({sys.n_v} rows, fewer than {sys.n_v} columns), got shape {shape}")
