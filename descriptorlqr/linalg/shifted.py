"""What both built-in operators share: cached factorisations of the shifted matrices, solves with them, updates by SMW.

:class:`ShiftedOperator` implements the :class:`~descriptorlqr.operators.Operator` interface
except the mass solves and the projections, which differ between the index-2 system
(:class:`~descriptorlqr.linalg.saddle.SaddlePointSolver`) and the ODE
(:class:`~descriptorlqr.linalg.ode.ODEOperator`).  Its parts: the matrices
(:class:`~descriptorlqr.linalg.assembly.SaddleMatrices`), the backend's way of factorising
(:func:`~descriptorlqr.linalg.backends.factorizer`: shared PARDISO analyses, or one
factorisation per matrix), the cache under a memory budget
(:class:`~descriptorlqr.linalg.cache.FactorCache`) and the low-rank updates
(:class:`~descriptorlqr.linalg.smw.LowRankUpdates`, whose data exist only for a cached
factorisation).
"""

from __future__ import annotations

import logging
import time

import numpy as np

from ..errors import SolverError
from ..operators import FactorCost
from .assembly import SaddleMatrices, cache_key
from .backends import REFINE_TOL, factorizer, resolve_backend
from .cache import CacheStats, FactorCache
from .memory import default_memory_budget
from .smw import LowRankUpdates

__all__ = ["ShiftedOperator"]

log = logging.getLogger(__name__)


class ShiftedOperator:
    """Cached solves with the shifted matrices of ``matrices``, with an optional low-rank update.

    Parameters
    ----------
    matrices : SaddleMatrices
        The matrices (saddle matrices, or ``A(ᵀ) + qM`` for an ODE).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver; ``'auto'`` prefers PARDISO above a size.
    memory_budget : int, optional
        Bytes the cached factorisations may hold together (default
        :func:`~descriptorlqr.linalg.memory.default_memory_budget`).
    mass_factor : object, optional
        A factorisation of ``M`` to solve with (the one that checked ``M`` positive definite).

    Raises
    ------
    ValueError
        If ``backend`` is unknown or unavailable, or ``memory_budget`` is not positive.

    Example
    -------
    >>> import scipy.sparse as sp
    >>> op = ShiftedOperator(SaddleMatrices(sp.eye(3), -2.0 * sp.eye(3), sp.csr_matrix((3, 0))), "superlu")
    >>> op.solve(0.0, np.ones(3))
    array([-0.5, -0.5, -0.5])
    """

    def __init__(self, matrices: SaddleMatrices, backend: str = "auto", memory_budget: int | None = None,
                 mass_factor=None):
        self.matrices = matrices
        self.M, self.A, self.G = matrices.M, matrices.A, matrices.G
        self.n_v, self.n_p = matrices.n_v, matrices.n_p
        self.n = self.n_v
        self.refine_tol = REFINE_TOL
        self.backend = resolve_backend(backend, matrices.size)
        budget = int(memory_budget if memory_budget is not None else default_memory_budget())
        if budget <= 0:
            raise ValueError(f"memory_budget must be positive, got {memory_budget!r}")
        self.stats = CacheStats()
        self._factorizer = factorizer(self.backend, self.stats)
        self.updates = LowRankUpdates(matrices, self.raw_solve, self.stats)
        self._cache = FactorCache(budget, self.stats, shared_bytes=self._factorizer.shared_bytes,
                                  on_discard=self.updates.forget)
        self._real_factor = None  # bytes and operations of the first real factorisation (one analysis sizes all)
        if mass_factor is not None:
            self._cache.seed(cache_key("plain_mass", 0.0), mass_factor)

    @property
    def memory_budget(self) -> int:
        """Bytes the cached factorisations may hold together (settable)."""
        return self._cache.memory_budget

    @memory_budget.setter
    def memory_budget(self, value: int) -> None:
        self._cache.memory_budget = int(value)

    @property
    def cached_bytes(self) -> int:
        """Bytes held by the cached factorisations and their shared analyses."""
        return self._cache.cached_bytes

    # -- factorisations ------------------------------------------------------------------------
    def factor(self, form: str, q: complex = 0.0):
        """The (cached) factorisation of ``form`` in ``{'T', 'N', 'mass', 'plain_mass'}`` at shift ``q``.

        The solves never ask for ``'N'`` when ``M = Mᵀ`` (they solve transposed with the ``'T'``
        factorisation); an explicit ``factor('N', q)`` still makes its own.
        """
        key = cache_key(form, q)
        cached = self._cache.hit(key)
        if cached is not None:
            return cached
        self.stats.misses += 1
        t0 = time.perf_counter()
        pattern = anchor = None
        if form in ("T", "N"):
            shifted = self.matrices.shifted(form)
            pattern = shifted.pattern

            def anchor(dtype):
                return shifted.matrix(self.anchor_shift(dtype))
        try:
            fac = self._factorizer.factorize(form, self.matrices.matrix(key), pattern=pattern, anchor=anchor)
        except SolverError as exc:
            raise SolverError(f"saddle-point matrix ({form}, q={key[1]}) could not be factorised: {exc}") from None
        self.stats.factor_seconds += time.perf_counter() - t0
        self._cache.put(key, fac)
        return fac

    def anchor_shift(self, dtype) -> complex:
        """The shift shared analyses are made on: ``−τ(1 + i)`` (real: ``−τ``), ``τ = ‖A‖₁ / ‖M‖₁``.

        A shift that balances the two blocks: the matching and scaling of an analysis made there
        serve every later shift (``docs/benchmarks.md``, "Sparse direct solvers").
        """
        tau = self.matrices.tau()
        return -tau * (1 + 1j) if np.dtype(dtype).kind == "c" else -tau

    def _repaired(self, form: str, q: complex, fac):
        """A replacement (now cached) for ``fac``, whose solves refinement could not make accurate; ``None`` if none."""
        key = cache_key(form, q)
        t0 = time.perf_counter()
        new = self._factorizer.repair(form, key[1], fac, self.matrices.matrix(key))
        if new is None:
            return None
        self.stats.factor_seconds += time.perf_counter() - t0
        self._cache.put(key, new)  # releases fac and the SMW data built on it
        return new

    def factor_cost(self) -> FactorCost:
        """One real factorisation of the transposed form and the shared analyses of that form.

        The factorisation is at ``q = 0``, or at the anchor shift where ``A`` is singular (the
        sizes are those of any real shift).

        The factorisation is made once, on the first call: later calls reuse its size instead of
        asking for it again, which would make it the most recently used and evict the others.
        """
        if self._real_factor is None:
            try:
                fac = self.factor("T", 0.0)
            except SolverError:  # A singular: any real shift has the same pattern and sizes
                fac = self.factor("T", self.anchor_shift(np.float64))
            self._real_factor = (fac.nbytes, fac.flops, fac.substitution_flops)
        nbytes, flops, substitution = self._real_factor
        return FactorCost(nbytes, self._factorizer.analysis_bytes("T"), self.memory_budget,
                          self._factorizer.complex_ratio, flops, substitution)

    def release(self, q: complex, *, transpose: bool = True) -> None:
        """Free the cached factorisation at shift ``q`` now (no-op if none is cached): a shift not used again."""
        form = "T" if transpose or self.matrices.forms_share else "N"
        self._cache.discard(cache_key(form, q))

    def prefer(self, shifts, *, transpose: bool = True) -> None:
        """Mark the cached factorisations at ``shifts`` and the mass matrix's as the most recently used.

        A search about to cycle through ``shifts`` calls this first, so that its first
        factorisation evicts the others (a previous group's) rather than one it needs next.
        """
        form = "T" if transpose or self.matrices.forms_share else "N"
        self._cache.prefer([cache_key(form, q) for q in shifts] + [cache_key("mass", 0.0)])

    def clear(self) -> None:
        """Drop all cached factorisations (and the SMW data on them)."""
        self._cache.clear()
        self.updates.clear()

    # -- solves ----------------------------------------------------------------------------------
    def raw_solve(self, form: str, q: complex, rhs: np.ndarray, refine_tol: float | None = None, *,
                  full_solution: bool = False, with_residual: bool = False):
        """Solve with the cached factorisation; ``rhs`` has ``n_v`` rows (zero constraint part) or all rows.

        Returns the velocity part, or with ``full_solution`` the whole solution (velocity, pressure);
        ``with_residual`` adds the residual block (all rows) that the refinement computed, or
        ``None`` where the factorisation keeps none (SuperLU).  A factorisation whose refinement
        fails is replaced where the backend can (:meth:`_repaired`), else the columns are reported.
        """
        transposed = form == "N" and self.matrices.forms_share
        if transposed:
            form = "T"
        fac = self.factor(form, q)
        rhs = np.asarray(rhs)
        vec = rhs.ndim == 1
        rhs2 = rhs.reshape(rhs.shape[0], -1)
        full = np.zeros((self.matrices.rows(form), rhs2.shape[1]), dtype=np.result_type(rhs2.dtype, fac.dtype))
        full[: rhs2.shape[0]] = rhs2
        t0 = time.perf_counter()
        sol = fac.solve(full, refine_tol, transposed)
        while fac.last_unrefined:
            new = self._repaired(form, q, fac)
            if new is None:
                break
            fac = new
            sol = fac.solve(full, refine_tol, transposed)
        self.stats.solve_seconds += time.perf_counter() - t0
        self.stats.solves += rhs2.shape[1]
        self.stats.solve_calls += 1
        if fac.last_unrefined:
            self._report_unrefined(form, q, fac)
        x = sol if full_solution else sol[: self.n_v]
        x = x[:, 0] if vec else x
        return (x, getattr(fac, "last_residual_block", None)) if with_residual else x

    def _report_unrefined(self, form: str, q: complex, fac) -> None:
        """Count solves that refinement did not bring to its tolerance; warn at the first and at 10x worse ones."""
        first = self.stats.unrefined_columns == 0 or fac.last_residual > 10 * self.stats.worst_unrefined_residual
        self.stats.unrefined_columns += fac.last_unrefined
        self.stats.worst_unrefined_residual = max(self.stats.worst_unrefined_residual, fac.last_residual)
        if first:
            log.warning("saddle-point solve (%s, q=%s): %d column(s) at relative residual %.1e after refinement",
                        form, q, fac.last_unrefined, fac.last_residual)

    def solve(self, q: complex, rhs: np.ndarray, *, transpose: bool = True, update=None,
              refine_tol: float | None = None) -> np.ndarray:
        """Velocity part ``x`` of the shifted solve with an optional low-rank update.

        ``transpose=True`` solves ``[[Aᵀ + qM − UVᵀ, G], [Gᵀ, 0]] [x; *] = [rhs; 0]``;
        ``transpose=False`` solves ``[[A + qM − UVᵀ, G], [Gᵀ, 0]] [x; *] = [rhs; 0]``, with
        ``update = (U, V)`` (a feedback: :func:`~descriptorlqr.operators.feedback_update`).
        The result lies in ``ker Gᵀ``.  ``refine_tol`` is the relative residual each solve is
        refined to (default :data:`~descriptorlqr.linalg.backends.REFINE_TOL`).  An update goes
        through :class:`~descriptorlqr.linalg.smw.LowRankUpdates` (checked; a shift where the
        matrix without it is nearly singular raises :class:`~descriptorlqr.errors.ShiftError`).
        """
        form = "T" if transpose else "N"
        q = complex(q)
        q = q.real if q.imag == 0 else q
        if update is None:
            return self.raw_solve(form, q, rhs, refine_tol)
        vec = np.ndim(rhs) == 1
        x = self.updates.solve(form, q, np.asarray(rhs).reshape(self.n_v, -1), *update, refine_tol)
        return x[:, 0] if vec else x

    def solve_plain_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``M⁻¹ rhs`` (no constraint); used for norms in the projected coordinates."""
        return self.raw_solve("plain_mass", 0.0, rhs)

    # -- products ----------------------------------------------------------------------------------
    def apply_A(self, V: np.ndarray, *, transpose: bool = False) -> np.ndarray:
        """``A V`` (or ``Aᵀ V``)."""
        return self.A.T @ V if transpose else self.A @ V

    def apply_M(self, V: np.ndarray) -> np.ndarray:
        """``M V``."""
        return self.M @ V
