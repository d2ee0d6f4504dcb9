"""``DescriptorSystem``: the index-2 system ``M z' = A z + G p + B u, 0 = Gᵀ z, y = C z`` (or an ODE)."""

from __future__ import annotations

import copy
import functools
import hashlib
import numbers
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import lti
from .compensator import lqg
from .equations.api import care, lqr
from .equations.bernoulli import bernoulli, stabilize
from .equations.filter import lqe
from .equations.lyapunov import lyap
from .errors import ControlArgument, ControlDimension, SolverError
from .linalg import projection
from .linalg.backends import spd_factorize
from .linalg.feedback import FeedbackOperator
from .linalg.ode import ODEOperator
from .linalg.rank import RANK_GAP, column_rank_gap
from .linalg.saddle import SaddlePointSolver
from .operators import Operator, TransposedOperator
from .spectrum import finite_eigs
from .validation import as_dense, as_sparse, checked_arguments, positive

__all__ = ["DescriptorSystem", "ProjectedModel"]


def _delegate(func, name: str | None = None):
    """``func`` as a method: the system is its first argument, and its documentation and signature are ``func``'s."""
    @functools.wraps(func)
    def method(self, *args, **kwargs):
        return func(self, *args, **kwargs)

    if name is not None:
        method.__name__ = method.__qualname__ = name
    return method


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
    no columns) it is the ODE ``M z' = A z + B u``.  All matrices are copied: the system never
    shares or changes the caller's arrays.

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
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver of the saddle-point layer.
    memory_budget : int, optional
        Positive number of bytes of cached factorisations (see
        :class:`~descriptorlqr.linalg.saddle.SaddlePointSolver`).
    check_rank : bool
        Check that ``G`` has full column rank (:func:`~descriptorlqr.linalg.rank.column_rank_gap`: a
        sparse factorisation of ``GᵀG`` and inverse iteration).
    search_shifts : sequence of complex, optional
        Where unstable eigenvalues of this system are expected (a flow model knows its
        shedding frequencies); the large-scale eigenvalue searches look there besides their own
        places (see :func:`~descriptorlqr.spectrum.unstable_eigenpairs`).
    D : array_like, (n_a, n_r), optional
        Feedthrough of the measured output, ``y = C z + D u`` (default zero).  A flow model under
        boundary control has one (:attr:`~descriptorlqr.flows.model.FlowModel.feedthrough`).
        It is carried by :meth:`to_statespace` and the file formats; the LQR cost weighs
        ``C z`` as in the paper, so the Riccati solvers do not use it.
    operator : Operator or callable, optional
        The :class:`~descriptorlqr.operators.Operator` the algorithms multiply and solve through,
        instead of the built-in one (``backend`` and ``memory_budget`` are then not taken): an
        instance, or a callable that makes one from the validated system (``operator(sys)``).
        Its ``apply_A`` and ``apply_M`` are checked against ``A`` and ``M`` on a random vector.

    Attributes
    ----------
    M, A, G : scipy.sparse.csr_matrix
        The (copied) matrices; for a closed loop of :meth:`feedback`, ``A`` is the open loop's
        sparse part and the system matrix is ``A − U Vᵀ`` (``lowrank_update``).
    B, C, D : ndarray
        Input, output and feedthrough matrices; assigning one validates it like the constructor.
    n_v, n_p : int
        Velocity and pressure unknowns.
    nstates, ninputs, noutputs : int
        ``n_v − n_p`` (the dimension of ``ker Gᵀ``), ``n_r`` and ``n_a``.
    operator : Operator
        Products, shifted solves and projections (``SaddlePointSolver`` for the index-2 system,
        ``ODEOperator`` for an ODE, or the one given; for a closed loop, a
        :class:`~descriptorlqr.linalg.feedback.FeedbackOperator` on it).
    lowrank_update : tuple of ndarray or None
        ``(U, V)`` of a closed loop (the system matrix is ``A − U Vᵀ``), ``None`` otherwise.
    search_shifts : tuple of complex
        Where the large-scale eigenvalue searches look besides their own places.

    Raises
    ------
    ControlDimension
        If the shapes do not fit, or ``B`` / ``C`` are empty.
    ControlArgument
        If an entry is complex or not finite, ``M`` is not symmetric positive definite, ``G``
        is rank deficient, or ``backend`` / ``memory_budget`` are invalid.

    Examples
    --------
    >>> import numpy as np, scipy.sparse as sp
    >>> sys = DescriptorSystem(sp.eye(3), -np.eye(3), np.zeros((3, 0)), np.ones((3, 1)), np.ones((1, 3)))
    >>> sys.nstates, sys.ninputs, sys.noutputs
    (3, 1, 1)
    """

    @checked_arguments
    def __init__(self, M, A, G, B, C, *, backend: str = "auto", memory_budget: int | None = None,
                 check_rank: bool = True, search_shifts=(), D=None, operator=None):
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
        if memory_budget is not None and (isinstance(memory_budget, bool | np.bool_)
                                          or not isinstance(memory_budget, numbers.Real)
                                          or not (np.isfinite(memory_budget) and memory_budget >= 1)):
            raise ControlArgument(f"memory_budget must be a finite number of bytes (at least 1), got {memory_budget!r}")
        asym = abs(self.M - self.M.T).max() if self.M.nnz else 0.0
        scale = abs(self.M).max() if self.M.nnz else 1.0
        if asym > 1e-12 * scale:
            raise ControlArgument(f"M must be symmetric: max |M - Mᵀ| = {asym:.3e} (scale {scale:.3e})")
        try:
            mass_factor = spd_factorize(self.M)
        except SolverError as exc:
            raise ControlArgument(f"M must be symmetric positive definite, but {exc}") from None
        if check_rank and self.n_p and (gap := column_rank_gap(self.G)) < RANK_GAP:
            raise ControlArgument(f"G must have full column rank {self.n_p}, but it is rank deficient: σ_min(G) / "
                                  f"σ_max(G) ≈ {gap:.1e} (below {RANK_GAP:g}; e.g. a pressure fixed only up to a "
                                  "constant when no boundary is an outflow)")
        try:
            self.search_shifts = tuple(complex(s) for s in np.atleast_1d(search_shifts))
        except (TypeError, ValueError):
            raise ControlArgument(f"search_shifts must be complex numbers, got {search_shifts!r}") from None
        self._mass_factor = mass_factor
        self._projected = None
        self._update = None  # (U, V) of a closed loop: the system matrix is A − U Vᵀ
        self._builtin_operator = operator is None
        if operator is None:
            self._operator = self._make_operator(backend, memory_budget)
        elif backend != "auto" or memory_budget is not None:
            raise ControlArgument("backend and memory_budget configure the built-in operators: give them to your "
                                  "operator instead of together with operator=")
        else:
            self._operator = self._checked_operator(operator)

    @property
    def operator(self) -> Operator:
        """The :class:`~descriptorlqr.operators.Operator` every algorithm multiplies and solves through."""
        return self._operator

    @property
    def lowrank_update(self) -> tuple[np.ndarray, np.ndarray] | None:
        """``(U, V)`` of a closed loop of :meth:`feedback` (the system matrix is ``A − U Vᵀ``), or ``None``."""
        return self._update

    def _open_loop_operator(self) -> Operator:
        """The operator of the sparse matrices ``(M, A, G)``, without a closed loop's low-rank part."""
        return self._operator.base if self._update is not None else self._operator

    def _wrapped(self, op: Operator) -> Operator:
        """``op`` (an operator of the sparse matrices) with this system's low-rank part, if any."""
        return op if self._update is None else FeedbackOperator(op, *self._update)

    @property
    def operator_is_builtin(self) -> bool:
        """Whether the operator is one of the package's (chosen by ``backend``), not one given by the user."""
        return self._builtin_operator

    def _checked_operator(self, operator) -> Operator:
        """``operator`` (or ``operator(self)`` for a factory), checked to multiply by this system's ``A`` and ``M``.

        ``A`` is the sparse part: a closed loop wraps the checked operator with its low-rank part.
        """
        op = operator if isinstance(operator, Operator) or not callable(operator) else operator(self)
        if not isinstance(op, Operator):
            missing = [name for name in Operator.__protocol_attrs__ if not hasattr(op, name)] \
                if hasattr(Operator, "__protocol_attrs__") else []
            raise ControlArgument(f"operator must implement descriptorlqr.operators.Operator (or be a callable that "
                                  f"returns one for the system), got {type(op).__name__}"
                                  + (f" without {sorted(missing)}" if missing else ""))
        if getattr(op, "n", None) != self.n_v:
            raise ControlDimension(f"operator.n must be n_v = {self.n_v}, got {getattr(op, 'n', None)!r}")
        x = np.random.default_rng(0).standard_normal(self.n_v)
        for name, product, matrix in (("apply_A", lambda: op.apply_A(x), self.A),
                                      ("apply_A(transpose=True)", lambda: op.apply_A(x, transpose=True), self.A.T),
                                      ("apply_M", lambda: op.apply_M(x), self.M)):
            y = np.asarray(product())
            bound = 1e-12 * np.linalg.norm(abs(matrix) @ np.abs(x)) + np.finfo(float).tiny
            if y.shape != x.shape or not np.linalg.norm(y - matrix @ x) <= bound:
                raise ControlArgument(f"operator.{name} does not multiply by this system's matrix (checked on a random "
                                      "vector): an operator must act on the system it is given to"
                                      + (" (for a closed loop, on the sparse M, A, G without the feedback)"
                                         if self._update is not None else ""))
        return self._wrapped(op)

    def with_operator(self, operator) -> DescriptorSystem:
        """The same system with another :class:`~descriptorlqr.operators.Operator` (``self`` is unchanged).

        Parameters
        ----------
        operator : Operator or callable
            An operator for this system's matrices, or a callable that makes one from the system
            (``operator(sys)``); its ``apply_A`` and ``apply_M`` are checked against ``A`` and ``M``
            (for a closed loop, the sparse ``A``: the system wraps it with its feedback).

        Returns
        -------
        DescriptorSystem
            A shallow copy that shares the matrices and uses ``operator``.

        Raises
        ------
        ControlArgument
            If ``operator`` lacks a method of the interface or multiplies by other matrices.
        ControlDimension
            If ``operator.n`` is not ``n_v``.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> from descriptorlqr.linalg.ode import ODEOperator
        >>> sys = random_ode(10, seed=0)
        >>> other = sys.with_operator(lambda s: ODEOperator(s.M, s.A, backend="superlu"))
        >>> other.operator.backend, sys.operator.backend
        ('superlu', 'superlu')
        """
        other = copy.copy(self)
        other._mass_factor = None
        other._operator = other._checked_operator(operator)
        other._builtin_operator = False
        return other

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

        Parameters
        ----------
        backend : {'auto', 'pardiso', 'superlu', 'petsc'}
            Sparse direct solver of the new operator.

        Returns
        -------
        DescriptorSystem
            A shallow copy that shares the matrices and owns a new operator.

        Raises
        ------
        ControlArgument
            If ``backend`` is unknown or not installed here.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> random_ode(10, seed=0).with_backend("superlu").operator.backend
        'superlu'
        """
        other = copy.copy(self)
        other._mass_factor = None  # each operator owns its factorisations: one may evict or release them
        other._operator = other._wrapped(other._make_operator(backend, self.operator.memory_budget))
        other._builtin_operator = True
        return other

    def with_io(self, B=None, C=None) -> DescriptorSystem:
        """The same dynamics with other inputs ``B`` and/or outputs ``C`` (and a zero ``D``).

        The copy shares this system's operator, so cached factorisations serve both; a dense
        projected model, if made, keeps its basis.

        Parameters
        ----------
        B : array_like, (n_v, n_r), optional
            New input matrix (default: this system's).
        C : array_like, (n_a, n_v), optional
            New output matrix (default: this system's).

        Returns
        -------
        DescriptorSystem
            The copy with the new inputs and outputs.

        Raises
        ------
        ControlDimension
            If ``B`` or ``C`` does not have ``n_v`` rows or columns, or is empty.
        ControlArgument
            If an entry is complex or not finite.

        Examples
        --------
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
        update = "" if self._update is None else f", feedback_rank={self._update[0].shape[1]}"
        return (f"DescriptorSystem(n_v={self.n_v}, n_p={self.n_p}, ninputs={self.ninputs}, "
                f"noutputs={self.noutputs}, backend={self.operator.backend!r}{update})")

    # -- projections --------------------------------------------------------------------
    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """Discrete Leray projection ``Πᵀ v`` (one saddle-point solve per column).

        Parameters
        ----------
        v : ndarray, (n_v,) or (n_v, k)
            Velocities.

        Returns
        -------
        ndarray
            ``Πᵀ v``, of the shape of ``v``, in ``ker Gᵀ``.

        Raises
        ------
        ControlDimension
            If ``v`` does not have ``n_v`` rows.
        ControlArgument
            If ``v`` has non-finite entries.
        SolverError
            If the saddle-point matrix cannot be factorised.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_index2
        >>> sys = random_index2(30, 5)
        >>> z = sys.project_velocity(np.ones(30))
        >>> bool(np.abs(sys.G.T @ z).max() < 1e-12)
        True
        """
        return self.operator.project_velocity(self._check_rows("v", v))

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """Dual projection ``Π f`` of right-hand sides (one saddle-point solve per column).

        Parameters
        ----------
        f : ndarray, (n_v,) or (n_v, k)
            Forces (right-hand sides of the momentum equation).

        Returns
        -------
        ndarray
            ``Π f``, of the shape of ``f``.

        Raises
        ------
        ControlDimension
            If ``f`` does not have ``n_v`` rows.
        ControlArgument
            If ``f`` has non-finite entries.
        SolverError
            If the saddle-point matrix cannot be factorised.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_index2
        >>> sys = random_index2(30, 5)
        >>> f = sys.project_dual(sys.B)
        >>> bool(np.allclose(sys.project_dual(f), f))  # a projection
        True
        """
        return self.operator.project_dual(self._check_rows("f", f))

    def _check_rows(self, name, x):
        x = np.asarray(x)
        if x.shape[0] != self.n_v:
            raise ControlDimension(f"{name} must have {self.n_v} rows, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ControlArgument(f"{name} has non-finite entries")
        return x

    # -- dense projected model ----------------------------------------------------------
    def projected(self, max_states: int = 3000) -> ProjectedModel:
        """Dense projected model (cached) on an M-orthonormal basis ``T`` of ``ker Gᵀ``.

        Parameters
        ----------
        max_states : int
            Refuse systems with more states than this.

        Returns
        -------
        ProjectedModel
            ``(Â, B̂, Ĉ, T)`` with ``Â = TᵀAT``, ``B̂ = TᵀB``, ``Ĉ = CT`` and ``TᵀMT = I``
            (a closed loop's ``Â = Tᵀ(A − U Vᵀ)T``).

        Raises
        ------
        ControlDimension
            If ``n_v − n_p`` exceeds ``max_states`` (it costs dense ``O(n_v³)`` work).

        Examples
        --------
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
            A = T.T @ (self.A @ T)
            if self._update is not None:
                U, V = self._update
                A = A - (T.T @ U) @ (V.T @ T)
            self._projected = ProjectedModel(A, T.T @ self.B, self.C @ T, T)
        return self._projected

    def to_statespace(self, max_states: int = 3000):
        """Dense projected model as a ``control.StateSpace`` ``(TᵀAT, TᵀB, CT, D)``.

        The basis is stored as ``sys.basis`` on the returned object (``z = T x̂``, ``x̂ = TᵀM z``);
        see :meth:`projected`.

        Parameters
        ----------
        max_states : int
            Refuse systems with more states than this.

        Returns
        -------
        control.StateSpace
            The projected model, with the basis ``T`` as ``.basis``.

        Raises
        ------
        ControlDimension
            If ``n_v − n_p`` exceeds ``max_states``.

        Examples
        --------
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

        Parameters
        ----------
        ss : control.StateSpace
            A continuous-time system (``dt = 0``).
        **options
            Options of the constructor (``backend``, ``memory_budget``, ``search_shifts``).

        Returns
        -------
        DescriptorSystem
            ``M = I``, ``A, B, C, D`` of ``ss`` and no pressure.

        Raises
        ------
        ControlArgument
            If ``ss`` is not a python-control ``StateSpace``, is discrete-time, has complex or
            non-finite entries, or an option is invalid.
        ControlDimension
            If ``ss`` has no input or no output.

        Examples
        --------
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

        Parameters
        ----------
        A : sparse or array_like, (n, n)
            System matrix.
        B : array_like, (n, n_r)
            Input matrix.
        C : array_like, (n_a, n)
            Output matrix.
        D : array_like, (n_a, n_r), optional
            Feedthrough (default zero).
        M : sparse or array_like, (n, n), optional
            Symmetric positive definite mass matrix (default the identity).
        **options
            Options of the constructor (``backend``, ``memory_budget``, ``search_shifts``).

        Returns
        -------
        DescriptorSystem
            The ODE, with ``G`` of no columns.

        Raises
        ------
        ControlDimension
            If the shapes do not fit.
        ControlArgument
            If an entry is complex or not finite, ``M`` is not symmetric positive definite, or an
            option is invalid.

        Examples
        --------
        >>> sys = DescriptorSystem.from_arrays([[0.5, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]])
        >>> sys.n_p, sys.nstates
        (0, 2)
        """
        A = as_sparse("A", A)
        M = sp.identity(A.shape[0], format="csr") if M is None else M
        return cls(M, A, np.zeros((A.shape[0], 0)), B, C, D=D, **options)

    def nullspace_basis(self) -> np.ndarray:
        """Dense M-orthonormal basis ``T`` of ``ker Gᵀ`` (cached; small systems only).

        Returns
        -------
        ndarray, (n_v, n_v − n_p)
            ``T`` with ``TᵀMT = I`` and ``GᵀT = 0``.

        Raises
        ------
        ControlDimension
            If the system has more than 3000 states (see :meth:`projected`).

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_index2
        >>> sys = random_index2(30, 5)
        >>> T = sys.nullspace_basis()
        >>> bool(np.allclose(T.T @ (sys.M @ T), np.eye(25)) and np.abs(sys.G.T @ T).max() < 1e-12)
        True
        """
        return self.projected().T

    # -- the dual system ------------------------------------------------------------------
    def dual(self, Bw: np.ndarray | None = None, qw: float = 1.0, rv: float = 1.0) -> DescriptorSystem:
        """The dual system ``(M, Aᵀ, G, Cᵀ/√rv, √qw Bwᵀ)``, whose LQR feedback is ``(L √rv)ᵀ`` (see :func:`lqe`).

        Its solves are the non-transposed ones of this system, on an operator of the same backend;
        a closed loop's dual has the transposed low-rank part (``Aᵀ − V Uᵀ``).

        Parameters
        ----------
        Bw : ndarray, (n_v, k), optional
            Process-noise input (default ``B``).
        qw, rv : float
            Process- and measurement-noise intensities (positive).

        Returns
        -------
        DescriptorSystem
            The dual system.

        Raises
        ------
        ControlArgument
            If ``qw`` or ``rv`` is not a positive number, or ``Bw`` has complex or non-finite entries.
        ControlDimension
            If ``Bw`` does not have ``n_v`` rows or has no column.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> random_ode(10, seed=0).dual(rv=0.5).ninputs
        3
        """
        qw, rv = positive("qw", qw), positive("rv", rv)
        Bw = self.B if Bw is None else as_dense("Bw", Bw, self.n_v, rows=True)
        if self._builtin_operator:
            options = {"backend": self.operator.backend, "memory_budget": self.operator.memory_budget}
        else:  # a user's operator: the dual's solves are its non-transposed ones
            options = {"operator": TransposedOperator(self._open_loop_operator())}
        dual = DescriptorSystem(self.M, self.A.T, self.G, self.C.T / np.sqrt(rv), np.sqrt(qw) * Bw.T,
                                check_rank=False, search_shifts=self.search_shifts, **options)
        if self._update is None:
            return dual
        U, V = self._update
        return dual._closed_loop(V, U, dual.B, dual.C, dual.D)

    # -- feedback ------------------------------------------------------------------------------
    def feedback(self, K, sign: int = -1, *, output: bool = False) -> DescriptorSystem:
        """The closed loop of the static feedback ``u = v + sign·K z`` (``output``: ``u = v + sign·K y``).

        The result keeps this system's sparse matrices and operator, and records the feedback as a
        low-rank part: its system matrix is ``A − U Vᵀ`` (``lowrank_update``; ``A + sign·B K``
        for state feedback), its operator a
        :class:`~descriptorlqr.linalg.feedback.FeedbackOperator` whose solves pass the low-rank
        part to this system's solves as their update (Sherman–Morrison–Woodbury): nothing is
        factorised anew, and the two systems share their factorisations.  Every method works on
        the closed loop (``lqr``, ``poles``, ``projected``, the responses, ``dual``, another
        ``feedback``); the file writers refuse it.  ``v`` is the new input.  With a feedthrough
        ``D``, state feedback gives the outputs ``y = (C + sign·D K) z + D v``, and output feedback
        solves the loop through ``D`` (see :func:`~descriptorlqr.lti.feedback_terms`).  Changing
        ``B`` of the closed loop later leaves its dynamics as they are.

        Parameters
        ----------
        K : array_like
            The gain: ``(n_r, n_v)`` for state feedback, ``(n_r, n_a)`` with ``output``.
        sign : {-1, 1}
            Negative (default) or positive feedback.
        output : bool
            Feed back the measured output ``y = C z + D u`` instead of the velocity.

        Returns
        -------
        DescriptorSystem
            The closed loop, input ``v``.

        Raises
        ------
        ControlArgument
            If ``sign`` is not ±1, ``K`` is complex or not finite, or the loop through ``D`` is
            singular.
        ControlDimension
            If ``K`` has the wrong shape.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_index2
        >>> sys = random_index2(40, 8, unstable=[0.3], seed=0)
        >>> K = sys.lqr(method="dense").K
        >>> closed = sys.feedback(K)
        >>> closed
        DescriptorSystem(n_v=40, n_p=8, ninputs=2, noutputs=3, backend='superlu', feedback_rank=2)
        >>> bool(closed.poles(k=1).real.max() < 0)
        True
        """
        t = lti.feedback_terms(self, K, sign, output=output)
        return self._closed_loop(t.U, t.V, t.B, t.C, t.D)

    def _closed_loop(self, U: np.ndarray, V: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray):
        """A copy whose system matrix gains ``− U Vᵀ`` (stacked onto a low-rank part it has), with ``B, C, D``."""
        U, V = np.array(U, dtype=float), np.array(V, dtype=float)
        other = copy.copy(self)
        other._update = (U, V) if self._update is None else (np.hstack([self._update[0], U]),
                                                              np.hstack([self._update[1], V]))
        other._operator = other._wrapped(self._open_loop_operator())
        other._B, other._C, other._D = B, C, D
        if self._projected is not None:  # the basis of ker Gᵀ is the open loop's
            T = self._projected.T
            other._projected = ProjectedModel(self._projected.A - (T.T @ U) @ (V.T @ T), T.T @ B, C @ T, T)
        return other

    def fingerprint(self) -> str:
        """A SHA-256 of the matrices ``M, A, G, B, C, D`` (and a closed loop's low-rank part).

        Checkpoints record it, so that a file written for one system is not resumed by another of
        the same shape.

        Returns
        -------
        str
            The hexadecimal digest.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> a, b = random_ode(5, seed=0), random_ode(5, seed=1)
        >>> a.fingerprint() == random_ode(5, seed=0).fingerprint(), a.fingerprint() == b.fingerprint()
        (True, False)
        """
        digest = hashlib.sha256()
        for mat in (self.M, self.A, self.G):
            csr = mat if mat.has_sorted_indices else mat.sorted_indices()
            digest.update(np.asarray(csr.shape, dtype=np.int64).tobytes())
            for part in (csr.indptr.astype(np.int64), csr.indices.astype(np.int64), csr.data):
                digest.update(np.ascontiguousarray(part).tobytes())
        for arr in (self.B, self.C, self.D, *(self._update or ())):
            digest.update(np.asarray(arr.shape, dtype=np.int64).tobytes())
            digest.update(np.ascontiguousarray(arr, dtype=float).tobytes())
        return digest.hexdigest()

    def with_integrators(self, integral_action) -> DescriptorSystem:
        """The system with the integrators ``ξ' = C_i z`` of python-control's ``integral_action=C_i`` in its state.

        ``M`` extends by the identity, ``A`` by the rows ``[C_i 0]``, and ``B``, ``G``, ``C`` (and a
        closed loop's low-rank part) by zeros: the state is ``(z, ξ)``, and a feedback has
        ``n_v + k`` columns, as in ``control.lqr(..., integral_action=C_i)``.

        Parameters
        ----------
        integral_action : array_like, (k, n_v)
            ``C_i``.

        Returns
        -------
        DescriptorSystem
            The augmented system (a new operator of the same backend).

        Raises
        ------
        ControlArgument
            If ``C_i`` has complex or non-finite entries, or the system has an operator of the user's
            (it cannot be extended).
        ControlDimension
            If ``C_i`` does not have ``n_v`` columns.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_index2
        >>> sys = random_index2(30, 5, seed=0)
        >>> aug = sys.with_integrators(sys.C[:1])
        >>> aug.n_v, aug.n_p, aug.nstates
        (31, 5, 26)
        """
        C_i = as_dense("integral_action", integral_action, self.n_v, rows=False)
        if not self.operator_is_builtin:
            raise ControlArgument("integral_action extends the system's matrices: this system has an operator of its "
                                  "own, which cannot be extended (build the system with integrators yourself)")
        k = C_i.shape[0]
        A = sp.bmat([[self.A, sp.csr_matrix((self.n_v, k))], [sp.csr_matrix(C_i), sp.csr_matrix((k, k))]],
                    format="csr")
        out = DescriptorSystem(sp.block_diag([self.M, sp.identity(k)], format="csr"), A,
                               sp.vstack([self.G, sp.csr_matrix((k, self.n_p))], format="csr"),
                               np.vstack([self.B, np.zeros((k, self.ninputs))]),
                               np.hstack([self.C, np.zeros((self.noutputs, k))]), D=self.D, check_rank=False,
                               backend=self.operator.backend, search_shifts=self.search_shifts)
        if self._update is None:
            return out
        U, V = (np.vstack([W, np.zeros((k, W.shape[1]))]) for W in self._update)
        return out._closed_loop(U, V, out.B, out.C, out.D)

    # -- the solvers, with this system as their first argument --------------------------------
    lqr = _delegate(lqr)
    care = _delegate(care)
    lqe = _delegate(lqe)
    lqg = _delegate(lqg)
    lyap = _delegate(lyap)
    bernoulli = _delegate(bernoulli)
    stabilize = _delegate(stabilize)
    eigs = _delegate(finite_eigs, "eigs")
    poles = _delegate(lti.poles)
    evalfr = _delegate(lti.evalfr)
    frequency_response = _delegate(lti.frequency_response)
    dcgain = _delegate(lti.dcgain)
    forced_response = _delegate(lti.forced_response)
    step_response = _delegate(lti.step_response)
    initial_response = _delegate(lti.initial_response)
