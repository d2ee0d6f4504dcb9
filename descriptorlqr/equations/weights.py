"""Weights as python-control means them: the state weight ``Q``, ``R`` and the cross term ``N``.

The cost is ``∫ zᵀ Q z + uᵀ R u + 2 zᵀ N u dt`` on the velocity ``z`` (the state of an ODE).  The
solvers work with the paper's form ``∫ λ‖y‖² + ‖u‖² dt``, so every weight is brought into it by
changing the outputs and inputs of the system, never the dynamics (the operator and its cached
factorisations are shared), except the cross term, which moves into the dynamics as a feedback:

* ``Q`` (``n_v × n_v``, symmetric positive semidefinite, dense or sparse) is factorised
  ``Q = F Fᵀ`` with ``F`` of its rank's columns, from the eigenvalues of its non-zero block; the
  outputs become ``Fᵀ``.  A number ``q`` is ``q I``;
* ``Q_factor=F`` gives that factor directly (``n_v × k``);
* ``Qy`` (``n_a × n_a``, SPD) weighs the outputs, ``yᵀ Qy y = ‖Lᵀ C z‖²`` with ``Qy = L Lᵀ``:
  outputs ``Lᵀ C``; ``lam`` is the paper's ``Qy = λ I``;
* ``R = L_R L_Rᵀ`` (SPD, ``n_r × n_r``): inputs ``B L_R⁻ᵀ``, and ``K = L_R⁻ᵀ K̃`` from the
  feedback ``K̃`` of the scaled inputs;
* ``N`` (``n_v × n_r``): with ``u = ũ − R⁻¹Nᵀ z`` the cost has no cross term and the weight
  ``Q − N R⁻¹ Nᵀ`` (it must be positive semidefinite); the dynamics become
  ``A − B R⁻¹ Nᵀ``, a low-rank update inside the operator (``sys.feedback``), and
  ``K = K̃ + R⁻¹ Nᵀ``.  On an index-2 system ``N`` and the factor of ``Q`` are replaced by their
  dual projections (``Π N``: the same weights on ``ker Gᵀ``), so that ``K`` keeps ``K M⁻¹ G = 0``
  like every feedback here.

The large-scale methods need the weight of low rank (its factor is the right-hand side of
every Lyapunov step); :data:`LOW_RANK_SHARE` says how low.
"""

from __future__ import annotations

import hashlib
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ControlArgument, ControlDimension
from ..validation import as_dense, positive

__all__ = ["Weights", "weights", "spd_factor", "psd_factor", "SYMMETRY_TOL", "LOW_RANK_SHARE", "DENSE_FACTOR_MAX",
           "WEIGHT_NORM_MAX"]

#: Relative asymmetry ``‖W − Wᵀ‖ / ‖W‖`` accepted in a weight matrix (rounding of a computed one).
SYMMETRY_TOL = 1e-12
#: The large-scale methods take a state weight of rank at most this share of the states (its
#: factor is the right-hand side of each step; beyond it the dense method is the one to use).
LOW_RANK_SHARE = 0.1
#: Rows and columns of the non-zero block of a state weight that is factorised densely at most.
DENSE_FACTOR_MAX = 3000
#: Largest norm of the state weight ``Q`` (``λ ‖C‖²`` for ``lam``): the Riccati residual's terms are of
#: its size, and the certificate's Gram matrices hold their squares, which overflow beyond about 1e300.
WEIGHT_NORM_MAX = 1e150


@dataclass(frozen=True)
class Weights:
    """The weights of one LQR problem as the solvers use them.

    Attributes
    ----------
    kind : str
        ``'lam'`` (the paper's ``λ I`` on the outputs), ``'output'`` (``Qy`` on ``y``),
        ``'state'`` (``Q`` on the state) or ``'state factor'`` (``Q = F Fᵀ`` given as ``F``).
    lam : float
        The scalar the solvers see (``λ`` for ``'lam'``, else 1: the weight is in the outputs).
    output_factor : ndarray or None
        The new ``C`` (``'output'``: ``Lᵀ C``; the state weights: ``Fᵀ``), ``None`` to keep ``C``.
    input_factor : ndarray or None
        ``L_R`` with ``R = L_R L_Rᵀ`` (lower triangular), ``None`` for ``R = I``.
    cross : ndarray or None
        ``R⁻¹ Nᵀ`` (``n_r × n_v``) of a cross term ``N``: the feedback moved into the dynamics.
    """

    kind: str
    lam: float
    output_factor: np.ndarray | None = None
    input_factor: np.ndarray | None = None
    cross: np.ndarray | None = None

    def rank(self, sys) -> int:
        """Rank of the weight's factor: the columns of the right-hand side of each Lyapunov step."""
        return sys.noutputs if self.output_factor is None else self.output_factor.shape[0]

    def is_zero(self, sys) -> bool:
        """Whether the state weight is zero (``Q = 0``, or outputs ``C = 0``)."""
        C = sys.C if self.output_factor is None else self.output_factor
        return (C.count_nonzero() if sp.issparse(C) else np.count_nonzero(C)) == 0

    def system(self, sys):
        """``sys`` with the outputs and inputs of these weights, and ``A − B R⁻¹Nᵀ`` with a cross term."""
        if self.cross is not None:
            sys = sys.feedback(self.cross)
        if self.output_factor is None and self.input_factor is None:
            return sys
        B = None if self.input_factor is None else sla.solve_triangular(self.input_factor, sys.B.T, lower=True).T
        return sys.with_io(B=B, C=self.output_factor)

    def feedback(self, K_scaled: np.ndarray) -> np.ndarray:
        """The feedback ``K = L_R⁻ᵀ K̃ (+ R⁻¹Nᵀ)`` of the original inputs from that of the solved problem."""
        K = K_scaled if self.input_factor is None else sla.solve_triangular(self.input_factor, K_scaled, lower=True,
                                                                            trans="T")
        return K if self.cross is None else K + self.cross

    def scaled_feedback(self, K: np.ndarray) -> np.ndarray:
        """``K̃``, the feedback of the solved problem that acts like ``K`` (for a user ``K0``)."""
        K = K if self.cross is None else K - self.cross
        return K if self.input_factor is None else self.input_factor.T @ K

    @property
    def changes_feedback(self) -> bool:
        """Whether :meth:`feedback` differs from its argument."""
        return self.input_factor is not None or self.cross is not None

    def fingerprint(self) -> str:
        """A SHA-256 of the weights' content: ``λ``, the output and input factors and the cross term."""
        digest = hashlib.sha256(repr((self.kind, float(self.lam))).encode())
        for part in (self.output_factor, self.input_factor, self.cross):
            if part is not None:
                dense = part.toarray() if sp.issparse(part) else np.asarray(part, dtype=float)
                digest.update(np.asarray(dense.shape, dtype=np.int64).tobytes())
                digest.update(np.ascontiguousarray(dense).tobytes())
            else:
                digest.update(b"none")
        return digest.hexdigest()

    def describe(self) -> dict:
        """What the history records."""
        out = {"Q": self.kind, "lam": self.lam}
        out["R"] = "identity" if self.input_factor is None else "matrix"
        if self.cross is not None:
            out["N"] = "matrix"
        return out


def _symmetric(name: str, W) -> None:
    scale = abs(W).max() if W.size else 0.0
    asym = abs(W - W.T).max() if W.size else 0.0
    if asym > SYMMETRY_TOL * max(scale, np.finfo(float).tiny):
        raise ControlArgument(f"{name} must be symmetric (max |{name} − {name}ᵀ| = {asym:.3g})")


def spd_factor(name: str, W, n: int) -> np.ndarray:
    """Lower Cholesky factor of the symmetric positive definite ``n × n`` weight ``W`` (a number: ``W I``).

    Example
    -------
    >>> spd_factor("R", 4.0, 2).tolist()
    [[2.0, 0.0], [0.0, 2.0]]
    """
    if isinstance(W, numbers.Real) and not isinstance(W, bool):
        return np.sqrt(positive(name, W)) * np.eye(n)
    if np.shape(W) != (n, n):
        raise ControlDimension(f"{name} must be a {n} x {n} matrix, got shape {np.shape(W)}")
    W = as_dense(name, W, n, rows=True)
    _symmetric(name, W)
    try:
        return np.linalg.cholesky(0.5 * (W + W.T))
    except np.linalg.LinAlgError:
        raise ControlArgument(f"{name} must be positive definite (its Cholesky factorisation fails)") from None


def psd_factor(name: str, W, n: int) -> np.ndarray:
    """A factor ``F`` (``n × r``, ``r`` the numerical rank) with ``W = F Fᵀ`` of a symmetric PSD ``W``.

    ``W`` may be dense or sparse; only its non-zero rows and columns are factorised (a dense
    eigendecomposition of that block, at most :data:`DENSE_FACTOR_MAX` rows).  Eigenvalues below
    ``n ε max|λ|`` count as zero; a negative one beyond that is refused.

    Example
    -------
    >>> F = psd_factor("Q", np.diag([4.0, 0.0, 1.0]), 3)
    >>> F.shape, np.allclose(F @ F.T, np.diag([4.0, 0.0, 1.0]))
    ((3, 2), True)
    """
    if isinstance(W, numbers.Real) and not isinstance(W, bool):
        if W < 0 or not np.isfinite(W):
            raise ControlArgument(f"{name} must be a non-negative finite number, got {W!r}")
        if n > DENSE_FACTOR_MAX:
            raise ControlArgument(f"{name} = {W} means {W} I, of full rank {n}: the large-scale methods need a "
                                  f"low-rank weight (Qy=, lam= on the outputs, or Q_factor=)")
        return np.sqrt(float(W)) * np.eye(n)
    if np.shape(W) != (n, n):
        raise ControlDimension(f"{name} must be a state weight ({n} x {n}), got shape {np.shape(W)}")
    if sp.issparse(W):
        W = sp.csr_matrix(W)
        support = np.union1d(np.flatnonzero(np.diff(W.indptr)), np.unique(W.indices))
    else:
        W = as_dense(name, W, n, rows=True)
        support = np.flatnonzero(np.any(W != 0, axis=0) | np.any(W != 0, axis=1))
    if support.size > DENSE_FACTOR_MAX:
        raise ControlArgument(f"{name} has {support.size} non-zero rows: its factor would need a dense "
                              f"eigendecomposition of that size (at most {DENSE_FACTOR_MAX}); give Q_factor=F with "
                              f"{name} = F Fᵀ")
    block = W[support][:, support]
    block = block.toarray() if sp.issparse(block) else np.asarray(block)
    if not np.all(np.isfinite(block)):
        raise ControlArgument(f"{name} has non-finite entries (NaN or inf)")
    _symmetric(name, block)
    F = np.zeros((n, 0))
    if support.size:
        w, V = np.linalg.eigh(0.5 * (block + block.T))
        floor = max(n * np.finfo(float).eps * abs(w).max(), np.finfo(float).tiny)
        if w.min() < -floor:
            raise ControlArgument(f"{name} must be positive semidefinite: it has the eigenvalue {w.min():.3g}")
        keep = w > floor
        F = np.zeros((n, int(keep.sum())))
        F[support] = V[:, keep] * np.sqrt(w[keep])
    return F


def _cross_weight(F: np.ndarray, N_scaled: np.ndarray) -> np.ndarray:
    """A factor of ``F Fᵀ − Ñ Ñᵀ``, which must be positive semidefinite (``Ñ = N L_R⁻ᵀ``)."""
    W, T = np.linalg.qr(np.hstack([F, N_scaled]))
    signs = np.r_[np.ones(F.shape[1]), -np.ones(N_scaled.shape[1])]
    S = (T * signs) @ T.T
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    floor = max(S.shape[0] * 1e2 * np.finfo(float).eps * abs(w).max(), np.finfo(float).tiny)
    if w.min() < -floor:
        raise ControlArgument(f"Q − N R⁻¹ Nᵀ must be positive semidefinite: it has the eigenvalue {w.min():.3g} "
                              f"(descriptorlqr's methods solve with its factor as the right-hand side)")
    keep = w > floor
    return W @ (V[:, keep] * np.sqrt(w[keep]))


def _given(**named) -> list[str]:
    return [name for name, value in named.items() if value is not None]


def weights(sys, Q=None, R=None, lam=None, N=None, *, Qy=None, Q_factor=None) -> Weights:
    """Check the weights of :func:`~descriptorlqr.lqr` and return their :class:`Weights`.

    At most one of ``Q`` (state weight), ``Q_factor`` (its factor), ``Qy`` (output weight) and
    ``lam`` (``Qy = λ I``) is given; without any the weight is ``λ = 1`` on the outputs.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(10, seed=0)
    >>> weights(sys, Qy=np.diag([1.0, 2.0, 3.0])).kind, weights(sys, lam=2.0).lam
    ('output', 2.0)
    >>> weights(sys, Q=np.diag([1.0] + [0.0] * 9)).output_factor.shape
    (1, 10)
    """
    given = _given(Q=Q, Q_factor=Q_factor, Qy=Qy, lam=lam)
    if len(given) > 1:
        raise ControlArgument(f"give one state or output weight, got {' and '.join(given)}: Q (state weight), "
                              f"Q_factor (its factor), Qy (output weight) or lam (Qy = lam I)")
    input_factor = None if R is None else spd_factor("R", R, sys.ninputs)
    if Q is not None:
        kind, lam_, C = "state", 1.0, psd_factor("Q", Q, sys.n_v).T
    elif Q_factor is not None:
        kind, lam_, C = "state factor", 1.0, as_dense("Q_factor", Q_factor, sys.n_v, rows=True).T
    elif Qy is not None:
        kind, lam_, C = "output", 1.0, spd_factor("Qy", Qy, sys.noutputs).T @ sys.C
    else:
        kind, lam_, C = "lam", positive("lam", 1.0 if lam is None else lam), None
    cross = None
    if N is not None:
        if np.shape(N) != (sys.n_v, sys.ninputs):
            raise ControlDimension(f"N must have shape (n_v, n_r) = {(sys.n_v, sys.ninputs)}, got {np.shape(N)}")
        N = as_dense("N", N, sys.n_v, rows=True)
        L_R = np.eye(sys.ninputs) if input_factor is None else input_factor
        F = np.sqrt(lam_) * sys.C.T if C is None else C.T
        if sys.n_p:
            # the same weights on ker Gᵀ (zᵀ Π W = zᵀ W there): F Fᵀ − Ñ Ñᵀ is then semidefinite exactly when it
            # is on ker Gᵀ, and K does not react to gradient forces (K M⁻¹ G = 0) like every feedback here
            N, F = sys.project_dual(N), sys.project_dual(F)
        N_scaled = sla.solve_triangular(L_R, N.T, lower=True).T  # N L_R⁻ᵀ
        C = _cross_weight(F, N_scaled).T
        kind, lam_ = "state", 1.0
        cross = sla.solve_triangular(L_R, N_scaled.T, lower=True, trans="T")  # R⁻¹ Nᵀ
    if C is not None and C.shape[0] == 0:  # a zero weight: one zero output keeps the system well formed
        C = np.zeros((1, sys.n_v))
    _check_range(given[0] if given else "lam", lam_, sys.C if C is None else C)
    return Weights(kind, lam_, C, input_factor, cross)


def _check_range(name: str, lam: float, C) -> None:
    """Refuse a state weight ``λ CᵀC`` whose norm double precision cannot certify (:data:`WEIGHT_NORM_MAX`)."""
    norm_C = spla.norm(C) if sp.issparse(C) else np.linalg.norm(C)
    size = lam * float(norm_C) ** 2
    if not size <= WEIGHT_NORM_MAX:
        raise ControlArgument(f"{name}: the state weight has norm up to {size:.1e}, beyond {WEIGHT_NORM_MAX:.0e}: the "
                              "Riccati residual's terms are that large and their squares overflow double precision, "
                              "so no solution could be certified; scale the weight (or the outputs) down")
