"""The one interface between a system and the algorithms: products, shifted solves, projections.

Every algorithm in :mod:`descriptorlqr.equations` and :mod:`descriptorlqr.spectrum` reaches the
matrices' solves through an :class:`Operator` (``sys.operator``) and nothing else: no algorithm
factorises, reads a backend's internals or changes the operator's settings.  Two implementations
exist: :class:`~descriptorlqr.linalg.saddle.SaddlePointSolver` for the index-2 system (every solve
a saddle-point solve, never the Leray projector itself) and
:class:`~descriptorlqr.linalg.ode.ODEOperator` for ``G`` with no columns (sparse LU of ``A + qM``,
no saddle matrix).  Another (a PETSc one) implements the same methods and is chosen in
:class:`~descriptorlqr.system.DescriptorSystem`; ``equations/`` does not change.

The state space is ``ker Gᵀ`` (all of ``ℝⁿ`` for an ODE).  Vectors are velocities (``n`` rows);
right-hand sides of solves are forces (also ``n`` rows; their constraint part is zero).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .errors import SolverError

__all__ = ["Operator", "FactorCost", "TransposedOperator", "feedback_update", "mass_product", "real_pole",
           "SINGULAR_GROWTH", "POLE_FRACTIONS"]


@dataclass(frozen=True)
class FactorCost:
    """What the factorisations of an operator hold in memory, for sizing a shift cycle.

    Attributes
    ----------
    factor_bytes : int
        One real factorisation of the shifted matrix (measured at ``q = 0``).
    shared_bytes : int
        Held besides, once, by all factorisations of one data type (PARDISO's shared analysis).
    budget_bytes : int
        What the cache of factorisations may hold together.
    complex_ratio : float
        Bytes of a complex factorisation over those of a real one (default 2: the values double;
        more for MUMPS, which factorises a complex matrix in the real form of twice the size).
    factor_flops : float or None
        Floating-point operations of that real factorisation, where the solver counts them
        (PARDISO, MUMPS); ``None`` otherwise.
    substitution_flops : float or None
        Operations of one forward and backward substitution with it per right-hand side column
        (two per factor entry); ``None`` where ``factor_flops`` is.
    """

    factor_bytes: int
    shared_bytes: int
    budget_bytes: int
    complex_ratio: float = 2.0
    factor_flops: float | None = None
    substitution_flops: float | None = None


def feedback_update(K: np.ndarray | None, B: np.ndarray, transpose: bool):
    """The low-rank update ``(U, V)`` with ``U Vᵀ = Kᵀ Bᵀ`` (``transpose``) or ``B K``, or ``None`` without ``K``.

    A solve with the closed-loop matrix ``Aᵀ − KᵀBᵀ + qM`` is ``operator.solve(q, rhs,
    update=feedback_update(K, B, True))``.

    Example
    -------
    >>> U, V = feedback_update(np.ones((1, 3)), np.ones((3, 1)), transpose=True)
    >>> U.shape, V.shape
    ((3, 1), (3, 1))
    """
    if K is None:
        return None
    return (K.T, B) if transpose else (B, K.T)


class _MassProduct:
    """``M @ X`` by an operator's ``apply_M``, for routines written for a matrix."""

    def __init__(self, operator):
        self._apply = operator.apply_M

    def __matmul__(self, X: np.ndarray) -> np.ndarray:
        return self._apply(X)


def mass_product(operator) -> _MassProduct:
    """An object whose ``@`` is the operator's ``apply_M``: the mass matrix for the low-rank routines of ``linalg``.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(5, mass="spd", seed=0)
    >>> x = np.ones(5)
    >>> bool(np.allclose(mass_product(sys.operator) @ x, sys.M @ x))
    True
    """
    return _MassProduct(operator)


@runtime_checkable
class Operator(Protocol):
    """What an algorithm may ask of a system's matrices.

    Attributes
    ----------
    n : int
        Rows of a state vector (velocities).
    backend : str
        Name of the sparse direct solver.
    memory_budget : int
        Bytes the cached factorisations may hold together.
    refine_tol : float
        Relative residual every solve reaches unless asked for less (``refine_tol=``).
    stats
        Counters of the factorisations and solves (``stats.as_dict()`` goes into histories).
    """

    n: int
    backend: str
    memory_budget: int
    refine_tol: float
    stats: object

    def apply_A(self, V: np.ndarray, *, transpose: bool = False) -> np.ndarray:
        """``A V`` (or ``Aᵀ V``)."""

    def apply_M(self, V: np.ndarray) -> np.ndarray:
        """``M V``."""

    def solve(self, q: complex, rhs: np.ndarray, *, transpose: bool = True, update=None,
              refine_tol: float | None = None) -> np.ndarray:
        """The ``x`` in ``ker Gᵀ`` with ``(Aᵀ + qM − U Vᵀ) x − rhs ∈ range G`` (``transpose``; else ``A``).

        ``update`` is ``(U, V)`` or ``None``; it never enters a factorisation
        (Sherman–Morrison–Woodbury), and a solve it makes inaccurate raises
        :class:`~descriptorlqr.errors.ShiftError`.
        """

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``T Tᵀ rhs`` for an M-orthonormal basis ``T`` of ``ker Gᵀ`` (the projected ``M⁻¹``)."""

    def solve_plain_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``M⁻¹ rhs`` without the constraint."""

    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """``Πᵀ v``: the M-orthogonal projection of velocities onto ``ker Gᵀ``."""

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """``Π f``: the dual projection of forces."""

    def factor_cost(self) -> FactorCost:
        """Memory one factorisation takes (makes the one at ``q = 0`` if it is not cached)."""

    def release(self, q: complex, *, transpose: bool = True) -> None:
        """Free the factorisation at shift ``q`` now (a shift that will not be used again)."""

    def prefer(self, shifts, *, transpose: bool = True) -> None:
        """Keep the factorisations at ``shifts`` (and the mass matrix's) cached before the others."""

    def clear(self) -> None:
        """Free every cached factorisation."""

    def anchor_shift(self, dtype) -> complex:
        """A shift on the scale of the matrices, at which ``A + qM`` is regular in practice."""


class TransposedOperator:
    """The operator of the transposed pencil ``(Aᵀ, M)`` from that of ``(A, M)``: products and solves swap their form.

    The dual system of :meth:`~descriptorlqr.system.DescriptorSystem.dual` has ``Aᵀ`` for ``A``;
    with an operator of the user's it solves through this view, which shares the operator's
    factorisations.

    Parameters
    ----------
    operator : Operator
        The operator of the original system.

    Example
    -------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(6, seed=0)
    >>> x = np.ones(6)
    >>> bool(np.allclose(TransposedOperator(sys.operator).apply_A(x), sys.A.T @ x))
    True
    """

    def __init__(self, operator):
        self._op = operator
        self.n, self.backend = operator.n, operator.backend

    @property
    def memory_budget(self) -> int:
        return self._op.memory_budget

    @property
    def refine_tol(self) -> float:
        return self._op.refine_tol

    @property
    def stats(self):
        return self._op.stats

    def apply_A(self, V: np.ndarray, *, transpose: bool = False) -> np.ndarray:
        """``Aᵀ V`` (or ``A V``) of the original ``A``."""
        return self._op.apply_A(V, transpose=not transpose)

    def apply_M(self, V: np.ndarray) -> np.ndarray:
        """``M V``."""
        return self._op.apply_M(V)

    def solve(self, q: complex, rhs: np.ndarray, *, transpose: bool = True, update=None,
              refine_tol: float | None = None) -> np.ndarray:
        """The original operator's solve of the other form."""
        return self._op.solve(q, rhs, transpose=not transpose, update=update, refine_tol=refine_tol)

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``T Tᵀ rhs`` (the mass matrix is symmetric: the same for both forms)."""
        return self._op.solve_mass(rhs)

    def solve_plain_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``M⁻¹ rhs``."""
        return self._op.solve_plain_mass(rhs)

    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """``Πᵀ v``."""
        return self._op.project_velocity(v)

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """``Π f``."""
        return self._op.project_dual(f)

    def factor_cost(self) -> FactorCost:
        """The original operator's."""
        return self._op.factor_cost()

    def release(self, q: complex, *, transpose: bool = True) -> None:
        """Free the original operator's factorisation of the other form at ``q``."""
        self._op.release(q, transpose=not transpose)

    def prefer(self, shifts, *, transpose: bool = True) -> None:
        """Keep the original operator's factorisations of the other form at ``shifts``."""
        self._op.prefer(shifts, transpose=not transpose)

    def clear(self) -> None:
        """Free every cached factorisation of the original operator."""
        self._op.clear()

    def anchor_shift(self, dtype) -> complex:
        """The original operator's."""
        return self._op.anchor_shift(dtype)


#: A solve at ``q`` whose solution grows by more than this over ``‖rhs‖ / |anchor|`` (the scale of
#: ``A`` against ``M``) has lost all but a few digits: ``A + qM`` is singular in double precision
#: (an integrator, a periodic Laplacian), however its factorisation went.
SINGULAR_GROWTH = 1e12
#: The real shifts :func:`real_pole` tries after ``q = 0``, as fractions of the anchor shift
#: ``−τ`` (``τ = ‖A‖₁/‖M‖₁``): next to the origin first, where the inner eigenvalues are.
POLE_FRACTIONS = (1e-3, 1e-1, 1.0)

_POLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _growth(operator, q: float, v: np.ndarray, scale: float) -> float:
    try:
        x = operator.solve(q, operator.apply_M(v), transpose=True)
    except SolverError:
        return float("inf")
    size = float(np.sqrt(abs(np.vdot(x, operator.apply_M(x)))))
    return size * scale if np.isfinite(size) else float("inf")


def real_pole(operator, seed: int = 0) -> float:
    """The real ``q`` nearest 0 at which ``A + qM`` is regular in practice: ``0.0`` unless ``A`` is singular.

    What the inverse Arnoldi of the shift set-up and the searches near the origin solve with.
    ``q = 0`` is kept unless its solve fails or grows by more than :data:`SINGULAR_GROWTH`
    (one solve of a smooth random force); then the first of :data:`POLE_FRACTIONS` of the
    anchor shift that passes the same test.  The answer is remembered per operator.

    Parameters
    ----------
    operator : Operator
        The system's operator.
    seed : int
        Seed of the probe.

    Returns
    -------
    float
        The shift ``q`` (``A + qM``; the eigenvalue pole of shift-and-invert is ``−q``).

    Raises
    ------
    SolverError
        If no candidate is regular (``A + qM`` singular at all of them).

    Example
    -------
    >>> from descriptorlqr.hard_systems import double_integrator
    >>> real_pole(double_integrator().operator)
    -0.001
    """
    try:
        return _POLES[operator]
    except (KeyError, TypeError):
        pass
    rng = np.random.default_rng(seed)
    v = operator.solve_mass(operator.apply_M(rng.standard_normal(operator.n)))
    v /= max(float(np.sqrt(abs(np.vdot(v, operator.apply_M(v))))), np.finfo(float).tiny)
    tau = abs(float(np.real(operator.anchor_shift(np.float64)))) or 1.0
    for q in (0.0, *(-tau * f for f in POLE_FRACTIONS)):
        if _growth(operator, q, v, tau) <= SINGULAR_GROWTH:
            try:
                _POLES[operator] = q
            except TypeError:  # an operator that takes no weak reference: not remembered
                pass
            return q
    raise SolverError(f"A + qM is singular at q = 0 and at every trial shift {[-tau * f for f in POLE_FRACTIONS]}")
