"""``DescriptorSystem``: the index-2 system ``M z' = A z + G p + B u, 0 = Gᵀ z, y = C z`` (or an ODE)."""

from __future__ import annotations

import copy
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .compensator import lqg
from .equations.api import care, lqr
from .equations.bernoulli import bernoulli, stabilize
from .equations.filter import lqe
from .equations.lyapunov import lyap
from .errors import ControlArgument, ControlDimension, SolverError
from .linalg import projection
from .linalg.backends import spd_factorize
from .linalg.ode import ODEOperator
from .linalg.saddle import SaddlePointSolver
from .operators import Operator
from .spectrum import finite_eigs
from .validation import as_dense, as_sparse, checked_arguments, positive

__all__ = ["DescriptorSystem", "ProjectedModel"]


@dataclass(frozen=True)
class ProjectedModel:
    """Dense model on an M-orthonormal basis ``T`` of ``ker Gᵀ``: ``ẋ = Â x + B̂ u``, ``y = Ĉ x``.

    ``Â = TᵀAT``, ``B̂ = TᵀB``, ``Ĉ = CT``, ``TᵀMT = I``; a velocity ``z`` in ``ker Gᵀ`` has
    coordinates ``x = TᵀM z`` and ``z = T x``; a feedback lifts as ``K = K̂ TᵀM``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    T: np.ndarray


class DescriptorSystem:
    """Sparse index-2 descriptor system of linearised incompressible flow, or a plain ODE.

    ``M z' = A z + G p + B u``, ``0 = Gᵀ z``, ``y = C z`` with ``z`` the velocity
    (``n_v`` unknowns) and ``p`` the pressure (``n_p`` unknowns).  With ``n_p = 0`` (``G`` with
    no columns) it is the ODE ``M z' = A z + B u``.

    Parameters
    ----------
    M : sparse or array_like, (n_v, n_v)
        Symmetric positive definite mass matrix (checked by the pivots of an ``L D Lᵀ``
        factorisation, which the solvers reuse for their solves with ``M``).
    A : sparse or array_like, (n_v, n_v)
        System matrix.
    G : sparse or array_like, (n_v, n_p)
        Discrete gradient of full column rank (``Gᵀ z = 0`` is the discrete divergence).
    B : array_like, (n_v, n_r)
        Input matrix, at least one column.
    C : array_like, (n_a, n_v)
        Output matrix, at least one row.
    backend : {'auto', 'pardiso', 'superlu'}
        Sparse direct solver of the saddle-point layer.
    memory_budget : int, optional
        Positive number of bytes of cached factorisations (see
        :class:`~descriptorlqr.linalg.saddle.SaddlePointSolver`).
    check_rank : bool
        Check that ``G`` has full column rank (a dense QR, done only when ``n_p <= 2000``).
    search_shifts : sequence of complex, optional
        Where unstable eigenvalues of this system are expected (a flow model knows its
        shedding frequencies); the large-scale eigenvalue searches look there besides their own
        places (see :func:`~descriptorlqr.spectrum.unstable_eigenpairs`).
    D : array_like, (n_a, n_r), optional
        Feedthrough of the measured output, ``y = C z + D u`` (default zero).  A flow model under
        boundary control has one (:attr:`~descriptorlqr.flows.model.VonKarmanModel.feedthrough`).
        It is carried by :meth:`to_statespace` and the file formats; the LQR cost weighs
        ``C z`` as in the paper, so the Riccati solvers do not use it.

    All matrices are copied: the system never shares or changes the caller's arrays.

    Raises
    ------
    ControlDimension
        If the shapes do not fit, or ``B`` / ``C`` are empty.
    ControlArgument
        If an entry is complex or not finite, ``M`` is not symmetric positive definite, ``G``
        is rank deficient, or ``backend`` / ``memory_budget`` are invalid.

    Example
    -------
    >>> import numpy as np, scipy.sparse as sp
    >>> sys = DescriptorSystem(sp.eye(3), -np.eye(3), np.zeros((3, 0)), np.ones((3, 1)), np.ones((1, 3)))
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (3, 1, 1)
    """

    @checked_arguments
    def __init__(self, M, A, G, B, C, *, backend: str = "auto", memory_budget: int | None = None,
                 check_rank: bool = True, search_shifts=(), D=None):
        self.M = as_sparse("M", M)
        self.A = as_sparse("A", A)
        self.G = as_sparse("G", G)
        n_v = self.M.shape[0]
        if self.M.shape != (n_v, n_v) or n_v == 0:
            raise ControlDimension(f"M must be square and non-empty, got shape {self.M.shape}")
        if self.A.shape != (n_v, n_v):
            raise ControlDimension(f"A must have the shape of M {self.M.shape}, got {self.A.shape}")
        if self.G.shape[0] != n_v:
            raise ControlDimension(f"G must have {n_v} rows (like M), got shape {self.G.shape}")
        if self.G.shape[1] >= n_v:
            raise ControlDimension(f"G must have fewer columns than rows (n_p < n_v), got shape {self.G.shape}")
        self._B = as_dense("B", B, n_v, rows=True)
        self._C = as_dense("C", C, n_v, rows=False)
        self._D = self._checked_feedthrough(D)
        if memory_budget is not None and not (isinstance(memory_budget, numbers.Real) and memory_budget > 0):
            raise ControlArgument(f"memory_budget must be a positive number of bytes, got {memory_budget!r}")
        asym = abs(self.M - self.M.T).max() if self.M.nnz else 0.0
        scale = abs(self.M).max() if self.M.nnz else 1.0
        if asym > 1e-12 * scale:
            raise ControlArgument(f"M must be symmetric: max |M - Mᵀ| = {asym:.3e} (scale {scale:.3e})")
        try:
            mass_factor = spd_factorize(self.M)
        except SolverError as exc:
            raise ControlArgument(f"M must be symmetric positive definite, but {exc}") from None
        if check_rank and 0 < self.n_p <= 2000:
            r = np.linalg.matrix_rank(self.G.toarray())
            if r < self.n_p:
                raise ControlArgument(f"G must have full column rank {self.n_p}, but its rank is {r}")
        try:
            self.search_shifts = tuple(complex(s) for s in np.atleast_1d(search_shifts))
        except (TypeError, ValueError):
            raise ControlArgument(f"search_shifts must be complex numbers, got {search_shifts!r}") from None
        self._mass_factor = mass_factor
        self.operator = self._make_operator(backend, memory_budget)
        self._projected = None

    def _make_operator(self, backend: str, memory_budget: int | None) -> Operator:
        """The operator of these matrices: saddle-point solves, or plain ones without constraint."""
        try:
            if self.n_p == 0:
                return ODEOperator(self.M, self.A, backend=backend, memory_budget=memory_budget,
                                   mass_factor=self._mass_factor)
            return SaddlePointSolver(self.M, self.A, self.G, backend=backend, memory_budget=memory_budget,
                                     mass_factor=self._mass_factor)
        except ValueError as exc:
            raise ControlArgument(f"backend: {exc}") from None

    def with_backend(self, backend: str) -> DescriptorSystem:
        """The same system with a fresh operator on another sparse direct solver (``self`` is unchanged).

        Example
        -------
        >>> from descriptorlqr.synthetic import random_ode
        >>> random_ode(10, seed=0).with_backend("superlu").operator.backend
        'superlu'
        """
        other = copy.copy(self)
        other._mass_factor = None  # each operator owns its factorisations: one may evict or release them
        other.operator = other._make_operator(backend, self.operator.memory_budget)
        return other

    def with_io(self, B=None, C=None) -> DescriptorSystem:
        """The same dynamics with other inputs ``B`` and/or outputs ``C`` (and a zero ``D``).

        The copy shares this system's operator, so cached factorisations serve both; a dense
        projected model, if made, keeps its basis.

        Example
        -------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(10, seed=0)
        >>> other = sys.with_io(C=sys.C[:1])
        >>> other.noutputs, other.operator is sys.operator
        (1, True)
        """
        other = copy.copy(self)
        other._B = self._B if B is None else as_dense("B", B, self.n_v, rows=True)
        other._C = self._C if C is None else as_dense("C", C, self.n_v, rows=False)
        other._D = np.zeros((other.noutputs, other.ninputs))
        if self._projected is not None:
            T = self._projected.T
            other._projected = ProjectedModel(self._projected.A, T.T @ other._B, other._C @ T, T)
        return other

    # -- inputs and outputs ---------------------------------------------------------------
    @property
    def B(self) -> np.ndarray:
        """Input matrix ``(n_v, n_r)``; assigning validates it like the constructor."""
        return self._B

    @B.setter
    def B(self, value) -> None:
        B = as_dense("B", value, self.n_v, rows=True)
        self._D = self._resized_feedthrough(self.noutputs, B.shape[1])
        self._B = B
        self._projected = None

    @property
    def C(self) -> np.ndarray:
        """Output matrix ``(n_a, n_v)``; assigning validates it like the constructor."""
        return self._C

    @C.setter
    def C(self, value) -> None:
        C = as_dense("C", value, self.n_v, rows=False)
        self._D = self._resized_feedthrough(C.shape[0], self.ninputs)
        self._C = C
        self._projected = None

    @property
    def D(self) -> np.ndarray:
        """Feedthrough ``(n_a, n_r)`` of ``y = C z + D u``; assigning validates it."""
        return self._D

    @D.setter
    def D(self, value) -> None:
        self._D = self._checked_feedthrough(value)

    def _checked_feedthrough(self, D) -> np.ndarray:
        if D is None:
            return np.zeros((self.noutputs, self.ninputs))
        if np.shape(D) != (self.noutputs, self.ninputs):
            raise ControlDimension(f"D must have shape (n_a, n_r) = {(self.noutputs, self.ninputs)}, "
                                   f"got {np.shape(D)}")
        return as_dense("D", D, self.noutputs, rows=True)

    def _resized_feedthrough(self, n_a: int, n_r: int) -> np.ndarray:
        """A zero ``D`` follows new sizes of ``B`` or ``C``; a non-zero one must be reassigned first."""
        if self._D.shape == (n_a, n_r):
            return self._D
        if np.any(self._D):
            raise ControlDimension(f"the new B or C needs D of shape {(n_a, n_r)}, but D is a non-zero "
                                   f"{self._D.shape}: assign sys.D first")
        return np.zeros((n_a, n_r))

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
                f"noutputs={self.noutputs}, backend={self.operator.backend!r})")

    # -- projections --------------------------------------------------------------------
    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """Discrete Leray projection ``Πᵀ v`` (one saddle-point solve per column)."""
        return self.operator.project_velocity(self._check_rows("v", v))

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """Dual projection ``Π f`` of right-hand sides (one saddle-point solve per column)."""
        return self.operator.project_dual(self._check_rows("f", f))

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
        return finite_eigs(self, k=k, sigma=sigma, K=K, vectors=vectors)

    # -- dense projected model ----------------------------------------------------------
    def projected(self, max_states: int = 3000) -> ProjectedModel:
        """Dense projected model (cached) on an M-orthonormal basis ``T`` of ``ker Gᵀ``.

        Raises
        ------
        ControlDimension
            If ``n_v − n_p`` exceeds ``max_states`` (it costs dense ``O(n_v³)`` work).

        Example
        -------
        >>> from descriptorlqr.synthetic import random_index2
        >>> random_index2(30, 5).projected().A.shape
        (25, 25)
        """
        if self.nstates > max_states:
            raise ControlDimension(
                f"the dense projected model is for small systems: n_v - n_p = {self.nstates} > "
                f"max_states = {max_states}"
            )
        if self._projected is None:
            T = projection.mass_orthonormal_nullspace(self.M, self.G)
            self._projected = ProjectedModel(T.T @ (self.A @ T), T.T @ self.B, self.C @ T, T)
        return self._projected

    def to_statespace(self, max_states: int = 3000):
        """Dense projected model as a ``control.StateSpace`` ``(TᵀAT, TᵀB, CT, D)``.

        The basis is stored as ``sys.basis`` on the returned object (``z = T x̂``, ``x̂ = TᵀM z``);
        see :meth:`projected`.

        Example
        -------
        >>> import control
        >>> ss = control.rss(4, 2, 1, strictly_proper=False)
        >>> back = DescriptorSystem.from_statespace(ss).to_statespace()
        >>> bool(abs(control.evalfr(back, 1j) - control.evalfr(ss, 1j)).max() < 1e-10)
        True
        """
        import control

        p = self.projected(max_states)
        ss = control.StateSpace(p.A, p.B, p.C, self.D)
        ss.basis = p.T
        return ss

    @classmethod
    def from_statespace(cls, ss, **options) -> DescriptorSystem:
        """The plain ODE (``M = I``, no pressure) of a continuous-time python-control ``StateSpace``.

        ``options`` are those of the constructor (``backend``, ``memory_budget``, ``search_shifts``).

        Example
        -------
        >>> import control
        >>> sys = DescriptorSystem.from_statespace(control.ss([[1.0]], [[1.0]], [[1.0]], [[0.5]]))
        >>> sys.nstates, sys.D.tolist()
        (1, [[0.5]])
        """
        missing = [name for name in ("A", "B", "C", "D") if not hasattr(ss, name)]
        if missing:
            raise ControlArgument(f"ss must be a python-control StateSpace, got {type(ss).__name__} "
                                  f"without {missing}")
        if getattr(ss, "dt", 0) not in (0, None):
            raise ControlArgument(f"ss must be a continuous-time system (dt = 0), got dt = {ss.dt}")
        return cls.from_arrays(ss.A, ss.B, ss.C, ss.D, **options)

    @classmethod
    def from_arrays(cls, A, B, C, D=None, *, M=None, **options) -> DescriptorSystem:
        """The ODE ``M x' = A x + B u``, ``y = C x + D u`` from plain (dense or sparse) arrays; ``M = I`` by default.

        Example
        -------
        >>> sys = DescriptorSystem.from_arrays([[0.5, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]])
        >>> sys.n_p, sys.nstates
        (0, 2)
        """
        A = as_sparse("A", A)
        M = sp.identity(A.shape[0], format="csr") if M is None else M
        return cls(M, A, np.zeros((A.shape[0], 0)), B, C, D=D, **options)

    def nullspace_basis(self) -> np.ndarray:
        """Dense M-orthonormal basis ``T`` of ``ker Gᵀ`` (cached; small systems only)."""
        return self.projected().T

    # -- the dual system ------------------------------------------------------------------
    def dual(self, Bw: np.ndarray | None = None, qw: float = 1.0, rv: float = 1.0) -> DescriptorSystem:
        """The dual system ``(M, Aᵀ, G, Cᵀ/√rv, √qw Bwᵀ)``, whose LQR feedback is ``(L √rv)ᵀ`` (see :func:`lqe`).

        Its solves are the non-transposed ones of this system, on an operator of the same backend.

        Example
        -------
        >>> from descriptorlqr.synthetic import random_ode
        >>> random_ode(10, seed=0).dual(rv=0.5).ninputs
        3
        """
        qw, rv = positive("qw", qw), positive("rv", rv)
        Bw = self.B if Bw is None else as_dense("Bw", Bw, self.n_v, rows=True)
        return DescriptorSystem(self.M, self.A.T, self.G, self.C.T / np.sqrt(rv), np.sqrt(qw) * Bw.T,
                                backend=self.operator.backend, memory_budget=self.operator.memory_budget,
                                check_rank=False, search_shifts=self.search_shifts)

    # -- control (thin wrappers) ---------------------------------------------------------
    def lqr(self, Q=None, R=None, **kwargs):
        """Riccati feedback; see :func:`descriptorlqr.lqr` (``sys.lqr(lam=2)`` is the paper's weight)."""
        return lqr(self, Q, R, **kwargs)

    def lqe(self, Bw: np.ndarray | None = None, qw: float = 1.0, rv: float = 1.0, **kwargs):
        """Observer (Kalman) gain; see :func:`descriptorlqr.lqe`."""
        return lqe(self, Bw, qw, rv, **kwargs)

    def lqg(self, lam: float = 1.0, **kwargs):
        """LQG compensator (K and L); see :func:`descriptorlqr.compensator.lqg`."""
        return lqg(self, lam=lam, **kwargs)

    def care(self, Q=None, R=None, **kwargs):
        """Solve the projected GARE; see :func:`descriptorlqr.care`."""
        return care(self, Q, R, **kwargs)

    def lyap(self, W: np.ndarray, **kwargs):
        """Projected Lyapunov equation; see :func:`descriptorlqr.lyap`."""
        return lyap(self, W, **kwargs)

    def bernoulli(self, **kwargs):
        """Projected Bernoulli equation on the unstable eigenspace; see :func:`descriptorlqr.bernoulli`."""
        return bernoulli(self, **kwargs)

    def stabilize(self, **kwargs) -> np.ndarray:
        """Initial stabilising feedback ``K0``; see :func:`descriptorlqr.stabilize`."""
        return stabilize(self, **kwargs)
