"""ADI shift parameters: Penzl's heuristic on Ritz values, and projection shifts.

Ritz values come from Arnoldi processes on the *projected* operator ``Πᵀ M⁻¹ 𝒜`` and its
inverse, applied by saddle-point solves only, so the infinite eigenvalues of the index-2
pencil never enter (section 3.2).  ``𝒜`` is ``(A − BK)ᵀ`` (``transpose=True``) or ``A − BK``.
Shifts lie in the open left half-plane; complex ones come in adjacent conjugate pairs.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.linalg as sla

from ..operators import feedback_update, real_pole
from ..spectrum import axis_band

__all__ = ["penzl_shifts", "projection_shifts", "select_penzl", "ritz_values", "normalize_shifts", "keep_away",
           "move_left", "snap_to_cached", "NEARLY_REAL", "SHIFT_CLEARANCE"]

log = logging.getLogger(__name__)

#: Arnoldi steps on the operator and on its inverse (at ``q = 0``) whose Ritz values Penzl's
#: heuristic chooses from: the outer and the inner part of the spectrum.
RITZ_FORWARD_STEPS, RITZ_INVERSE_STEPS = 40, 30


def _arnoldi_ritz(apply, v0: np.ndarray, steps: int, dimension: int) -> np.ndarray:
    """Ritz values of ``apply`` after ``steps`` Arnoldi steps (fewer at a breakdown or the space's ``dimension``)."""
    n = v0.size
    steps = min(steps, dimension)
    V = np.zeros((n, steps + 1))
    Hm = np.zeros((steps + 1, steps))
    V[:, 0] = v0 / np.linalg.norm(v0)
    for j in range(steps):
        w = apply(V[:, j])
        for _ in range(2):  # re-orthogonalise
            h = V[:, : j + 1].T @ w
            w = w - V[:, : j + 1] @ h
            Hm[: j + 1, j] += h
        Hm[j + 1, j] = np.linalg.norm(w)
        if Hm[j + 1, j] <= 1e-12 * np.abs(Hm[: j + 1, j]).max() or j + 1 == steps:
            steps = j + 1
            break
        V[:, j + 1] = w / Hm[j + 1, j]
    return np.linalg.eigvals(Hm[:steps, :steps])


def ritz_values(sys, *, K=None, transpose: bool = True, kp: int = RITZ_FORWARD_STEPS, km: int = RITZ_INVERSE_STEPS,
                seed: int = 0) -> np.ndarray:
    """Ritz values of the projected (closed-loop) operator: ``kp`` forward and ``km`` inverse steps.

    The inverse steps solve at the real shift :func:`~descriptorlqr.operators.real_pole` (``q = 0``
    unless ``A`` is singular there), whose Ritz values ``θ`` give ``λ = 1/θ − q``.
    """
    sad = sys.operator
    q0 = real_pole(sad)
    B = sys.B if K is not None else None
    if transpose:
        def op(x):
            ax = sad.apply_A(x, transpose=True) - (K.T @ (B.T @ x) if K is not None else 0)
            return sad.solve_mass(ax)
    else:
        def op(x):
            ax = sad.apply_A(x) - (B @ (K @ x) if K is not None else 0)
            return sad.solve_mass(ax)

    update = feedback_update(K, sys.B, transpose)

    def inv(x):
        return sad.solve(q0, sad.apply_M(x), transpose=transpose, update=update)

    rng = np.random.default_rng(seed)
    v0 = sad.solve_mass(sad.apply_M(rng.standard_normal(sys.n_v)))
    rp = _arnoldi_ritz(op, v0, kp, sys.nstates)
    rm = _arnoldi_ritz(inv, v0, km, sys.nstates)
    rm = rm[np.abs(rm) > np.finfo(float).tiny]
    return np.concatenate([rp, 1.0 / rm - q0])


#: A shift ``z`` with ``|Im z| ≤ NEARLY_REAL · |z|`` is taken as the real shift ``Re z``: the
#: real-arithmetic step of a complex pair loses accuracy as the pair nears the real axis, and its
#: factor's residual then exceeds the one the recurrence reports (``docs/benchmarks.md``, "RADI's
#: shift policy").
NEARLY_REAL = 1e-2


def normalize_shifts(p: np.ndarray) -> np.ndarray:
    """Stable shifts with adjacent conjugate pairs (unstable candidates are mirrored, nearly real ones real).

    Example
    -------
    >>> normalize_shifts(np.array([-1 + 2j, 3, -200 - 1j, -200 + 1j]))
    array([  -1.+2.j,   -1.-2.j,   -3.+0.j, -200.+0.j])
    """
    p = np.asarray(p, dtype=complex)
    p = np.where(p.real >= 0, -np.abs(p.real) - 1e-12 * np.abs(p) + 1j * p.imag, p)
    p = p[np.isfinite(p)]
    tol = NEARLY_REAL
    out, used = [], np.zeros(p.size, bool)
    for i, z in enumerate(p):
        if used[i]:
            continue
        used[i] = True
        real = abs(z.imag) <= tol * abs(z)
        if z.imag:  # its conjugate partner, if the candidates hold it, is the same shift
            partner = np.flatnonzero(~used & (np.abs(p - np.conj(z)) <= 1e-6 * abs(z)))
            if partner.size:
                used[partner[0]] = True
        z = complex(z.real, 0.0 if real else abs(z.imag))
        out.extend([z] if real else [z, z.conjugate()])
    return np.array(out)


#: Shifts are kept at least this fraction of ``|Re z|`` away from each point ``z`` where the
#: factorised matrix without the feedback is singular.  The Bernoulli ``K0`` puts closed-loop
#: eigenvalues at ``μ = −conj(λ_u)``, so Penzl shifts land on ``−λ_u`` and its conjugate, where
#: ``A + qM`` is singular and the Sherman–Morrison–Woodbury solves are wrong.  The radius scales
#: with ``|Re λ_u|`` because a shift at distance ``d`` from ``μ`` still reduces that mode's ADI
#: error by about ``d / (2 |Re μ|)`` per step (a radius proportional to ``|λ_u|`` costs a mode
#: next to the imaginary axis thousands of ADI steps), while the feedback solves there lose only
#: ``log10(1/d)`` digits, which their residual check and refinement make up
#: (:class:`~descriptorlqr.linalg.saddle.SaddlePointSolver`).
SHIFT_CLEARANCE = 0.25
#: A shift whose feedback solve fails anyway is moved left by this fraction of its modulus.
SHIFT_MOVE = 0.05


def keep_away(shifts, singular, clearance: float = SHIFT_CLEARANCE) -> np.ndarray:
    """``shifts`` with each one closer than ``clearance · |Re z|`` to a point ``z`` of ``singular`` moved left.

    Moving left (to a more negative real part) keeps a shift stable, a real shift real and a
    conjugate pair a pair (``singular`` is closed under conjugation for real systems).

    Example
    -------
    >>> keep_away(np.array([-0.1, -1.0]), np.array([-0.1]))
    array([-0.125+0.j, -1.   +0.j])
    """
    p = np.array(shifts, dtype=complex)
    z = np.asarray(singular, dtype=complex).ravel()
    z = z[np.abs(z) > 0]
    radius = clearance * np.maximum(np.abs(z.real), 1e-8 * np.abs(z))
    for i in range(p.size):
        for _ in range(4 * z.size + 1):  # each move is to the left: a few passes settle it
            gap = np.abs(p[i] - z) - radius
            if z.size == 0 or gap.min() >= -1e-14 * radius[np.argmin(gap)]:
                break
            j = int(np.argmin(gap))
            dy = p[i].imag - z[j].imag
            p[i] = complex(z[j].real - np.sqrt(max(radius[j] ** 2 - dy**2, 0.0)) * (1 + 1e-12), p[i].imag)
    return p


def move_left(shifts: np.ndarray, i: int, fraction: float = SHIFT_MOVE) -> np.ndarray:
    """``shifts`` with shift ``i`` (and its conjugate partner after it) moved left by ``fraction · |shift|``."""
    out = shifts.copy()
    width = 2 if out[i].imag else 1
    out[i:i + width] -= fraction * abs(out[i])
    return out


def select_penzl(candidates: np.ndarray, num: int) -> np.ndarray:
    """Penzl's heuristic: greedily pick shifts from ``candidates`` minimising the ADI rational function."""
    cand = np.asarray(candidates, dtype=complex)
    cand = cand[cand.real < 0]
    if cand.size == 0:
        raise ValueError("no stable Ritz values to choose ADI shifts from")
    if cand.size <= num:
        return normalize_shifts(cand)

    def sfun(x, P):
        return np.prod(np.abs((x[:, None] - P[None, :]) / (x[:, None] + P[None, :])), axis=1)

    # first shift: the candidate that minimises the maximum of |s| over all candidates
    vals = [np.max(sfun(cand, np.array([p, p.conjugate()]) if p.imag else np.array([p]))) for p in cand]
    P = [cand[int(np.argmin(vals))]]
    if P[0].imag:
        P.append(P[0].conjugate())
    while len(P) < num:
        s = sfun(cand, np.array(P))
        p = cand[int(np.argmax(s))]
        P.append(p)
        if p.imag:
            P.append(p.conjugate())
    return normalize_shifts(np.array(P))


def penzl_shifts(sys, *, K=None, transpose: bool = True, num: int = 20, kp: int = RITZ_FORWARD_STEPS,
                 km: int = RITZ_INVERSE_STEPS, seed: int = 0) -> np.ndarray:
    """Penzl shifts for the projected closed-loop operator (see :func:`ritz_values`)."""
    r = ritz_values(sys, K=K, transpose=transpose, kp=kp, km=km, seed=seed)
    r = _off_axis(r, abs(float(np.real(sys.operator.anchor_shift(np.float64)))))
    unstable = r[r.real >= 0]
    if unstable.size:
        log.warning("discarding %d Ritz values in the closed right half-plane", unstable.size)
    return select_penzl(r, num)


#: Ritz values on the imaginary axis (real part within :func:`~descriptorlqr.spectrum.axis_band`
#: of it: an integrator's 0, an undamped oscillator's ``±iω``, which RADI leaves to its iteration)
#: become the candidates ``−MARGINAL_FRACTION · s + i Im θ``, ``s`` the largest of their moduli
#: and the scale ``τ = ‖A‖₁/‖M‖₁``: a shift on the axis would make no progress and its solves singular.
MARGINAL_FRACTION = 0.1


def _off_axis(r: np.ndarray, tau: float) -> np.ndarray:
    """``r`` with the Ritz values on the imaginary axis moved into the left half-plane (:data:`MARGINAL_FRACTION`)."""
    on_axis = np.abs(r.real) <= axis_band(r)
    if not on_axis.any():
        return r
    scale = max(float(np.abs(r).max()), tau) or 1.0
    out = r.astype(complex)
    out[on_axis] = -MARGINAL_FRACTION * scale + 1j * r[on_axis].imag
    return out


def projection_shifts(sys, V: np.ndarray, *, K=None, transpose: bool = True, max_shifts: int = 20) -> np.ndarray:
    """Self-generating shifts: Ritz values of the pencil on ``span V`` (``V`` in ``ker Gᵀ``)."""
    V = np.asarray(V)
    if np.iscomplexobj(V):
        V = np.hstack([V.real, V.imag])
    Q, R = np.linalg.qr(V)
    d = np.abs(np.diag(R))
    Q = Q[:, d > 1e-12 * d.max()] if d.size else Q
    op = sys.operator
    AQ = op.apply_A(Q, transpose=transpose)
    if K is not None:
        AQ = AQ - (K.T @ (sys.B.T @ Q) if transpose else sys.B @ (K @ Q))
    theta = sla.eigvals(Q.T @ AQ, Q.T @ op.apply_M(Q))
    theta = theta[np.isfinite(theta)]
    theta = np.where(theta.real >= 0, -np.abs(theta.real) + 1j * theta.imag, theta)
    theta = theta[np.argsort(-np.abs(theta))]
    p = normalize_shifts(theta)
    return p[:max_shifts] if p.size <= max_shifts or p[max_shifts - 1].imag == 0 else p[: max_shifts - 1]


def snap_to_cached(shifts, cached, radius: float) -> np.ndarray:
    """``shifts`` with each one replaced by the nearest of ``cached`` within ``radius · |shift|``.

    A real shift snaps to a real cached one and a conjugate pair to a pair (the first of a pair
    carries the positive imaginary part, as :func:`normalize_shifts` leaves them), so the
    result keeps the pair structure.  ``radius = inf`` always snaps where ``cached`` has a shift
    of the same kind.

    Example
    -------
    >>> snap_to_cached(np.array([-1.1, -5.0]), np.array([-1.0, -2.0]), 0.2)
    array([-1.+0.j, -5.+0.j])
    """
    p = normalize_shifts(np.asarray(shifts, dtype=complex))
    c = np.asarray(cached, dtype=complex)
    real, upper = c[c.imag == 0], c[c.imag > 0]
    out = p.copy()
    i = 0
    while i < p.size:
        pool = real if p[i].imag == 0 else upper
        if pool.size:
            j = int(np.argmin(np.abs(pool - p[i])))
            if abs(pool[j] - p[i]) <= radius * abs(p[i]):
                out[i] = pool[j]
                if p[i].imag:
                    out[i + 1] = np.conj(pool[j])
        i += 2 if p[i].imag else 1
    return out
