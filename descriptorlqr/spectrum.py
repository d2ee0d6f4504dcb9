"""Finite eigenvalues of the index-2 pencil near the imaginary axis.

The pencil ``([[A, G], [Gᵀ, 0]], [[M, 0], [0, 0]])`` has ``n_v − n_p`` finite and ``2 n_p``
infinite eigenvalues.  Shift-and-invert with the velocity-space operator

    x ↦ velocity part of [[A − σM, G], [Gᵀ, 0]]⁻¹ [M x; 0]

maps the finite eigenvalue ``λ`` to ``1/(λ − σ)`` and the infinite ones to ``0``.  Its range
is ``ker Gᵀ`` and it vanishes on ``range(M⁻¹G)``, so the eigenvalue ``0`` is semisimple and
ARPACK never returns spurious eigenvalues from the infinite part.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from .errors import ControlArgument, ConvergenceError
from .linalg.backends import REFINE_TOL, openblas_single_thread

__all__ = ["finite_eigs", "unstable_eigenpairs", "eigs_near", "check_shifts", "DEFAULT_SHIFTS", "CHECK_SHIFTS"]

#: Shifts at which the unstable finite eigenvalues of the flow problems are looked for.
DEFAULT_SHIFTS = (0.5, 0.5 + 3j, 0.5 + 6j)
#: Shifts of the closed-loop check after a Riccati solve when no ADI shifts are at hand.
CHECK_SHIFTS = (0.0, 0.5 + 4j)
#: ARPACK's Krylov dimension per wanted eigenvalue.  The 12 eigenvalues at each search shift
#: (tolerance 1e-8) took 481-661 solves on level 1 and 525-656 on level 2 (Re 100-500) with
#: ``ncv = 2k + 1``, 309-425 and 346-534 with ``ncv = 5k``, finding the same unstable pairs;
#: a solve costs far more than ARPACK's dense work on ``n x ncv`` (level 6: 290 MB of vectors).
NCV_PER_EIGENVALUE = 5


def check_shifts(adi_shifts) -> tuple:
    """Closed-loop check shifts ``σ = −p`` from the real and the complex ADI shift ``p`` nearest 0.

    The transposed solves at ``q = −σ = p`` are the factorisations the iteration cached, and
    the mirrored small Penzl shifts lie next to the imaginary axis, where a closed-loop
    eigenvalue would first cross.  Falls back to :data:`CHECK_SHIFTS`.
    """
    p = np.asarray(adi_shifts, dtype=complex)
    real, cplx = p[p.imag == 0], p[p.imag > 0]
    picks = [c[np.argmin(np.abs(c))] for c in (real, cplx) if c.size]
    return tuple(-complex(x) for x in picks) if picks else CHECK_SHIFTS


def _operator(sys, sigma: complex, K, transpose: bool, tol: float):
    q = -complex(sigma)
    q = q.real if q.imag == 0 else q
    dtype = np.complex128 if isinstance(q, complex) else np.float64
    n = sys.n_v
    refine_tol = max(REFINE_TOL, 1e-2 * tol)  # solves two digits below the ARPACK tolerance

    def matvec(x):
        x = np.asarray(x).reshape(n)
        return sys.saddle.solve(q, sys.M @ x, transpose=transpose, K=K, B=sys.B if K is not None else None,
                                refine_tol=refine_tol)

    return spla.LinearOperator((n, n), matvec=matvec, dtype=dtype)


def finite_eigs(sys, k: int = 10, sigma: complex = 0.0, *, K: np.ndarray | None = None,
                vectors: bool = False, transpose: bool = False, tol: float = 1e-12, seed: int = 0):
    """``k`` finite eigenvalues of the (closed-loop) pencil nearest ``sigma``.

    Parameters
    ----------
    sys : DescriptorSystem
    k : int
        Number of eigenvalues (``1 <= k < n_v − n_p − 1``).
    sigma : complex
        Shift; eigenvalues nearest to it are returned.
    K : ndarray, optional
        Feedback ``(n_r, n_v)``: eigenvalues of the closed-loop pencil with ``A − BK``.
    vectors : bool
        Also return the velocity parts of the right eigenvectors (columns, in ``ker Gᵀ``).
    transpose : bool
        Use the transposed pencil (``Aᵀ − KᵀBᵀ``); its right eigenvectors are the conjugated
        left eigenvectors of the original pencil.
    tol : float
        ARPACK tolerance.
    seed : int
        Seed of the (deterministic) ARPACK starting vector.

    Returns
    -------
    lam : ndarray
        Eigenvalues sorted by decreasing real part.
    V : ndarray, optional
        Eigenvectors, if ``vectors``.
    """
    n_fin = sys.nstates
    if not 1 <= k < n_fin - 1:
        raise ControlArgument(f"k must satisfy 1 <= k < n_v - n_p - 1 = {n_fin - 1}, got {k}")
    if K is not None:
        K = np.asarray(K, dtype=float)
        if K.shape != (sys.ninputs, sys.n_v):
            raise ControlArgument(f"K must have shape {(sys.ninputs, sys.n_v)}, got {K.shape}")
    op = _operator(sys, sigma, K, transpose, tol)
    rng = np.random.default_rng(seed)
    v0 = sys.saddle.solve_mass(sys.M @ rng.standard_normal(sys.n_v)).astype(op.dtype)
    ncv = min(n_fin - 1, max(NCV_PER_EIGENVALUE * k, 20))
    try:
        with openblas_single_thread():
            mu, V = spla.eigs(op, k=k, which="LM", v0=v0, ncv=ncv, tol=tol)
    except spla.ArpackNoConvergence as exc:
        raise ConvergenceError(
            f"ARPACK did not converge for {k} eigenvalues near sigma={sigma}: {len(exc.eigenvalues)} converged",
            history={"converged": exc.eigenvalues},
        ) from None
    keep = np.abs(mu) > 1e-14 * np.abs(mu).max()
    lam = complex(sigma) + 1.0 / mu[keep]
    V = V[:, keep]
    if np.isrealobj(np.asarray(sigma)) or complex(sigma).imag == 0:
        lam = np.where(np.abs(lam.imag) < 1e-10 * np.maximum(1, np.abs(lam)), lam.real, lam)
    order = np.lexsort((-lam.imag, -lam.real))
    lam, V = lam[order], V[:, order]
    return (lam, V) if vectors else lam


def eigs_near(sys, shifts=DEFAULT_SHIFTS, k: int = 12, *, K: np.ndarray | None = None,
              tol: float = 1e-10, transpose: bool = False) -> np.ndarray:
    """Finite eigenvalues nearest each shift (conjugates added), without duplicates.

    ``transpose=True`` works on the transposed pencil (same eigenvalues), whose shifted
    factorisations are the ones the Riccati iterations cache.
    """
    k = min(k, sys.nstates - 3)
    lams = []
    for s in shifts:
        lam = finite_eigs(sys, k=k, sigma=s, K=K, tol=tol, transpose=transpose)
        lams.append(lam)
        if complex(s).imag != 0:
            lams.append(lam.conj())
    lam = np.concatenate(lams)
    lam, _ = _unique(lam, np.zeros((1, lam.size)))
    return lam


def unstable_eigenpairs(sys, *, K: np.ndarray | None = None, shifts=DEFAULT_SHIFTS,
                        k: int = 12, tol: float = 1e-8):
    """All finite eigenvalues with positive real part that the shifts reach, with eigenvectors.

    Each shift looks at its ``k`` nearest finite eigenvalues (ARPACK tolerance ``tol``); for
    complex shifts the complex conjugate eigenpairs are added.  Each unstable eigenpair is then
    polished by inverse iteration at the eigenvalue (one factorisation per side), which gives
    eigenvectors to working accuracy for a fraction of the ARPACK solves a tight ``tol`` costs
    (level 4: ARPACK at 1e-12 needed 1600 refined solves).  Returns ``(lam, H, W)`` with right
    eigenvectors ``H`` and left eigenvectors ``W`` (velocity parts, ``Wᴴ A = λ Wᴴ M`` on
    ``ker Gᵀ``), matched so that column ``i`` of both belongs to ``lam[i]``; ``lam`` is the
    two-sided Rayleigh quotient.
    """
    k = min(k, sys.nstates - 3)
    lams, Hs, dists = [], [], []
    for s in shifts:
        lam, V = finite_eigs(sys, k=k, sigma=s, K=K, vectors=True, tol=tol)
        for li, vi in ((lam, V), (lam.conj(), V.conj())) if complex(s).imag != 0 else ((lam, V),):
            lams.append(li)
            Hs.append(vi)
            dists.append(np.abs(li - (s if li is lam else np.conj(s))))
    lam = np.concatenate(lams)
    H = np.concatenate(Hs, axis=1)
    dist = np.concatenate(dists)
    sel = lam.real > 0
    lam, H, dist = lam[sel], H[:, sel], dist[sel]
    # the same eigenvalue seen from several shifts agrees only to ~1e-6 from the far ones:
    # keep the copy from the nearest shift (the most accurate one)
    order = np.argsort(dist)
    lam, H = _unique(lam[order], H[:, order], rtol=1e-4)
    lam, H = lam.astype(complex), H.astype(complex)
    W = np.zeros_like(H)
    for i, li in enumerate(lam):
        if i > 0 and abs(li - np.conj(lam[i - 1])) <= 1e-6 * abs(li):  # the conjugate eigenpair
            lam[i], H[:, i], W[:, i] = np.conj(lam[i - 1]), H[:, i - 1].conj(), W[:, i - 1].conj()
            continue
        H[:, i] = _inverse_iteration(sys, li, H[:, i], K, transpose=False)
        W[:, i] = _left_eigenvector(sys, li, H[:, i], K)
        lam[i] = _rayleigh_quotient(sys, H[:, i], W[:, i], K)
    return lam, H, W


#: Relative distance of the inverse-iteration shift from the eigenvalue: each step gains
#: ``log10(gap / distance)`` digits, about 3-4 here.  Regression: at 1e-10 the shifted matrix was
#: so close to singular that one Bernoulli run in five (level 3, Re 500, same input) had PARDISO
#: solves at relative residual 82 after refinement and a complex, wrong ``K0``; at 1e-6 the
#: refinement still stalled at 3e-8 now and then.  At 1e-4 (level 3, three runs) every solve
#: refined and the eigenvector residuals were 3.1e-13…3.3e-13.
INVERSE_ITERATION_OFFSET = 1e-4
#: Refinement tolerance (relative to the right-hand side) of the inverse-iteration solves.  Their
#: solutions are ~1/offset times larger than the right-hand side, and an error along the
#: eigenvector does not matter; at 1e-10 the refinement at this shift sometimes stopped at 1.5e-10.
INVERSE_ITERATION_REFINE_TOL = 1e-8


def _inverse_iteration(sys, lam: complex, x: np.ndarray, K, *, transpose: bool, steps: int = 3) -> np.ndarray:
    """``steps`` of inverse iteration next to ``lam`` from ``x`` (unit norm result).

    The shift is ``lam`` moved by :data:`INVERSE_ITERATION_OFFSET` (relative); the ARPACK
    eigenvalue is much closer to the true one than that.  Three steps from the ARPACK vector
    (accurate to ~1e-8) reach working accuracy.
    """
    q = -(lam + INVERSE_ITERATION_OFFSET * (1 + abs(lam)))
    B = sys.B if K is not None else None
    y = x / np.linalg.norm(x)
    for _ in range(steps):
        y = sys.saddle.solve(q, sys.M @ y, transpose=transpose, K=K, B=B, refine_tol=INVERSE_ITERATION_REFINE_TOL)
        y /= np.linalg.norm(y)
    return y


def _rayleigh_quotient(sys, right: np.ndarray, left: np.ndarray, K) -> complex:
    """Two-sided Rayleigh quotient ``ωᴴ (A − BK) h / ωᴴ M h`` (both vectors in ``ker Gᵀ``)."""
    Ah = sys.A @ right
    if K is not None:
        Ah = Ah - sys.B @ (K @ right)
    return complex(left.conj() @ Ah / (left.conj() @ (sys.M @ right)))


def _left_eigenvector(sys, lam: complex, right: np.ndarray, K, steps: int = 5) -> np.ndarray:
    """Left eigenvector ``ω`` (``ωᴴ A = λ ωᴴ M`` on ``ker Gᵀ``) by inverse iteration on the transposed pencil.

    One factorisation next to the known eigenvalue; five steps from the projected conjugate of
    the right eigenvector (not close to ``ω`` for the non-normal flow operator).  ``ω`` is scaled
    so that ``ωᴴ M right = 1``.
    """
    y = _inverse_iteration(sys, lam, sys.saddle.solve_mass(sys.M @ right.conj()), K, transpose=True, steps=steps)
    omega = y.conj()
    scale = omega.conj() @ (sys.M @ right)
    if abs(scale) < 1e-12 * np.linalg.norm(omega) * np.linalg.norm(sys.M @ right):
        raise ConvergenceError(f"left and right eigenvectors of {lam} are M-orthogonal: defective eigenvalue?")
    return omega / np.conj(scale)


def _unique(lam, H, rtol=1e-8):
    keep = []
    for i, li in enumerate(lam):
        if all(abs(li - lam[j]) > rtol * max(1.0, abs(li)) for j in keep):
            keep.append(i)
    keep = np.array(keep, dtype=int)
    order = np.lexsort((-lam[keep].imag, -lam[keep].real))
    return lam[keep][order], H[:, keep][:, order]
