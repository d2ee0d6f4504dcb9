"""Initial stabilising feedback from the generalised Bernoulli equation on the unstable eigenspace.

Section 2.7 of the paper: with left/right eigenvectors ``W, H`` of the unstable finite
eigenvalues, ``M̃ = Wᴴ M H``, ``Ã = Wᴴ A H``, ``B̃ = Wᴴ B`` and the stabilising solution
``X0`` of (2.14) ``Ãᴴ X0 M̃ + M̃ᴴ X0 Ã − M̃ᴴ X0 B̃ B̃ᴴ X0 M̃ = 0``, the feedback
``K0 = Bᵀ W X0 Wᴴ M`` mirrors the unstable eigenvalues at iR and leaves the rest unchanged.
(2.14) is solved by the matrix sign function of its Hamiltonian (Barrachina, Benner,
Quintana-Ortí 2007).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ..errors import ConvergenceError, StabilityError
from ..spectrum import (
    AXIS_BAND,
    SEARCH_COUNT,
    UnstableSubspace,
    analysed_densely,
    closed_loop_unstable,
    find_unstable,
    inverse_iteration,
    polish_unstable,
    refuse_search_options,
    rightmost_search,
    search_band,
    unstable_subspace,
)
from ..validation import checked_arguments, complex_points, positive_integer

__all__ = ["BernoulliResult", "bernoulli", "bernoulli_feedback", "feedback_from_subspace", "stabilize", "sign_function",
           "bernoulli_sign"]

log = logging.getLogger(__name__)


def sign_function(Z: np.ndarray, tol: float = 1e-13, maxiter: int = 100) -> np.ndarray:
    """Matrix sign function by the Newton iteration with determinant scaling."""
    Z = np.array(Z, dtype=complex)
    n = Z.shape[0]
    for _ in range(maxiter):
        Zi = np.linalg.inv(Z)
        c = abs(np.linalg.det(Z)) ** (-1.0 / n)
        Zn = 0.5 * (c * Z + Zi / c)
        if np.linalg.norm(Zn - Z, 1) <= tol * np.linalg.norm(Zn, 1):
            return Zn
        Z = Zn
    raise ConvergenceError(f"sign function iteration did not converge in {maxiter} steps")


#: Newton steps at most that refine the sign-function solution of the small Bernoulli equation
#: (each a small Lyapunov solve).  RADI needs ``R(X0) = λCᵀC`` exactly: the error of an
#: unrefined ``X0`` stays in its certified residual (``docs/benchmarks.md``, "K0 and the
#: eigenvalue searches").
BERNOULLI_REFINEMENT_STEPS = 3


def bernoulli_sign(A: np.ndarray, B: np.ndarray, E: np.ndarray | None = None) -> np.ndarray:
    """Stabilising solution ``X`` of ``Aᴴ X E + Eᴴ X A − Eᴴ X B Bᴴ X E = 0`` (sign function).

    The sign-function solution is refined by Newton–Kleinman steps (at most
    :data:`BERNOULLI_REFINEMENT_STEPS`, while the residual falls).
    """
    A = np.asarray(A, dtype=complex)
    B = np.asarray(B, dtype=complex)
    n = A.shape[0]
    if E is not None:
        A_, B_ = np.linalg.solve(E, A), np.linalg.solve(E, B)
    else:
        A_, B_ = A, B
    H = np.block([[A_, -B_ @ B_.conj().T], [np.zeros((n, n)), -A_.conj().T]])
    S = sign_function(H)
    lhs = np.vstack([S[:n, n:], S[n:, n:] + np.eye(n)])
    rhs = -np.vstack([S[:n, :n] + np.eye(n), S[n:, :n]])
    Y = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    Y = _refine_bernoulli(A_, B_, 0.5 * (Y + Y.conj().T))
    if E is None:
        return Y
    Ei = np.linalg.inv(E)
    return Ei.conj().T @ Y @ Ei


def _refine_bernoulli(A: np.ndarray, B: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Newton–Kleinman steps on ``Aᴴ Y + Y A − Y B Bᴴ Y = 0`` from ``Y`` while the residual falls."""
    def residual(Y):
        K = B.conj().T @ Y
        scale = max(np.linalg.norm(K) ** 2, np.finfo(float).tiny)
        return np.linalg.norm(A.conj().T @ Y + Y @ A - K.conj().T @ K) / scale

    best = residual(Y)
    for _ in range(BERNOULLI_REFINEMENT_STEPS):
        K = B.conj().T @ Y
        Yn = sla.solve_continuous_lyapunov((A - B @ K).conj().T, -K.conj().T @ K)
        Yn = 0.5 * (Yn + Yn.conj().T)
        r = residual(Yn)
        if not r < best:
            break
        Y, best = Yn, r
    return Y


@dataclass
class BernoulliResult:
    """Projected Bernoulli data and the feedback it defines.

    Attributes
    ----------
    eigenvalues : ndarray
        Unstable finite eigenvalues of the open loop.
    H, W : ndarray
        Right and left eigenvectors (velocity parts).
    Mt, At, Bt : ndarray
        ``Wᴴ M H``, ``Wᴴ A H``, ``Wᴴ B``.
    X0 : ndarray
        Stabilising solution of (2.14).
    K0 : ndarray
        ``(n_r, n_v)`` real feedback.
    shift : float
        ``α`` of :data:`MARGINAL_SHIFT` (0 unless an eigenvalue is on the imaginary axis): then
        ``X0`` solves the equation for ``Ã + αM̃`` and ``R(X0) ≠ λCᵀC``.
    on_axis : int
        Eigenvalues on the imaginary axis left out (``strict``, systems analysed densely).
    """

    eigenvalues: np.ndarray
    H: np.ndarray
    W: np.ndarray
    Mt: np.ndarray
    At: np.ndarray
    Bt: np.ndarray
    X0: np.ndarray
    K0: np.ndarray
    shift: float = 0.0
    on_axis: int = 0

    def factor(self) -> np.ndarray:
        """Real ``Z0`` with ``Z0 Z0ᵀ = W X0 Wᴴ`` (the lifted Bernoulli solution, rank ``n_us``)."""
        n = self.eigenvalues.size
        if n == 0:
            return np.zeros((self.W.shape[0], 0))
        Wr = np.hstack([self.W.real, self.W.imag])
        J = np.vstack([np.eye(n), 1j * np.eye(n)])
        mid = (J @ self.X0 @ J.conj().T).real
        d, U = np.linalg.eigh(0.5 * (mid + mid.T))
        keep = d > 1e-14 * max(d.max(), np.finfo(float).tiny)
        return Wr @ (U[:, keep] * np.sqrt(d[keep]))


#: A mode is unreachable when ``|wᴴ B| / (‖w‖ ‖B̂‖)`` (``w`` its left eigenvector, norms in the
#: coordinates of ``ker Gᵀ``) is below this: no feedback can move it.
UNREACHABLE_TOL = 1e-10
#: Condition number of ``Wᴴ M H`` above which the unstable eigenvectors count as dependent: the
#: small Bernoulli equation on them would lose more than 10 of the 16 digits.
EIGENVECTOR_COND_MAX = 1e10
#: Rounds of search → Bernoulli → closed-loop check at most (each round adds the unstable
#: eigenvalues that the check of the last ``K0`` found).
MAX_ROUNDS = 6


@checked_arguments
def bernoulli(sys, *, search_shifts=(), k: int | None = None) -> BernoulliResult:
    """Solve (2.14) on the unstable eigenspace of ``sys`` and build ``K0``; check that it stabilises.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    search_shifts : sequence of complex
        Places to look for unstable eigenvalues besides the origin and ``sys.search_shifts``.
        An option of the large-scale searches, like ``k``: a system analysed densely (at most
        :data:`~descriptorlqr.spectrum.DENSE_EIG_MAX_STATES` states, every eigenvalue computed)
        refuses both.
    k : int, optional
        Eigenvalues per shift-and-invert search to begin with (default
        :data:`~descriptorlqr.spectrum.SEARCH_COUNT`).

    Returns
    -------
    BernoulliResult
        The unstable eigenvalues and eigenvectors, the small matrices ``M̃, Ã, B̃``, the
        solution ``X0`` of (2.14) and the real feedback ``K0`` (``(n_r, n_v)``, zero when the
        open loop is stable).

    Raises
    ------
    ControlArgument
        If an argument is unknown (the message lists those it takes) or invalid, or a search
        option is given for a system analysed densely.
    StabilityError
        If an unstable eigenvalue cannot be reached from ``B`` (the system is not stabilisable),
        or ``K0`` leaves an unstable closed-loop eigenvalue that no search round removes.
    ConvergenceError
        If the unstable eigenvectors are nearly dependent (or an eigenvalue defective), ``K0``
        comes out complex (an incomplete set of eigenpairs), the sign-function iteration or an
        ARPACK search does not converge.
    SolverError
        If a shifted saddle-point matrix of a search cannot be factorised.

    Notes
    -----
    On large systems the searches at the shifts give the first ``K0``, and the closed loop with
    it is searched again at the same shifts and for its rightmost eigenvalues, in one rational
    Krylov space (:func:`~descriptorlqr.spectrum.closed_loop_unstable`; when the searches found
    nothing, the open loop's rightmost eigenvalues by
    :func:`~descriptorlqr.spectrum.rightmost_search`); unstable ones that the searches missed
    are added and ``K0`` recomputed, up to :data:`MAX_ROUNDS` times.  The right
    eigenvector of such an eigenvalue is the same for the open and the closed loop (``K0``
    acts only on the found left eigenspace), so it is polished on the open loop.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> b = bernoulli(random_ode(30, unstable=[0.4, 0.1 + 2j], seed=1))
    >>> b.eigenvalues.size, b.K0.shape
    (3, (2, 30))
    """
    # the rightmost-eigenvalue detector runs on the closed loop only (with K0 = 0 that is the open
    # loop): it sees there what the searches missed, and on stiff flows, where it never converges,
    # it runs once instead of twice
    search_shifts = complex_points("search_shifts", search_shifts)
    refuse_search_options(sys, search_shifts=search_shifts, k=k)
    k = SEARCH_COUNT if k is None else positive_integer("k", k)
    return bernoulli_feedback(sys, search_shifts=search_shifts, k=k)


def bernoulli_feedback(sys, *, search_shifts=(), k: int = SEARCH_COUNT, strict: bool = False,
                       clearance: float = 0.0, verify: bool = True) -> BernoulliResult:
    """:func:`bernoulli` without its argument checks (for the solvers, which checked theirs).

    ``strict``: only the strictly unstable eigenvalues, by an unshifted Bernoulli equation, so
    that ``R(X0) = λCᵀC`` holds (what RADI starts from); eigenvalues on the imaginary axis are
    then left to the Riccati iteration.  ``clearance`` (systems analysed densely): stable
    eigenvalues with ``|Re λ| ≤ clearance`` are moved too (by the shifted equation).
    ``verify=False`` (large systems): ``K0`` from the first search, without the closed-loop
    rounds that look for what it missed — for RADI, which converges to the stabilising solution
    from any ``X0`` with ``R(X0) = λCᵀC`` and whose result's closed loop is searched anyway.
    """
    if analysed_densely(sys):  # the set is complete
        unstable = unstable_subspace(sys, strict=strict, clearance=clearance)
        result = feedback_from_subspace(sys, unstable, shift=not strict)
        result.on_axis = unstable.on_axis
        return result
    # the rightmost search shares the space: where its Ritz values converge (no unstable one among
    # them), a system whose shifts found nothing unstable needs no separate rightmost search
    lam, H, W, rightmost_settled = find_unstable(sys, search_shifts=search_shifts, k=k, detector=False,
                                                 rightmost_pole=True)
    for _ in range(MAX_ROUNDS):
        chosen = lam.real > search_band(sys, lam) if strict else np.ones(lam.size, bool)
        result = feedback_from_subspace(sys, UnstableSubspace(lam[chosen], H[:, chosen], W[:, chosen], True),
                                        shift=not strict)
        if not verify:
            return result
        # the searches at the shifts saw their discs; what K0 leaves unstable elsewhere is now extreme
        if lam.size:
            missed = closed_loop_unstable(sys, result.K0, search_shifts=search_shifts)
        elif rightmost_settled:  # the open loop's rightmost Ritz values converged, and are stable
            missed = np.zeros(0, complex)
        else:  # the open loop again: only the rightmost eigenvalues are new
            missed, _ = rightmost_search(sys)
        if missed.size == 0:
            return result
        if lam.size and all(np.min(np.abs(lam - z)) <= 1e-6 * abs(z) for z in missed):
            raise StabilityError(f"K0 from the Bernoulli equation leaves the unstable closed-loop eigenvalues "
                                 f"{np.round(missed, 6)}: the system is not stabilisable by this input")
        log.info("the closed loop with K0 has unstable eigenvalues %s the search missed: adding them", missed)
        Hm = np.column_stack([_right_eigenvector(sys, z) for z in missed])
        lam, H, W = polish_unstable(sys, np.concatenate([lam, missed, missed.conj()]),
                                    np.hstack([H, Hm, Hm.conj()]))
    raise StabilityError(f"after {MAX_ROUNDS} rounds of search and Bernoulli feedback the closed loop still has "
                         f"unstable eigenvalues {np.round(missed, 6)}")


def _right_eigenvector(sys, z: complex) -> np.ndarray:
    """Right eigenvector of the open loop at the eigenvalue ``z`` (an eigenvalue the search missed)."""
    rng = np.random.default_rng(0)
    x = sys.operator.solve_mass(sys.operator.apply_M(rng.standard_normal(sys.n_v))).astype(complex)
    return inverse_iteration(sys, z, x, None, transpose=False, steps=4)


#: Bernoulli's ``K0`` mirrors an eigenvalue ``λ`` to ``−conj(λ)``, which for one on the imaginary
#: axis is itself.  When the set holds such an eigenvalue (real part at most ``AXIS_BAND`` times
#: the scale ``s = ‖M̃⁻¹Ã‖₂ + ‖M̃⁻¹B̃B̃ᴴ‖₂`` of the small problem) the equation is solved for
#: ``Ã + αM̃``, ``α = MARGINAL_SHIFT · s``: the closed-loop eigenvalues are ``−conj(λ) − 2α``.
MARGINAL_SHIFT = 0.1


def _marginal_shift(lam: np.ndarray, At: np.ndarray, Bt: np.ndarray, Mt: np.ndarray) -> float:
    """``α`` of :data:`MARGINAL_SHIFT` (0 when no eigenvalue of ``lam`` is on the imaginary axis).

    A stable eigenvalue in the set (a clearance) adds ``|Re λ|``: ``−λ − 2α`` is then stable too.
    """
    scale = np.linalg.norm(np.linalg.solve(Mt, At), 2) + np.linalg.norm(np.linalg.solve(Mt, Bt @ Bt.conj().T), 2)
    if not lam.size or lam.real.min() > AXIS_BAND * scale:
        return 0.0
    return MARGINAL_SHIFT * scale + max(0.0, -float(lam.real.min()))


def feedback_from_subspace(sys, unstable: UnstableSubspace, *, shift: bool) -> BernoulliResult:
    """``K0`` from the invariant subspaces of ``unstable``; raises :class:`StabilityError` for an unreachable mode.

    ``shift``: eigenvalues on the imaginary axis are moved by the shifted equation of
    :data:`MARGINAL_SHIFT`.
    """
    lam, H, W = unstable.eigenvalues, unstable.H, unstable.W
    n_v, n_r = sys.n_v, sys.ninputs
    if lam.size == 0:
        z = np.zeros((0, 0))
        return BernoulliResult(lam, H, W, z, z, np.zeros((0, n_r)), z, np.zeros((n_r, n_v)))
    op = sys.operator
    Mt = W.conj().T @ op.apply_M(H)
    if np.linalg.cond(Mt) > EIGENVECTOR_COND_MAX:
        raise ConvergenceError("the unstable eigenvectors are nearly dependent "
                               f"(cond(Wᴴ M H) = {np.linalg.cond(Mt):.1e}); eigenvalues found: {np.round(lam, 6)}")
    At = W.conj().T @ op.apply_A(H)
    Bt = W.conj().T @ sys.B
    if unstable.eigenvectors:
        check_reachable(sys, lam, W)
    else:
        check_reachable_subspace(sys, lam, W, At, Bt)
    alpha = _marginal_shift(lam, At, Bt, Mt) if shift else 0.0
    if alpha:
        log.info("eigenvalues on the imaginary axis: Bernoulli equation shifted by %.3g", alpha)
    X0 = bernoulli_sign(At + alpha * Mt, Bt, Mt)
    K0c = Bt.conj().T @ X0 @ op.apply_M(W).conj().T  # (Wᴴ M) = (M W)ᴴ: M is symmetric
    imag = np.abs(K0c.imag).max() / max(np.abs(K0c.real).max(), np.finfo(float).tiny)
    if imag > 1e-8:
        raise ConvergenceError(f"K0 is not real (relative imaginary part {imag:.1e}): eigenpairs incomplete")
    log.info("Bernoulli K0 for unstable eigenvalues %s", lam)
    return BernoulliResult(lam, H, W, Mt, At, Bt, X0, np.ascontiguousarray(K0c.real), alpha)


def check_reachable_subspace(sys, lam: np.ndarray, W: np.ndarray, At: np.ndarray, Bt: np.ndarray) -> None:
    """PBH test on the small problem of an invariant subspace (``Wᴴ M H = I``): ``rank [Ã − zI, B̃]`` full.

    For bases that are not eigenvectors (a defective eigenvalue has too few): row ``i`` is
    scaled by ``1/‖w_i‖_M``, then ``Ã − zI`` by its norm and ``B̃`` by ``‖B̂‖``, as in
    :func:`check_reachable`.
    """
    Bhat = np.sqrt(max(np.linalg.eigvalsh(sys.B.T @ sys.operator.solve_mass(sys.B)).max(), 0.0))
    wnorm = np.sqrt(np.abs(np.sum(W.conj() * sys.operator.apply_M(W), axis=0)))
    tiny = np.finfo(float).tiny
    scaled_B = Bt / (wnorm[:, None] * max(Bhat, tiny))
    n = At.shape[0]
    for z in lam:
        shifted = (At - z * np.eye(n)) / wnorm[:, None]
        shifted = shifted / max(np.linalg.norm(At / wnorm[:, None], 2), abs(z) / wnorm.min(), tiny)
        s = np.linalg.svd(np.hstack([shifted, scaled_B]), compute_uv=False)
        if s[n - 1] < UNREACHABLE_TOL:
            raise StabilityError(f"the {'unstable' if z.real > 0 else 'marginal'} eigenvalue {z:.6g} cannot be "
                                 f"reached from B (PBH rank test: smallest singular value {s[n - 1]:.1e}): the system "
                                 "is not stabilisable")


def check_reachable(sys, lam: np.ndarray, W: np.ndarray) -> None:
    """PBH test on each group of equal unstable eigenvalues ``lam``: ``rank Wᴴ B`` must be the group size.

    ``W`` holds the left eigenvectors (velocity parts).  Raises
    :class:`~descriptorlqr.errors.StabilityError` naming the first eigenvalue that fails.
    """
    if lam.size == 0:
        return
    Bt = W.conj().T @ sys.B
    Bhat = np.sqrt(max(np.linalg.eigvalsh(sys.B.T @ sys.operator.solve_mass(sys.B)).max(), 0.0))  # ‖TᵀB‖₂
    wnorm = np.sqrt(np.abs(np.sum(W.conj() * sys.operator.apply_M(W), axis=0)))
    rows = Bt / (wnorm[:, None] * max(Bhat, np.finfo(float).tiny))
    done = np.zeros(lam.size, bool)
    for i, z in enumerate(lam):
        if done[i]:
            continue
        group = np.abs(lam - z) <= 1e-8 * max(1.0, abs(z))
        done |= group
        s = np.linalg.svd(rows[group], compute_uv=False)
        if s.size < group.sum() or s.min() < UNREACHABLE_TOL:
            raise StabilityError(f"the unstable eigenvalue {z:.6g} cannot be reached from B (|wᴴB|/(|w| |B|) = "
                                 f"{s.min() if s.size else 0.0:.1e}): the system is not stabilisable")


@checked_arguments
def stabilize(sys, *, search_shifts=(), k: int | None = None) -> np.ndarray:
    """Initial stabilising feedback ``K0`` (zero if ``sys`` has no unstable finite eigenvalue).

    ``bernoulli(sys, search_shifts=search_shifts, k=k).K0``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    search_shifts : sequence of complex
        Places to look for unstable eigenvalues besides the origin and ``sys.search_shifts``
        (large systems, as for :func:`bernoulli`).
    k : int, optional
        Eigenvalues per shift-and-invert search to begin with (large systems).

    Returns
    -------
    ndarray, (n_r, n_v)
        ``K0``: ``A − BK0`` has no unstable finite eigenvalue.

    Raises
    ------
    ControlArgument
        If an argument is unknown or invalid, or a search option is given for a small system.
    StabilityError
        If an unstable eigenvalue cannot be reached from ``B``, or ``K0`` does not stabilise.
    ConvergenceError
        As for :func:`bernoulli` (dependent eigenvectors, a failed sign-function or ARPACK iteration).
    SolverError
        If a shifted saddle-point matrix of a search cannot be factorised.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> stabilize(random_ode(30, unstable=[0.4], seed=1)).shape
    (2, 30)
    """
    return bernoulli(sys, search_shifts=search_shifts, k=k).K0
