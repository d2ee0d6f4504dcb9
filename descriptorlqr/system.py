"""``DescriptorSystem``: the index-2 system ``M z' = A z + G p + B u, 0 = Gᵀ z, y = C z``."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .errors import ControlArgument, ControlDimension
from .linalg import projection
from .linalg.saddle import SaddlePointSolver

__all__ = ["DescriptorSystem"]


def _as_sparse(name: str, mat) -> sp.csr_matrix:
    if mat is None:
        raise ControlArgument(f"{name} is required")
    try:
        out = sp.csr_matrix(mat, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real sparse matrix: {exc}") from None
    if out.ndim != 2:
        raise ControlDimension(f"{name} must be two-dimensional, got shape {out.shape}")
    if not np.all(np.isfinite(out.data)):
        raise ControlArgument(f"{name} has non-finite entries (NaN or inf)")
    return out


def _as_dense(name: str, mat, ndim: int = 2) -> np.ndarray:
    if sp.issparse(mat):
        mat = mat.toarray()
    try:
        out = np.array(mat, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"{name} could not be converted to a real array: {exc}") from None
    if out.ndim == 1 and ndim == 2:
        out = out[:, None] if name == "B" else out[None, :]
    if out.ndim != ndim:
        raise ControlDimension(f"{name} must be {ndim}-dimensional, got shape {out.shape}")
    if not np.all(np.isfinite(out)):
        raise ControlArgument(f"{name} has non-finite entries (NaN or inf)")
    return out


class DescriptorSystem:
    """Sparse index-2 descriptor system of linearised incompressible flow.

    ``M z' = A z + G p + B u``, ``0 = Gᵀ z``, ``y = C z`` with ``z`` the velocity
    (``n_v`` unknowns) and ``p`` the pressure (``n_p`` unknowns).

    Parameters
    ----------
    M : sparse or array_like, (n_v, n_v)
        Symmetric positive definite mass matrix.
    A : sparse or array_like, (n_v, n_v)
        System matrix.
    G : sparse or array_like, (n_v, n_p)
        Discrete gradient of full column rank (``Gᵀ z = 0`` is the discrete divergence).
    B : array_like, (n_v, n_r)
        Input matrix.
    C : array_like, (n_a, n_v)
        Output matrix.
    backend : {'auto', 'pardiso', 'superlu'}
        Sparse direct solver of the saddle-point layer.
    memory_budget : int, optional
        Bytes of cached factorisations (see :class:`~descriptorlqr.linalg.saddle.SaddlePointSolver`).
    check_rank : bool
        Check that ``G`` has full column rank (a dense QR, done only when ``n_p <= 2000``).

    Raises
    ------
    ControlDimension
        If the shapes do not fit.
    ControlArgument
        If an entry is not finite, ``M`` is not symmetric or ``G`` is rank deficient.
    """

    def __init__(self, M, A, G, B, C, *, backend: str = "auto", memory_budget: int | None = None,
                 check_rank: bool = True):
        self.M = _as_sparse("M", M)
        self.A = _as_sparse("A", A)
        self.G = _as_sparse("G", G)
        self.B = _as_dense("B", B)
        self.C = _as_dense("C", C)
        n_v = self.M.shape[0]
        if self.M.shape != (n_v, n_v):
            raise ControlDimension(f"M must be square, got shape {self.M.shape}")
        if self.A.shape != (n_v, n_v):
            raise ControlDimension(f"A must have the shape of M {self.M.shape}, got {self.A.shape}")
        if self.G.shape[0] != n_v:
            raise ControlDimension(f"G must have {n_v} rows (like M), got shape {self.G.shape}")
        if self.G.shape[1] >= n_v:
            raise ControlDimension(f"G must have fewer columns than rows (n_p < n_v), got shape {self.G.shape}")
        if self.B.shape[0] != n_v:
            raise ControlDimension(f"B must have {n_v} rows (like M), got shape {self.B.shape}")
        if self.C.shape[1] != n_v:
            raise ControlDimension(f"C must have {n_v} columns (like M), got shape {self.C.shape}")
        asym = abs(self.M - self.M.T).max() if self.M.nnz else 0.0
        scale = abs(self.M).max() if self.M.nnz else 1.0
        if asym > 1e-12 * scale:
            raise ControlArgument(f"M must be symmetric: max |M - Mᵀ| = {asym:.3e} (scale {scale:.3e})")
        if np.any(self.M.diagonal() <= 0):
            raise ControlArgument("M must be positive definite, but it has non-positive diagonal entries")
        if check_rank and self.n_p <= 2000:
            r = np.linalg.matrix_rank(self.G.toarray())
            if r < self.n_p:
                raise ControlArgument(f"G must have full column rank {self.n_p}, but its rank is {r}")
        self.saddle = SaddlePointSolver(self.M, self.A, self.G, backend=backend, memory_budget=memory_budget)

    # -- sizes --------------------------------------------------------------------------
    @property
    def n_v(self) -> int:
        """Number of velocity unknowns."""
        return self.M.shape[0]

    @property
    def n_p(self) -> int:
        """Number of pressure unknowns."""
        return self.G.shape[1]

    @property
    def nstates(self) -> int:
        """Dimension ``n_v − n_p`` of the projected (divergence-free) state space."""
        return self.n_v - self.n_p

    @property
    def ninputs(self) -> int:
        """Number of inputs ``n_r``."""
        return self.B.shape[1]

    @property
    def noutputs(self) -> int:
        """Number of outputs ``n_a``."""
        return self.C.shape[0]

    def __repr__(self) -> str:
        return (f"DescriptorSystem(n_v={self.n_v}, n_p={self.n_p}, ninputs={self.ninputs}, "
                f"noutputs={self.noutputs}, backend={self.saddle.backend!r})")

    # -- projections --------------------------------------------------------------------
    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """Discrete Leray projection ``Πᵀ v`` (one saddle-point solve per column)."""
        return projection.project_velocity(self.saddle, self._check_rows("v", v))

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """Dual projection ``Π f`` of right-hand sides (one saddle-point solve per column)."""
        return projection.project_dual(self.saddle, self._check_rows("f", f))

    def _check_rows(self, name, x):
        x = np.asarray(x)
        if x.shape[0] != self.n_v:
            raise ControlDimension(f"{name} must have {self.n_v} rows, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ControlArgument(f"{name} has non-finite entries")
        return x

    # -- spectrum -----------------------------------------------------------------------
    def eigs(self, k: int = 10, sigma: complex = 0.0, *, K: np.ndarray | None = None,
             vectors: bool = False):
        """Finite eigenvalues of the pencil (2.5) nearest ``sigma``.

        See :func:`descriptorlqr.spectrum.finite_eigs`; ``K`` gives the closed loop (2.12).
        """
        from .spectrum import finite_eigs

        return finite_eigs(self, k=k, sigma=sigma, K=K, vectors=vectors)

    # -- dense projected model ----------------------------------------------------------
    def to_statespace(self, max_states: int = 3000):
        """Dense projected model on an M-orthonormal basis ``T`` of ``ker Gᵀ``.

        Returns a ``control.StateSpace`` ``(TᵀAT, TᵀB, CT, 0)``; the basis is stored as
        ``sys.basis`` on the returned object (``z = T x̂``, ``x̂ = TᵀM z``).

        Raises
        ------
        ControlDimension
            If ``n_v − n_p`` exceeds ``max_states``.
        """
        import control

        if self.nstates > max_states:
            raise ControlDimension(
                f"to_statespace is for coarse models: n_v - n_p = {self.nstates} > max_states = {max_states}"
            )
        T = self.nullspace_basis()
        ss = control.StateSpace(T.T @ (self.A @ T), T.T @ self.B, self.C @ T, np.zeros((self.noutputs, self.ninputs)))
        ss.basis = T
        return ss

    def nullspace_basis(self) -> np.ndarray:
        """Dense M-orthonormal basis of ``ker Gᵀ`` (cached; coarse models only)."""
        if getattr(self, "_basis", None) is None:
            self._basis = projection.mass_orthonormal_nullspace(self.M, self.G)
        return self._basis

    # -- control (thin wrappers) ---------------------------------------------------------
    def lqr(self, lam: float = 1.0, **kwargs):
        """Riccati feedback; see :func:`descriptorlqr.lqr`."""
        from .equations.riccati import lqr

        return lqr(self, lam=lam, **kwargs)

    def lqe(self, Bw: np.ndarray | None = None, qw: float = 1.0, rv: float = 1.0, **kwargs):
        """Observer (Kalman) gain; see :func:`descriptorlqr.lqe`."""
        from .equations.filter import lqe

        return lqe(self, Bw, qw, rv, **kwargs)

    def lqg(self, lam: float = 1.0, **kwargs):
        """LQG compensator (K and L); see :func:`descriptorlqr.compensator.lqg`."""
        from .compensator import lqg

        return lqg(self, lam=lam, **kwargs)

    def care(self, lam: float = 1.0, **kwargs):
        """Solve the projected GARE; see :func:`descriptorlqr.care`."""
        from .equations.riccati import care

        return care(self, lam=lam, **kwargs)

    def lyap(self, W: np.ndarray, **kwargs):
        """Projected Lyapunov equation; see :func:`descriptorlqr.lyap`."""
        from .equations.lyapunov import lyap

        return lyap(self, W, **kwargs)

    def bernoulli(self, **kwargs):
        """Projected Bernoulli equation on the unstable eigenspace; see :func:`descriptorlqr.bernoulli`."""
        from .equations.bernoulli import bernoulli

        return bernoulli(self, **kwargs)

    def stabilize(self, **kwargs) -> np.ndarray:
        """Initial stabilising feedback ``K0``; see :func:`descriptorlqr.stabilize`."""
        from .equations.bernoulli import stabilize

        return stabilize(self, **kwargs)
