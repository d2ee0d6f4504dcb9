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

from ..errors import ConvergenceError, StabilityError
from ..spectrum import unstable_eigenpairs

__all__ = ["BernoulliResult", "bernoulli", "stabilize", "sign_function", "bernoulli_sign"]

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


def bernoulli_sign(A: np.ndarray, B: np.ndarray, E: np.ndarray | None = None) -> np.ndarray:
    """Stabilising solution ``X`` of ``Aᴴ X E + Eᴴ X A − Eᴴ X B Bᴴ X E = 0`` (sign function)."""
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
    Y = 0.5 * (Y + Y.conj().T)
    if E is None:
        return Y
    Ei = np.linalg.inv(E)
    return Ei.conj().T @ Y @ Ei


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
    """

    eigenvalues: np.ndarray
    H: np.ndarray
    W: np.ndarray
    Mt: np.ndarray
    At: np.ndarray
    Bt: np.ndarray
    X0: np.ndarray
    K0: np.ndarray

    def factor(self) -> np.ndarray:
        """Real ``Z0`` with ``Z0 Z0ᵀ = W X0 Wᴴ`` (the lifted Bernoulli solution, rank ``n_us``)."""
        n = self.eigenvalues.size
        if n == 0:
            return np.zeros((self.W.shape[0], 0))
        Wr = np.hstack([self.W.real, self.W.imag])
        J = np.vstack([np.eye(n), 1j * np.eye(n)])
        mid = (J @ self.X0 @ J.conj().T).real
        d, U = np.linalg.eigh(0.5 * (mid + mid.T))
        keep = d > 1e-14 * max(d.max(), 1e-300)
        return Wr @ (U[:, keep] * np.sqrt(d[keep]))


def bernoulli(sys, *, shifts=(0.5, 0.5 + 3j, 0.5 + 6j), k: int = 12) -> BernoulliResult:
    """Solve (2.14) on the unstable eigenspace of ``sys`` and build ``K0``.

    Parameters
    ----------
    sys : DescriptorSystem
    shifts, k
        Where to look for unstable eigenvalues (see :func:`~descriptorlqr.spectrum.unstable_eigenpairs`).
    """
    lam, H, W = unstable_eigenpairs(sys, shifts=shifts, k=k)
    n_v, n_r = sys.n_v, sys.ninputs
    if lam.size == 0:
        z = np.zeros((0, 0))
        return BernoulliResult(lam, H, W, z, z, np.zeros((0, n_r)), z, np.zeros((n_r, n_v)))
    Mt = W.conj().T @ (sys.M @ H)
    if np.linalg.cond(Mt) > 1e10:
        raise ConvergenceError("the unstable eigenvectors are nearly dependent "
                               f"(cond(Wᴴ M H) = {np.linalg.cond(Mt):.1e}); eigenvalues found: {np.round(lam, 6)}")
    At = W.conj().T @ (sys.A @ H)
    Bt = W.conj().T @ sys.B
    if np.linalg.matrix_rank(Bt) == 0:
        raise StabilityError("the unstable eigenvalues are not controllable from B (Wᴴ B = 0)")
    X0 = bernoulli_sign(At, Bt, Mt)
    K0c = Bt.conj().T @ X0 @ (W.conj().T @ sys.M)
    imag = np.abs(K0c.imag).max() / max(np.abs(K0c.real).max(), 1e-300)
    if imag > 1e-8:
        raise ConvergenceError(f"K0 is not real (relative imaginary part {imag:.1e}): eigenpairs incomplete")
    log.info("Bernoulli K0 for unstable eigenvalues %s", lam)
    return BernoulliResult(lam, H, W, Mt, At, Bt, X0, np.ascontiguousarray(K0c.real))


def stabilize(sys, **kwargs) -> np.ndarray:
    """Initial stabilising feedback ``K0`` (zero if ``sys`` has no unstable finite eigenvalue)."""
    return bernoulli(sys, **kwargs).K0
