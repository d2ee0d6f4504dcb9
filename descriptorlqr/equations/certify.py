"""Residuals recomputed from a returned low-rank solution and the original operators.

An iteration knows its residual only through its own recurrences, and those assume exact
solves: an ill-conditioned saddle-point solve leaves them small while the returned ``X = Z Zᵀ``
is wrong.  Here the residual of ``X`` is computed again, from ``Z``, ``A``, ``M``, ``B`` and
the right-hand side only, in the coordinates of an M-orthonormal basis ``T`` of ``ker Gᵀ``
(the same norm as the dense projected equation):

    R̂(X) = Ĉ Ĉᵀ + F̂ X̂ + X̂ F̂ᵀ − X̂ B̂ B̂ᵀ X̂,      F̂ = Âᵀ (Riccati), Âcᵀ or Âc (Lyapunov).

``Z`` is made M-orthonormal (``Z = Q S`` by :func:`~descriptorlqr.linalg.lowrank.compress_factor`:
Gram matrix, eigendecomposition, one more pass for accuracy); ``F̂ Q̂`` is one mass
saddle-point solve per column of ``Q``.  An ADI or RADI factor spans a space that ``F̂`` maps
into itself and the span of ``Ĉ`` (up to the solves' errors), so first only ``Ĉ`` is added to
the basis: ``R̂`` in it, a small symmetric matrix, and the norm of the part of ``F̂ X̂`` outside
it bound ``‖R̂‖₂`` from above (:func:`_bounded`), within 1 % of it where that part is rounding.
Elsewhere the part of ``F̂ Q̂`` outside ``span Q̂`` is orthonormalised too, and ``R̂`` in that
basis gives ``‖R̂‖₂`` exactly (:func:`_exact`).  The cost is ``O(n r²)`` flops for a factor of
``r`` columns (measured in ``docs/benchmarks.md``); no dense ``n × n`` array is formed.
"""

from __future__ import annotations

import inspect
import logging
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.linalg as sla

from ..errors import ConvergenceError, SolverError, StabilityError
from ..linalg.lowrank import GRAM_DROP, LowRankFactor, compress_factor, extend_basis, mass_cholqr, sparse_times
from ..linalg.memory import available_memory
from ..linalg.threads import openblas_all_threads
from ..operators import mass_product
from ..spectrum import closed_loop_spectrum
from .conditioning import forward_error
from .iteration import CERTIFICATE_WORKSPACE
from .profile import phase_mark, record_phase
from .results import LQRResult

__all__ = ["Certificate", "riccati_residual", "lyapunov_residual", "force_norms"]

#: The iterations stop when their own residual is below this fraction of ``tol``, so that the
#: certificate, which sees the rounding that their recurrences do not, meets ``tol``
#: (``docs/benchmarks.md``, "The certificate").
ITERATION_MARGIN = 0.5
#: A certified residual this many times the iteration's own says that its solves lost accuracy
#: (the error message says so).
GAP_FACTOR = 10.0
#: The forward-error estimate of ``X`` may exceed ``tol`` by this factor before a warning says so:
#: a residual certificate cannot see such an error (conditioning, not rounding).  The well-posed
#: systems of the tests stay below ``1e-7`` at ``tol = 1e-10``.
FORWARD_ERROR_MARGIN = 1e4

log = logging.getLogger(__name__)



@dataclass
class Certificate:
    """A residual recomputed independently of the iteration that produced the solution.

    Attributes
    ----------
    residual : float
        ``‖R̂(X)‖₂ / ‖Ĉ Ĉᵀ‖₂`` in the M-orthonormal coordinates of ``ker Gᵀ``.
    floor : float
        Rounding error the recomputation may have, on the same scale (a first-order bound, often
        pessimistic): a tolerance below it may not be certifiable in double precision (large
        ``‖X‖`` with large ``‖K‖``), and the error message of an unconverged result says so.
    rank : int
        Numerical rank of the factor (columns kept after making it M-orthonormal).
    seconds : float
        Time the recomputation took.
    method : str
        ``'factored'`` (exact, from ``Z``) or ``'dense'`` (projected dense model).
    K : ndarray or None
        ``Bᵀ X M`` of the certified ``X`` (Riccati only).
    backward_error : float
        ``‖R̂(X)‖₂ / (‖Ĉ Ĉᵀ‖₂ + 2 ‖F̂ X̂‖₂ + ‖X̂ B̂‖₂²)`` (norms bounded through the factor): the
        normwise backward error of Higham for Riccati and Lyapunov equations, of order the
        unit roundoff for an ``X`` as good as double precision makes it, whatever its scale.
    x_norm, xb_norm, reference, b_norm : float
        ``‖X̂‖₂``, ``‖X̂B̂‖₂``, ``‖ĈĈᵀ‖₂`` and ``‖B̂‖₂`` (for the conditioning estimate).
    bound : bool
        ``residual`` is an upper bound of the exact norm (within 1 % of it, or below the
        tolerance), computed without orthonormalising ``F̂Q̂`` (:func:`_bounded`).
    """

    residual: float
    floor: float
    rank: int
    seconds: float
    method: str = "factored"
    K: np.ndarray | None = None
    backward_error: float = float("nan")
    x_norm: float = float("nan")
    xb_norm: float = float("nan")
    reference: float = float("nan")
    b_norm: float = float("nan")
    bound: bool = False


@dataclass
class _Residual:
    """What :func:`_residual` recomputes: ``‖R̂‖₂`` (or its bound), ``‖ĈĈᵀ‖₂``, the floor (absolute), the
    backward error's scale ``‖ĈĈᵀ‖ + 2‖F̂X̂‖ + ‖X̂B̂‖²``, ``‖X̂‖₂``, ``‖X̂B̂‖₂``, whether the norm is the
    bound, and ``Q, X̃`` with ``X = Q X̃ Qᵀ`` and ``M Q``."""

    norm: float
    ref: float
    floor: float
    scale: float
    x_norm: float
    xb_norm: float
    bound: bool
    Q: np.ndarray
    Xs: np.ndarray
    MQ: np.ndarray


def _residual(sys, Z, C_velocity, apply_F, B, target: float | None = None) -> _Residual:
    """``‖R̂‖₂`` (or a bound on it), ``‖ĈĈᵀ‖₂`` and the rounding floor for ``R̂ = ĈĈᵀ + F̂X̂ + X̂F̂ᵀ − X̂B̂B̂ᵀX̂``.

    ``B = None``: no quadratic term.  ``C_velocity`` is ``T Ĉ`` (velocity vectors in
    ``ker Gᵀ``), ``apply_F(V)`` the velocity operator whose Leray part is ``T F̂ Tᵀ M``.  The norm
    is the bound of :func:`_bounded` where it is within :data:`BOUND_SLACK` of the exact norm or
    meets ``target`` (relative to ``‖ĈĈᵀ‖``), else the exact norm of :func:`_exact`; the bound
    certifies no less, since it is never below the exact norm.

    The floor is the first-order effect on ``R̂`` of a perturbation of ``X̂`` by
    ``(GRAM_DROP + 4 eps) ‖X̂‖``: what representing ``X`` in a basis can resolve.
    """
    M = mass_product(sys.operator)
    Q, Xs = compress_factor(Z, M)
    _make_room(sys, Q)
    MQ = sparse_times(M, Q)
    FQ = sys.operator.solve_mass(apply_F(Q))
    if Q.shape[1]:
        (norm, ref, floor, scale, norms), lower = _bounded(Q, MQ, FQ, Xs, C_velocity, M, B)
        if norm <= (1 + BOUND_SLACK) * lower or (target is not None and norm <= target * ref):
            return _Residual(norm, ref, floor, scale, *norms, True, Q, Xs, MQ)
    norm, ref, floor, scale, norms = _exact(Q, MQ, FQ, Xs, C_velocity, M, B)
    return _Residual(norm, ref, floor, scale, *norms, False, Q, Xs, MQ)


#: The certificate takes the bound of :func:`_bounded` where it exceeds the exact residual norm by
#: at most this fraction (it cannot exceed it by more where the part of ``F̂X̂`` outside the basis is
#: below a tenth of the residual in it) or meets the tolerance.
BOUND_SLACK = 0.01


def _floor_and_scale(FQ_gram: np.ndarray, Xs: np.ndarray, QB, ref: float):
    """``(floor, scale, (‖X̂‖, ‖X̂B̂‖))`` from ``(F̂Q̂)ᵀM(F̂Q̂)``, ``X̃`` and ``Q̂ᵀB̂`` (``None``: no quadratic term)."""
    eps = np.finfo(float).eps
    r = Xs.shape[0]
    sensitivity = 2 * np.sqrt(_largest_eigenvalue(FQ_gram)) if r else 0.0
    x_norm = _norm2(Xs) if r else 0.0
    quadratic = xb_norm = 0.0
    if QB is not None and r:
        xb_norm = float(np.linalg.norm(Xs @ QB, 2))
        sensitivity += 2 * np.linalg.norm(QB, 2) * xb_norm
        quadratic = xb_norm**2
    fx_norm = np.sqrt(_largest_eigenvalue(Xs @ FQ_gram @ Xs)) if r else 0.0
    floor = (GRAM_DROP + 4 * eps) * x_norm * sensitivity + 4 * eps * ref
    return float(floor), float(ref + 2 * fx_norm + quadratic), (x_norm, xb_norm)


def _largest_eigenvalue(S: np.ndarray) -> float:
    """The largest eigenvalue of a symmetric positive semidefinite ``S`` (0 for an empty one)."""
    k = S.shape[0]
    if not k:
        return 0.0
    # all eigenvalues by the QR driver: faster than one by the subset driver (12 against 20 ms at 475)
    return max(float(sla.eigvalsh(0.5 * (S + S.T), driver="ev")[-1]), 0.0)


def _small_residual(FQ_basis: np.ndarray, c: np.ndarray, Xs: np.ndarray, QB) -> np.ndarray:
    """``R̂`` in a basis whose first ``r`` vectors are ``Q``: ``F̂Q̂`` and ``Ĉ`` in it given, ``X̃`` on ``Q``."""
    r = Xs.shape[0]
    small = c @ c.T
    FX = FQ_basis @ Xs
    small[:, :r] += FX
    small[:r, :] += FX.T
    if QB is not None:
        XB = Xs @ QB
        small[:r, :r] -= XB @ XB.T
    return 0.5 * (small + small.T)


def _norms(FQ_basis: np.ndarray, FQ_gram: np.ndarray, c: np.ndarray, Xs: np.ndarray, QB):
    """``(‖R̂‖₂ in the basis, ‖ĈĈᵀ‖₂, floor, scale, (‖X̂‖, ‖X̂B̂‖))`` from ``F̂Q̂`` and ``Ĉ`` in a basis."""
    small = _small_residual(FQ_basis, c, Xs, QB)
    norm = float(np.abs(sla.eigvalsh(small)).max()) if small.size else 0.0
    ref = float(np.linalg.norm(c, 2) ** 2) if c.size else 0.0
    return (norm, ref, *_floor_and_scale(FQ_gram, Xs, QB, ref))


def _bounded(Q, MQ, FQ, Xs, C_velocity, M, B):
    """A bound on ``‖R̂‖₂`` without orthonormalising ``F̂Q̂``: ``((bound, ref, floor, scale, norms), s)``.

    ``F̂`` maps the span of an ADI or RADI factor into itself and the span of ``Ĉ`` (the
    recurrences' residual factors lie there), so in the basis ``[Q, Q_c]`` (``Q_c`` the part of
    ``Ĉ`` outside ``span Q``) ``F̂Q̂ = Q H + Q_c H_c + E`` with ``E`` of the size of the solves'
    errors.  ``E`` is computed by two Gram–Schmidt passes and not orthonormalised: with ``S``,
    ``R̂`` in the basis, and ``e = ‖E X̃‖``,

        R̂ = [Q, Q_c] S [Q, Q_c]ᵀ + E X̃ Qᵀ + Q X̃ Eᵀ,   s = ‖S‖₂ ≤ ‖R̂‖₂ ≤ (s + √(s² + 4e²)) / 2

    (the norm of a block matrix is at most that of the matrix of its blocks' norms).  ``s``, a
    lower bound of the exact norm, is returned beside.
    """
    r = Q.shape[1]
    Qc, c1, cc, MQc = extend_basis(Q, C_velocity, M, MQ=MQ, with_mass=True)
    E = np.array(FQ, order="F")
    H = np.zeros((r, r))
    Hc = np.zeros((Qc.shape[1], r))
    for _ in range(2):  # twice is enough
        h, hc = MQ.T @ E, MQc.T @ E
        E -= Q @ h
        E -= Qc @ hc
        H += h
        Hc += hc
    E_gram = E.T @ sparse_times(M, E)
    basis = np.vstack([H, Hc])
    QB = None if B is None else Q.T @ B
    s, ref, floor, scale, norms = _norms(basis, basis.T @ basis + E_gram, np.vstack([c1, cc]), Xs, QB)
    e = np.sqrt(_largest_eigenvalue(Xs @ E_gram @ Xs))
    return (float(0.5 * (s + np.sqrt(s * s + 4 * e * e))), ref, floor, scale, norms), s


def _exact(Q, MQ, FQ, Xs, C_velocity, M, B):
    """``‖R̂‖₂`` in an M-orthonormal basis of ``[Q, F̂Q̂, Ĉ]``: ``(norm, ref, floor, scale, norms)``."""
    r = Q.shape[1]
    Q2, H, S2, MQ2 = extend_basis(Q, FQ, M, MQ=MQ, with_mass=True)
    Q3, c12, c3 = extend_basis([Q, Q2], C_velocity, M, MQ=[MQ, MQ2])
    basis = np.vstack([H, S2, np.zeros((Q3.shape[1], r))])  # F̂ Q̂ in the basis [Q, Q2, Q3]
    QB = None if B is None or not r else Q.T @ B
    return _norms(basis, basis.T @ basis, np.vstack([c12, c3]), Xs, QB)


def _make_room(sys, Q: np.ndarray) -> None:
    """Free the cached factorisations if the certificate's arrays do not fit the memory available.

    They are :data:`~descriptorlqr.equations.iteration.CERTIFICATE_WORKSPACE` arrays like ``Q``.
    The closed-loop check and later solves factorise again what they need; a warning says when
    even the freed memory is short (``factor=False`` certifies by the sketch in far less).
    """
    need = CERTIFICATE_WORKSPACE * Q.nbytes
    if need <= available_memory():
        return
    log.info("the certificate needs about %.1f GiB: freeing the cached factorisations", need / 2**30)
    sys.operator.clear()
    if need > available_memory():
        warnings.warn(f"the certificate of a factor of rank {Q.shape[1]} needs about {need / 2**30:.1f} GiB, more "
                      "than the memory available; pass factor=False to certify by the sketch estimate instead",
                      RuntimeWarning, stacklevel=_caller_level())


def _norm2(A: np.ndarray) -> float:
    """``‖A‖₂`` from the largest eigenvalue of the smaller Gram matrix (cheaper than an SVD)."""
    return float(np.sqrt(_largest_eigenvalue(A.T @ A if A.shape[0] >= A.shape[1] else A @ A.T)))


def riccati_residual(sys, Z: np.ndarray, Cp: np.ndarray, *, target: float | None = None) -> Certificate:
    """Certified relative residual of ``Cp Cpᵀ + Aᵀ X M + M X A − M X B Bᵀ X M`` for ``X = Z Zᵀ``.

    Parameters
    ----------
    sys : DescriptorSystem
    Z : ndarray, (n_v, r)
        Factor with columns in ``ker Gᵀ``.
    Cp : ndarray, (n_v, p)
        Projected right-hand side factor (``√λ Π Cᵀ``).
    target : float, optional
        The tolerance the caller checks the residual against: a bound on the residual that
        meets it is returned without computing the exact norm (:attr:`Certificate.bound`).

    Returns
    -------
    Certificate
        With ``K = Bᵀ X M`` of the certified ``X``.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.5], seed=0)
    >>> res = sys.lqr(lam=1.0, method="radi")
    >>> riccati_residual(sys, res.S.Z, sys.project_dual(sys.C.T)).residual < 1e-9
    True
    """
    t0 = time.perf_counter()
    res = _residual(sys, Z, sys.operator.solve_mass(Cp), lambda V: sys.operator.apply_A(V, transpose=True), sys.B,
                    target)
    r = res.Q.shape[1]
    K = (sys.B.T @ res.Q) @ res.Xs @ res.MQ.T if r else np.zeros((sys.ninputs, sys.n_v))
    tiny = np.finfo(float).tiny
    ref = max(res.ref, tiny)
    b_norm = float(np.sqrt(max(np.linalg.eigvalsh(sys.B.T @ sys.operator.solve_mass(sys.B)).max(), 0.0)))  # ‖TᵀB‖₂
    return Certificate(res.norm / ref, res.floor / ref, r, time.perf_counter() - t0, K=K,
                       backward_error=res.norm / max(res.scale, tiny), x_norm=res.x_norm, xb_norm=res.xb_norm,
                       reference=ref, b_norm=b_norm, bound=res.bound)


def lyapunov_residual(sys, Z: np.ndarray, W: np.ndarray, *, K: np.ndarray | None = None,
                      transpose: bool = True) -> Certificate:
    """Certified relative residual of the projected Lyapunov equation solved by ``X = Z Zᵀ``.

    ``𝒜 X M + M X 𝒜ᵀ + Π W Wᵀ Πᵀ`` with ``𝒜 = (A − BK)ᵀ`` (``transpose=True``) or ``A − BK``,
    relative to ``‖Π W Wᵀ Πᵀ‖`` (both in the coordinates of ``ker Gᵀ``); ``W`` is projected here.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, seed=0)
    >>> S = sys.lyap(sys.C.T)
    >>> lyapunov_residual(sys, S.Z, sys.C.T).residual < 1e-10
    True
    """
    t0 = time.perf_counter()
    B = sys.B

    def apply_F(V):
        if transpose:
            out = sys.operator.apply_A(V, transpose=True)
            return out if K is None else out - K.T @ (B.T @ V)
        out = sys.operator.apply_A(V)
        return out if K is None else out - B @ (K @ V)

    Wv = sys.operator.solve_mass(np.asarray(W, dtype=float))
    res = _residual(sys, Z, Wv, apply_F, None)
    tiny = np.finfo(float).tiny
    ref = max(res.ref, tiny)
    return Certificate(res.norm / ref, res.floor / ref, res.Q.shape[1], time.perf_counter() - t0,
                       backward_error=res.norm / max(res.scale, tiny), x_norm=res.x_norm, reference=ref,
                       bound=res.bound)


def force_norms(sys, F: np.ndarray) -> np.ndarray:
    """``‖Tᵀ f‖`` for each column ``f`` of ``F`` (forces), the norm of the projected coordinates.

    Computed as ``‖x‖_M`` of the Leray projection ``x = T Tᵀ f`` (a mass saddle-point solve), a
    sum of positive terms.  The shorter ``fᵀ x`` cancels when ``f`` is mostly a gradient ``G μ``,
    as the sketch's residual columns are.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_index2
    >>> sys = random_index2(30, 5, seed=0)
    >>> force_norms(sys, sys.G @ np.ones((5, 1))) < 1e-12   # a pure gradient
    array([ True])
    """
    x = sys.operator.solve_mass(F)
    return np.sqrt(np.maximum(np.sum(x * sys.operator.apply_M(x), axis=0), 0.0))


#: Probe vectors of :class:`ResidualSketch`.
SKETCH_PROBES = 8


class ResidualSketch:
    """Products of a factor ``X = Σ Z_j Z_jᵀ`` with a few probe vectors, gathered block by block.

    For runs that keep no factor (``factor=False``).  The probes ``Ω`` are smooth random
    velocities in ``ker Gᵀ``, ``A⁻¹ M g`` for Gaussian ``g`` (a saddle-point solve), made
    M-orthonormal; ``X M Ω``, ``X A Ω`` and ``K_X = Bᵀ X M`` are accumulated as the blocks are
    made (``O(n · columns · probes)`` flops, ``n × (3 · probes + n_r)`` numbers).  At the end the
    true residual applied to the probes, ``R(X) Ω``, is compared with the recurrence's
    ``R_rec Ω``; the estimate is

        ‖R̂_rec‖₂ + √(n̂ / probes) · ‖(R̂(X) − R̂_rec) Ω̂‖_F

    — exact for the recurrence; the difference is zero in exact arithmetic, and a recurrence that
    wrong solves made optimistic shows in it (its accuracy: ``docs/benchmarks.md``, "The
    certificate").  The scaling is that of an unbiased Frobenius-norm estimate for uniformly
    distributed probes.  Smooth probes resolve the difference with less rounding than white-noise
    ones; the column norms are taken by :func:`force_norms`.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, seed=0)
    >>> sketch = ResidualSketch(sys)
    >>> sketch.add(np.zeros((20, 3)))
    """

    def __init__(self, sys, probes: int = SKETCH_PROBES, seed: int = 0):
        n = sys.n_v
        probes = min(probes, sys.nstates)
        rng = np.random.default_rng(seed)
        op = sys.operator
        g = op.apply_M(rng.standard_normal((n, probes)))
        try:
            omega = sys.operator.solve(0.0, g, transpose=False)
        except SolverError:  # A singular: any other real shift smooths as well
            omega = sys.operator.solve(sys.operator.anchor_shift(np.float64), g, transpose=False)
        self.omega, _ = mass_cholqr(omega, mass_product(op))
        self._sys = sys
        self._MO, self._AO = op.apply_M(self.omega), op.apply_A(self.omega)
        self.XMO = np.zeros((n, probes))
        self.XAO = np.zeros((n, probes))
        self.K = np.zeros((sys.ninputs, n))

    def add(self, Z: np.ndarray, MZ: np.ndarray | None = None) -> None:
        """Add the columns ``Z`` of the factor (``X += Z Zᵀ``); ``MZ`` is ``M Z`` if the caller has it."""
        if Z.shape[1] == 0:
            return
        self.XMO += Z @ (Z.T @ self._MO)
        self.XAO += Z @ (Z.T @ self._AO)
        self.K += (self._sys.B.T @ Z) @ (self._sys.operator.apply_M(Z) if MZ is None else MZ).T

    def state(self) -> dict:
        """Arrays that :meth:`restore` takes back (for checkpoints)."""
        return {"sketch_XMO": self.XMO, "sketch_XAO": self.XAO, "sketch_K": self.K}

    def restore(self, state: dict) -> None:
        """Continue from :meth:`state` of a sketch with the same system, probes and seed."""
        self.XMO, self.XAO, self.K = state["sketch_XMO"], state["sketch_XAO"], state["sketch_K"]

    def estimate(self, Cp: np.ndarray, recurrence_apply, recurrence_norm: float) -> float:
        """The estimate above, relative to ``‖Ĉp Ĉpᵀ‖₂``.

        ``recurrence_apply(V)`` is ``R_rec V`` (forces) and ``recurrence_norm`` is ``‖R̂_rec‖₂``.
        """
        sys = self._sys
        O = self.omega
        op = sys.operator
        R = Cp @ (Cp.T @ O) + op.apply_A(self.XMO, transpose=True) + op.apply_M(self.XAO) - self.K.T @ (self.K @ O)
        diff = np.sqrt(sys.nstates / O.shape[1]) * np.linalg.norm(force_norms(sys, R - recurrence_apply(O)))
        ref = float(np.linalg.eigvalsh(Cp.T @ sys.operator.solve_mass(Cp)).max())
        return (recurrence_norm + diff) / max(ref, np.finfo(float).tiny)


def finish_lqr(sys, K: np.ndarray, factor, hist, *, Cp: np.ndarray, tol: float, on_failure: str,
               sketch: ResidualSketch | None = None, recurrence=None, check_shifts=(), what: str = "LQR",
               direct_k: bool = False):
    """Certify an LQR result and return it as ``(K, S, E)``, or raise with its history.

    The rule: the result is converged when its certified residual ``ρ = ‖R̂(X)‖₂/‖ĈĈᵀ‖₂`` is at
    most ``max(tol, floor)``, where ``floor`` is the residual that rounding ``X`` to double
    precision may cause (:class:`Certificate`; about four unit roundoffs of Higham's normwise
    backward error ``‖R̂‖/(‖ĈĈᵀ‖ + 2‖F̂X̂‖ + ‖X̂B̂‖²)``).  Below the floor no iteration can do
    better, so an answer there is accepted even when ``tol`` asked for less (and even when the
    iteration's own test against ``tol`` failed); ``history.certificate`` records ``tolerance``,
    ``floor``, ``target`` and ``backward_error``.  The normalisation by ``‖ĈĈᵀ‖`` is the paper's
    and M-M.E.S.S.'s; SciPy's ``solve_continuous_are`` checks no residual.  The closed loop is
    checked to be stable, and the forward-error estimate of
    :mod:`~descriptorlqr.equations.conditioning` goes into ``history.conditioning``, with a
    warning when it exceeds ``tol`` by :data:`FORWARD_ERROR_MARGIN`.

    Parameters
    ----------
    factor : ndarray or list of blocks or None
        ``X = Z Zᵀ`` (``None`` with ``factor=False``: then ``sketch`` and ``recurrence``, the
        iteration's residual of the same ``X`` as a ``SymmetricFactor``, give the estimate).
    hist : LQRHistory
        ``hist.converged`` says whether the iteration met its own stopping rule; on return it
        says whether the certificate meets ``tol`` as well.
    check_shifts : sequence of complex
        Extra shifts of the closed-loop search (large systems).
    direct_k : bool
        ``K`` is ``BᵀXM`` of the very ``X`` whose factor is certified (the dense method): it is
        returned instead of the factor's, which loses digits where ``‖X‖‖B‖ ≫ ‖K‖``.

    Returns
    -------
    LQRResult
        ``K`` is ``Bᵀ X M`` of the certified ``X`` (from the factor, or accumulated by the
        sketch; with ``direct_k`` the given one).

    Raises
    ------
    StabilityError
        If the closed loop has an eigenvalue in the closed right half-plane.
    ConvergenceError
        If the iteration or the certificate misses ``tol`` (with ``on_failure='raise'``;
        ``'warn'`` returns with a warning instead).
    """
    mark = phase_mark(sys.operator)
    cert = None
    if factor is not None:
        with openblas_all_threads():
            cert = riccati_residual(sys, factor, Cp, target=tol)
        certified, floor, K_out = cert.residual, cert.floor, K if direct_k else cert.K
        info = {"method": "factored", "rank": cert.rank, "backward_error": cert.backward_error, "bound": cert.bound}
    elif sketch is not None and recurrence is not None:
        def apply(V):
            return recurrence.U @ (recurrence.d[:, None] * (recurrence.U.T @ V))

        certified, floor, K_out = sketch.estimate(Cp, apply, recurrence.norm()), 0.0, sketch.K
        info = {"method": "sketch", "rank": 0}
    else:  # the run made no iterate to certify
        certified, floor, K_out = float("inf"), 0.0, K
        info = {"method": "none", "rank": 0}
    record_phase(hist, "certificate", sys.operator, mark)
    K_cert = K_out if cert is None else cert.K
    target = max(tol, floor)
    info.update(residual=certified, floor=floor, tolerance=tol, target=target, seconds=hist.timings["certificate"],
                k_consistency=float(np.linalg.norm(K - K_cert) / max(np.linalg.norm(K_cert), np.finfo(float).tiny)))
    hist.certified_residual, hist.certificate = certified, info
    # at the rounding floor the answer is as good as double precision makes it, whether or not the
    # iteration's own test (against tol) passed
    hist.converged = bool(certified <= target and (hist.converged or certified <= floor))
    if hist.converged and tol < floor:
        log.info("%s: tol %.1e is below this X's rounding floor %.1e; certified to the floor", what, tol, floor)

    mark = phase_mark(sys.operator)
    spec = closed_loop_spectrum(sys, K_out, shifts=check_shifts)
    record_phase(hist, "closed_loop", sys.operator, mark)
    hist.closed_loop = {"method": spec.method, "max_real": float(spec.eigenvalues.real.max()),
                        "count": int(spec.eigenvalues.size), "seconds": hist.timings["closed_loop"]}
    hist.solver = sys.operator.stats.as_dict()
    if cert is not None and not spec.unstable.size:
        hist.conditioning = forward_error(sys, K_out, cert, spec.eigenvalues)
        if hist.converged:
            _warn_ill_conditioned(hist, tol, what)
    S = None if factor is None else LowRankFactor(factor)
    result = LQRResult(K_out, S, spec.eigenvalues, hist)
    if spec.unstable.size:
        raise StabilityError(f"{what}: the computed K does not stabilise: closed-loop eigenvalues "
                             f"{np.round(spec.unstable, 6)} ({spec.method} search)", history=hist, result=result)
    if not hist.converged:
        last = hist.final_residual
        msg = (f"{what} did not converge: certified residual {certified:.3e} ({info['method']}), "
               f"iteration's last residual {last:.3e}, tolerance {tol:.1e}")
        if hist.conditioning and ill_conditioned(hist.conditioning, tol):
            msg += f"; the problem is ill-conditioned ({_conditioning_text(hist.conditioning)})"
        if floor > tol:
            msg += (f"; the tolerance is below this X's rounding floor {floor:.1e} (what double precision can "
                    "certify for it), and the residual is above the floor too")
        elif certified > GAP_FACTOR * last and last < tol:
            msg += (f"; the iteration's own residual is {certified / last:.0f} times smaller: its solves lost accuracy "
                    "that its recurrence does not see (ill-conditioned shifted matrices")
            if hist.conditioning:
                msg += f", forward-error estimate of X {hist.conditioning['x_error']:.0e}"
            msg += "): a looser tol, or method='dense' where the system is small"
        if on_failure == "raise":
            raise ConvergenceError(msg, history=hist, result=result)
        warnings.warn(msg, RuntimeWarning, stacklevel=_caller_level())
    return result


def ill_conditioned(conditioning: dict, tol: float) -> bool:
    """Whether the forward-error estimate of ``X`` exceeds ``tol`` by :data:`FORWARD_ERROR_MARGIN`."""
    return conditioning["x_error"] > FORWARD_ERROR_MARGIN * tol


def _relative(error: float) -> str:
    return f"{error:.0e} relative" if error < 1 else "more than 100 %"


def _conditioning_text(c: dict) -> str:
    return (f"X may be off by {_relative(c['x_error'])}, K by {_relative(c['k_error'])}: ‖Ω⁻¹‖ ≈ "
            f"{c['inverse_norm']:.1e}, closed-loop spectrum {c['gap']:.1e} from the imaginary axis; "
            "history.conditioning")


def _warn_ill_conditioned(hist, tol: float, what: str) -> None:
    """Warn when the forward-error estimate of ``X`` is far above the tolerance although the residual met it."""
    if ill_conditioned(hist.conditioning, tol):
        warnings.warn(f"{what}: the certified residual {hist.certified_residual:.1e} meets its target "
                      f"{hist.certificate['target']:.1e}, but the problem is ill-conditioned: "
                      f"{_conditioning_text(hist.conditioning)}", RuntimeWarning,
                      stacklevel=_caller_level())


def _caller_level() -> int:
    """``stacklevel`` that points a warning at the first frame outside this package (the user's call)."""
    package = str(Path(__file__).resolve().parents[1])
    for level, frame in enumerate(inspect.stack()[1:], start=1):
        if not str(Path(frame.filename).resolve()).startswith(package):
            return level
    return 1
