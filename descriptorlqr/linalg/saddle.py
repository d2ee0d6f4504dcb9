"""The one place that factorises the shifted saddle-point matrices of the index-2 pencil.

For a shift ``q`` (real or complex) the *transposed* saddle matrix is

    F(q) = [[Aᵀ + q M, G], [Gᵀ, 0]]

(used by the Riccati/ADI iterations on ``Aᵀ X M + M X A``) and the *non-transposed* one is
``[[A + q M, G], [Gᵀ, 0]]`` (the dual equation and the spectrum).  A feedback ``K`` enters as
``Aᵀ − Kᵀ Bᵀ`` (resp. ``A − B K``) through the Sherman–Morrison–Woodbury formula (section 3.1
of the paper), so no factorisation ever depends on ``K``.  Factorisations are cached per
(form, shift) under a memory budget and evicted least-recently-used first.  With PARDISO all
shifts of one form share one analysis (ordering, matching, symbolic factorisation): the matrices
are assembled on one fixed sparsity pattern, and a new shift costs only its numerical
factorisation.  Since ``M = Mᵀ``, the non-transposed matrix is the transpose of the transposed
one at the same shift: its solves use that factorisation (transposed solves), so the eigenvalue
searches, the Bernoulli polish and the Riccati iterations share one analysis and every shift is
factorised once for both forms (counts in ``docs/benchmarks.md``).

The module is longer than the others (about 500 lines) because the cache, the shared analyses
and the SMW data are one state with one invariant: SMW data exist only for a factorisation that
is cached, and eviction, release and refactorisation keep it so.
"""

from __future__ import annotations

import hashlib
import logging
import time
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from ..errors import ShiftError, SolverError
from ..operators import FactorCost
from .backends import REFINE_MAXITER, REFINE_TOL, factorize, resolve_backend
from .pardiso import PardisoAnalysis, PardisoFactor
from .refine import column_norms

__all__ = ["SaddlePointSolver", "CacheStats", "default_memory_budget", "available_memory"]

log = logging.getLogger(__name__)


#: Bytes of a complex MUMPS factorisation (real form, twice the size) over a real one, measured
#: at the shift −1.68 + 3.67i: 3.6 on level 4, 3.7 on level 6 (docs/benchmarks.md).
PETSC_COMPLEX_RATIO = 3.7


def _meminfo(field: str) -> int:
    """A ``/proc/meminfo`` field in bytes; 8 GiB where it cannot be read."""
    try:
        with open("/proc/meminfo") as fh:
            info = {line.split(":")[0]: int(line.split()[1]) * 1024 for line in fh}
        return int(info.get(field, 8 * 2**30))
    except OSError:
        return 8 * 2**30


def available_memory() -> int:
    """Bytes the kernel reports as available (``MemAvailable``); 8 GiB where it cannot be read.

    Example
    -------
    >>> available_memory() > 0
    True
    """
    return _meminfo("MemAvailable")


def default_memory_budget() -> int:
    """Default factor-cache budget: a quarter of the machine's memory, at most 6 GiB and a third of the free memory.

    The machine's memory sets it, not what happens to be free: the budget decides how many shifts
    fit the cache and how the eigenvalue searches group their poles, and a quarter of the
    available memory moves with what other processes hold — level 6 on one 24 GiB machine
    would get 5.80–5.91 GB, 4 or 5 shifts and 156–162 or 118 solve calls in its closed-loop
    check from run to run.  Only where less than three quarters of the machine's memory is free
    does the third of the free memory decide.  The rest is left for the low-rank factors and for
    the factorisations while they are computed.
    """
    return int(min(0.25 * _meminfo("MemTotal"), available_memory() / 3, 6 * 2**30))


@dataclass
class CacheStats:
    """Counters of the factorisation cache."""

    hits: int = 0
    misses: int = 0
    evictions: int = 0
    factor_seconds: float = 0.0
    solve_seconds: float = 0.0
    solves: int = 0
    solve_calls: int = 0
    peak_bytes: int = 0
    analyses: int = 0
    unrefined_columns: int = 0
    own_analysis_refactorizations: int = 0
    superlu_fallbacks: int = 0
    worst_unrefined_residual: float = 0.0
    smw_refinements: int = 0
    derived_residuals: int = 0  # SMW solves whose first residual check needed no product with F
    derived_rejected: int = 0  # ... of which the rounding bound did not settle it (multiplied after all)
    shift_errors: int = 0
    shifts: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {
            "hits": self.hits,
            "misses": self.misses,
            "factorizations": self.misses,
            "evictions": self.evictions,
            "factor_seconds": self.factor_seconds,
            "solve_seconds": self.solve_seconds,
            "solved_columns": self.solves,
            "solve_calls": self.solve_calls,
            "peak_cache_bytes": self.peak_bytes,
            "pardiso_analyses": self.analyses,
            "unrefined_columns": self.unrefined_columns,
            "own_analysis_refactorizations": self.own_analysis_refactorizations,
            "superlu_fallbacks": self.superlu_fallbacks,
            "worst_unrefined_residual": self.worst_unrefined_residual,
            "smw_refinements": self.smw_refinements,
            "derived_residuals": self.derived_residuals,
            "derived_rejected": self.derived_rejected,
            "shift_errors": self.shift_errors,
        }


class ShiftedSaddle:
    """The saddle matrices ``[[base + q M, G], [Gᵀ, 0]]`` of one form, for any ``q``, on one sparsity pattern.

    The pattern is the union of the blocks' patterns.  SciPy's sums drop entries that cancel, so
    ``base + q M`` could change its pattern with ``q``; a fixed pattern lets all shifts share one
    PARDISO analysis.

    Parameters
    ----------
    base, M, G : scipy.sparse matrices
        ``Aᵀ`` or ``A`` (``n_v x n_v``), the mass matrix and the gradient (``n_v x n_p``).
    """

    def __init__(self, base, M, G):
        n_v, n_p = G.shape
        n = n_v + n_p
        # each block in the coordinates of the whole matrix, canonical CSR (duplicates summed,
        # explicit zeros kept: they belong to the pattern)
        blocks = [_embedded(base, 0, 0, n), _embedded(M, 0, 0, n), _embedded(G, 0, n_v, n),
                  _embedded(G.T, n_v, 0, n)]
        # the union of the patterns, canonical; SciPy's sums of CSR matrices, not a sort of
        # 64-bit keys (level 4: 1.4 s for 2.1 million entries)
        ones = [_indicator(b) for b in blocks]
        union = sum(ones[1:], ones[0])
        self.pattern = sp.csr_matrix((np.ones(union.nnz, dtype=np.int8), union.indices.astype(np.int32),
                                      union.indptr.astype(np.int32)), shape=(n, n))
        # the union's position of each block entry: the union numbered 1…nnz, read on the block's pattern
        numbered = sp.csr_matrix((np.arange(1, union.nnz + 1, dtype=float), union.indices, union.indptr), shape=(n, n))
        parts = []
        for b, one in zip(blocks, ones, strict=True):
            at = numbered.multiply(one).tocsr()  # the block's pattern, in its canonical order
            part = np.zeros(union.nnz)
            part[at.data.astype(np.int64) - 1] = b.data
            parts.append(part)
        self._fixed = parts[0] + parts[2] + parts[3]
        self._mass = parts[1]

    def matrix(self, q: complex) -> sp.csr_matrix:
        """The saddle matrix at shift ``q`` (real for real ``q``)."""
        data = self._fixed + q * self._mass
        return sp.csr_matrix((data, self.pattern.indices, self.pattern.indptr), shape=self.pattern.shape)


def _embedded(block, r0: int, c0: int, n: int) -> sp.csr_matrix:
    """``block`` placed at row ``r0``, column ``c0`` of an ``n × n`` matrix: canonical CSR, explicit zeros kept."""
    b = sp.coo_matrix(block)
    out = sp.csr_matrix((b.data, (b.row.astype(np.int64) + r0, b.col.astype(np.int64) + c0)), shape=(n, n))
    out.sum_duplicates()
    return out


def _indicator(matrix: sp.csr_matrix) -> sp.csr_matrix:
    """Ones on the stored entries of a canonical CSR matrix."""
    return sp.csr_matrix((np.ones(matrix.nnz), matrix.indices, matrix.indptr), shape=matrix.shape)


def _longest_row(matrix: sp.csr_matrix) -> int:
    """The most stored entries in one row of a CSR matrix."""
    return int(np.diff(matrix.indptr).max(initial=0))


class SaddlePointSolver:
    """The index-2 :class:`~descriptorlqr.operators.Operator`: cached saddle-point solves.

    ``[[Aᵀ + qM − UVᵀ, G], [Gᵀ, 0]] [x; *] = [rhs; 0]`` (or with ``A``), every shift factorised
    once, the low-rank update by Sherman–Morrison–Woodbury.

    Parameters
    ----------
    M, A, G : scipy.sparse matrices
        Mass (``n_v x n_v``), system matrix and gradient (``n_v x n_p``).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver; ``'auto'`` prefers PARDISO.
    memory_budget : int, optional
        Bytes the cached factorisations may hold together (default :func:`default_memory_budget`).
    mass_factor : object, optional
        A factorisation of ``M`` to solve with (the one that checked ``M`` positive definite).
    """

    def __init__(self, M, A, G, backend: str = "auto", memory_budget: int | None = None, mass_factor=None):
        self.M = sp.csr_matrix(M)
        self.A = sp.csr_matrix(A)
        self.G = sp.csr_matrix(G)
        self.n_v, self.n_p = self.G.shape
        self.n = self.n_v
        self.refine_tol = REFINE_TOL
        self.backend = resolve_backend(backend, self.n_v + self.n_p)
        self.memory_budget = int(memory_budget if memory_budget is not None else default_memory_budget())
        if self.memory_budget <= 0:
            raise ValueError(f"memory_budget must be positive, got {memory_budget!r}")
        self._cache: OrderedDict = OrderedDict()
        self._shifted: dict = {}  # form -> ShiftedSaddle, made on first use
        self._analyses: dict = {}  # (form, dtype kind) -> shared PARDISO analyses
        self._smw: dict = {}
        self.stats = CacheStats()
        self._zero = sp.csr_matrix((self.n_p, self.n_p))
        # With M = Mᵀ the non-transposed matrix is the transpose of the transposed one at the same
        # shift: its solves use that factorisation (one analysis and one factorisation per shift
        # serve both forms).
        self._forms_share = (self.M != self.M.T).nnz == 0
        self._tau = None  # ‖A‖₁ / ‖M‖₁, for the anchor shift of the PARDISO analyses
        self._norms = None  # ‖A‖₁, ‖M‖₁, ‖G‖₁: the scale of the backward errors of feedback solves
        self._AT = self._GT = None  # Aᵀ, Gᵀ as CSR, made for the first residual of a feedback solve
        self._row_width = 0  # longest row of the saddle matrices, set with _norms
        self._real_factor = None  # bytes and operations of the first real factorisation (one analysis sizes all)
        if mass_factor is not None:
            self._cache[self._cache_key("plain_mass", 0.0)] = mass_factor

    # -- factorisations -------------------------------------------------------------------
    def _matrix(self, key):
        form, q = key
        if form == "plain_mass":
            return self.M
        if form == "mass":
            return sp.bmat([[self.M, self.G], [self.G.T, self._zero]], format="csr")
        return self._shifted_saddle(form).matrix(q)

    def _shifted_saddle(self, form: str) -> ShiftedSaddle:
        if form not in self._shifted:
            self._shifted[form] = ShiftedSaddle(self.A.T if form == "T" else self.A, self.M, self.G)
        return self._shifted[form]

    @staticmethod
    def _cache_key(form: str, q: complex) -> tuple:
        """``(form, q)`` with a real ``q`` stored as a float, and ``q = 0`` for the mass forms."""
        q = complex(q)
        q = q.real if q.imag == 0 else q
        return (form, q if form in ("T", "N") else 0.0)

    def factor(self, form: str, q: complex = 0.0):
        """Return the (cached) factorisation for ``form`` in ``{'T', 'N', 'mass'}`` and shift ``q``.

        The solves of this class never ask for ``'N'`` when ``M = Mᵀ`` (they solve transposed
        with the ``'T'`` factorisation); an explicit ``factor('N', q)`` still makes its own.
        """
        key = self._cache_key(form, q)
        q = key[1]
        if key in self._cache:
            self.stats.hits += 1
            self._cache.move_to_end(key)
            return self._cache[key]
        self.stats.misses += 1
        t0 = time.perf_counter()
        try:
            if self.backend == "pardiso" and form in ("T", "N"):
                fac = self._shared_factorize(form, self._matrix(key))
            else:
                fac = factorize(self._matrix(key), self.backend)
        except SolverError as exc:
            raise SolverError(f"saddle-point matrix ({form}, q={q}) could not be factorised: {exc}") from None
        self.stats.factor_seconds += time.perf_counter() - t0
        self._cache[key] = fac
        self._evict()
        self.stats.peak_bytes = max(self.stats.peak_bytes, self.cached_bytes)
        return fac

    def _shared_factorize(self, form: str, matrix: sp.csr_matrix) -> PardisoFactor:
        """Factorise on the shared analysis of ``form`` and the matrix's data type (made on first use)."""
        pool = self._analyses.setdefault((form, matrix.dtype.kind), [])
        analysis = next((a for a in pool if not a.full), None)
        if analysis is None:
            analysis = PardisoAnalysis(self._shifted_saddle(form).pattern, matrix.dtype)
            pool.append(analysis)
        if not analysis.analysed:
            analysis.analyse(self._shifted_saddle(form).matrix(self.anchor_shift(matrix.dtype)))
            self.stats.analyses += 1
        return analysis.factorize(matrix)

    def anchor_shift(self, dtype) -> complex:
        """Shift whose matrix the shared PARDISO analyses are made on: ``−τ(1 + i)`` (real: ``−τ``).

        ``τ = ‖A‖₁ / ‖M‖₁`` balances the two blocks.  The matching and scaling of the analysis
        serve every later shift, and a mass-weighted anchor serves them all: raw relative
        residuals of 9 random right-hand sides at shifts 0 … −2·10⁴ and −0.5−3i … −2000+3000i
        were 5e-16…2e-13 on levels 1 and 4 with this anchor.  Analysed at a small shift (the
        first one used, as before) they were up to 7e-5 on level 1 and 1e-7…1e-2 on level 4,
        so that most solves needed refinement and some shifts another factorisation.
        """
        if self._tau is None:
            self._tau = float(spla.norm(self.A, 1) / max(spla.norm(self.M, 1), np.finfo(float).tiny))
        return -self._tau * (1 + 1j) if np.dtype(dtype).kind == "c" else -self._tau

    def analysis_bytes(self, form: str) -> int:
        """Bytes of the largest shared PARDISO analysis of ``form`` (0 without one)."""
        return max((a.nbytes for (f, _), pool in self._analyses.items() if f == form for a in pool), default=0)

    @property
    def cached_bytes(self) -> int:
        """Bytes held by the cached factorisations and their shared analyses."""
        shared = sum(a.nbytes for pool in self._analyses.values() for a in pool)
        return sum(f.nbytes for f in self._cache.values()) + shared

    def _drop_smw(self, key) -> None:
        """Forget the SMW data built on the factorisation ``key`` (both forms when they share it)."""
        forms = ("T", "N") if key[0] == "T" and self._forms_share else (key[0],)
        self._smw = {k: v for k, v in self._smw.items() if not (k[0] in forms and k[1] == key[1])}

    def _discard(self, key) -> None:
        """Free the cached factorisation ``key`` and the SMW data built on it."""
        self._cache.pop(key).release()
        self._drop_smw(key)

    def _evict(self) -> None:
        while len(self._cache) > 1 and self.cached_bytes > self.memory_budget:
            self._discard(next(iter(self._cache)))  # least recently used first
            self.stats.evictions += 1

    def release(self, q: complex, *, transpose: bool = True) -> None:
        """Free the cached factorisation at shift ``q`` now (no-op if none is cached).

        For shifts that will not be used again (renewed RADI shifts): their memory is reused by
        the next factorisation instead of being taken fresh from the system.
        """
        form = "T" if transpose or self._forms_share else "N"
        key = self._cache_key(form, q)
        if key in self._cache:
            self._discard(key)

    def prefer(self, shifts, *, transpose: bool = True) -> None:
        """Mark the cached factorisations at ``shifts`` and the mass matrix's as the most recently used.

        A search about to cycle through ``shifts`` calls this first, so that its first
        factorisation evicts the others (a previous group's) rather than one it needs next: on
        level 6 the closed-loop rounds of ``K0`` refactorised three shifts of the four instead of one.
        """
        form = "T" if transpose or self._forms_share else "N"
        for key in [self._cache_key(form, q) for q in shifts] + [self._cache_key("mass", 0.0)]:
            if key in self._cache:
                self._cache.move_to_end(key)

    def clear(self) -> None:
        """Drop all cached factorisations."""
        for fac in self._cache.values():
            fac.release()
        self._cache.clear()
        self._smw.clear()

    # -- solves ---------------------------------------------------------------------------
    def _raw_solve(self, form: str, q: complex, rhs: np.ndarray, refine_tol: float | None = None, *,
                   full_solution: bool = False, with_residual: bool = False):
        """Solve with the cached factorisation; ``rhs`` has ``n_v`` rows (zero constraint part) or all rows.

        Returns the velocity part, or with ``full_solution`` the whole solution (velocity, pressure);
        ``with_residual`` adds the residual block (all rows) that the refinement computed, or
        ``None`` where the factorisation keeps none (SuperLU).
        """
        transposed = form == "N" and self._forms_share
        if transposed:
            form = "T"
        fac = self.factor(form, q)
        rhs = np.asarray(rhs)
        vec = rhs.ndim == 1
        n = self.n_v if form == "plain_mass" else self.n_v + self.n_p
        rhs2 = rhs.reshape(rhs.shape[0], -1)
        full = np.zeros((n, rhs2.shape[1]), dtype=np.result_type(rhs2.dtype, fac.dtype))
        full[: rhs2.shape[0]] = rhs2
        t0 = time.perf_counter()
        sol = fac.solve(full, refine_tol, transposed)
        while fac.last_unrefined and isinstance(fac, PardisoFactor):
            fac = self._accurate_refactor(form, q, fac)
            sol = fac.solve(full, refine_tol, transposed)
        self.stats.solve_seconds += time.perf_counter() - t0
        self.stats.solves += rhs2.shape[1]
        self.stats.solve_calls += 1
        if fac.last_unrefined:
            self._report_unrefined(form, q, fac)
        x = sol if full_solution else sol[: self.n_v]
        x = x[:, 0] if vec else x
        return (x, getattr(fac, "last_residual_block", None)) if with_residual else x

    def _accurate_refactor(self, form: str, q: complex, fac):
        """Replace a PARDISO factorisation that refinement cannot make accurate.

        A factorisation on the shared analysis is redone with an analysis of its own; one with
        its own analysis is redone by SuperLU.  Seen on level 4, Re 500, ``q = −1.68 + 3.67i``
        with an analysis made at a small shift: PARDISO's solves had relative residual 1e-1 (no
        perturbed pivots, the same in every run) and each refinement step gained only a factor
        4; SuperLU (6.7 s instead of 1.1 s, 2.7x the memory) solves to 1e-14.
        """
        key = self._cache_key(form, q)
        q = key[1]
        t0 = time.perf_counter()
        if fac.shared:
            log.warning("saddle-point factorisation (%s, q=%s): PARDISO solves stay at relative residual %.1e after "
                        "refinement; refactorising this shift with its own PARDISO analysis",
                        form, q, fac.last_residual)
            new = factorize(self._matrix(key), "pardiso")
            self.stats.own_analysis_refactorizations += 1
        else:
            log.warning("saddle-point factorisation (%s, q=%s): PARDISO solves stay at relative residual %.1e after "
                        "refinement; refactorising this shift with SuperLU", form, q, fac.last_residual)
            new = factorize(self._matrix(key), "superlu")
            self.stats.superlu_fallbacks += 1
        self.stats.factor_seconds += time.perf_counter() - t0
        fac.release()
        self._cache[key] = new
        self._cache.move_to_end(key)  # just used: not the first to be evicted
        self._drop_smw(key)  # built on the old factors
        self._evict()
        self.stats.peak_bytes = max(self.stats.peak_bytes, self.cached_bytes)
        return new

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
        """Velocity part ``x`` of the shifted saddle-point solve with an optional low-rank update.

        ``transpose=True`` solves ``[[Aᵀ + qM − UVᵀ, G], [Gᵀ, 0]] [x; *] = [rhs; 0]``;
        ``transpose=False`` solves ``[[A + qM − UVᵀ, G], [Gᵀ, 0]] [x; *] = [rhs; 0]``, with
        ``update = (U, V)`` (a feedback: :func:`~descriptorlqr.operators.feedback_update`).
        The result lies in ``ker Gᵀ``.  ``refine_tol`` is the relative residual each solve is
        refined to (default :data:`~descriptorlqr.linalg.backends.REFINE_TOL`); the eigenvalue
        searches ask for less than the Riccati iterations.

        With an update the solve is the Sherman–Morrison–Woodbury formula on the factorisation
        without it, and its residual is computed with the updated matrix itself: where the matrix
        without the update is (nearly) singular, as at ``q = −λ`` for an eigenvalue ``λ`` that a
        feedback moves, the formula cancels and the solution is wrong while the factorisation is
        not.  Such columns are refined with the same formula; if that does not reach ``refine_tol``,
        :class:`~descriptorlqr.errors.ShiftError` is raised (the caller moves the shift).
        """
        form = "T" if transpose else "N"
        q = complex(q)
        q = q.real if q.imag == 0 else q
        if update is None:
            return self._raw_solve(form, q, rhs, refine_tol)
        U, V = update
        vec = np.ndim(rhs) == 1
        rhs2 = np.asarray(rhs).reshape(self.n_v, -1)
        key = self._smw_key(form, q, U, V, refine_tol)
        k = rhs2.shape[1]
        if key in self._smw:
            x, r = self._raw_solve(form, q, rhs2, refine_tol, full_solution=True, with_residual=True)
        else:  # a new feedback (every RADI step): one block solve for the right-hand side and U
            both, r_both = self._raw_solve(form, q, np.hstack([rhs2, U.astype(rhs2.dtype, copy=False)]), refine_tol,
                                           full_solution=True, with_residual=True)
            x, r = both[:, :k], None if r_both is None else r_both[:, :k]
            self._store_smw(key, U, V, both[:, k:], None if r_both is None else r_both[:, k:])
        x, derived = self._smw_correct(key, U, V, x, r)
        x = self._refine_smw(form, q, key, U, V, rhs2, x, refine_tol, derived)
        x = x[: self.n_v]
        return x[:, 0] if vec else x

    def _smw_correct(self, key, U, V, x: np.ndarray, r: np.ndarray | None = None):
        """``F⁻¹ b`` (full vectors) to ``(F − U Vᵀ)⁻¹ b`` by the stored SMW factor.

        Returns the corrected ``x`` and, given the residual ``r = b − F x`` of the solve, the
        residual of the corrected one without another product with ``F`` (or ``None``):

            b − (F − Ū Vᵀ)(x + F_u s) = r + r_u s − Ū (W s − Vᵀ x),   W = I − Vᵀ F_u,

        with ``r_u = Ū − F F_u`` the residual of the solve that made ``F_u = F⁻¹ Ū`` — an
        identity for any ``x``, ``F_u`` and ``s``.  What it does not see is rounding at the scale
        of ``x`` and ``F_u s`` instead of their sum; that is returned too (``spread``, per column
        ``‖x‖ + Σ ‖F_u e_j‖ |s_j|``), and :meth:`_refine_smw` adds its rounding bound.

        A solve that replaced the shift's factorisation (refinement failed) dropped the SMW
        factor built on the old one: it is then made again with the new factorisation.
        """
        if key not in self._smw:
            form, q, _, refine_tol = key
            Fu, r_u = self._raw_solve(form, q, U.astype(x.dtype, copy=False), refine_tol, full_solution=True,
                                      with_residual=True)
            self._store_smw(key, U, V, Fu, r_u)
        Fu, small, r_u = self._smw[key]
        Vx = V.T @ x[: self.n_v]
        s = np.linalg.solve(small, Vx)
        corrected = x + Fu @ s
        if r is None or r_u is None:
            return corrected, None
        derived = r + r_u @ s
        derived[: self.n_v] -= U @ (small @ s - Vx)
        spread = column_norms(x) + column_norms(Fu) @ np.abs(s)
        return corrected, (derived, spread)

    def _closed_loop_residual(self, form: str, q: complex, U, V, rhs: np.ndarray, x: np.ndarray) -> np.ndarray:
        """``[rhs; 0] − [[A(ᵀ) + qM − U Vᵀ, G], [Gᵀ, 0]] x`` for full solutions ``x``."""
        xv, xp = x[: self.n_v], x[self.n_v:]
        if self._AT is None:
            self._AT, self._GT = self.A.T.tocsr(), self.G.T.tocsr()
        Ax = self._AT @ xv if form == "T" else self.A @ xv
        top = rhs - (Ax + q * (self.M @ xv) + self.G @ xp - U @ (V.T @ xv))
        return np.vstack([top, -(self._GT @ xv)])

    def _refine_smw(self, form, q, key, U, V, rhs, x, refine_tol, derived=None):
        """Refine SMW solutions to backward error ``refine_tol``, or raise :class:`ShiftError`.

        The backward error ``‖r‖ / (‖F‖ ‖x‖ + ‖b‖)`` of each column (``F`` the closed-loop saddle
        matrix, 1-norms of its blocks as its scale) is what a stable solve keeps at rounding level
        whatever the conditioning of ``F``; a cancelling SMW formula does not.

        ``derived`` (residual and spread from :meth:`_smw_correct`) settles the first check
        without a product with ``F`` when the residual plus the rounding it cannot see,
        ``γ · ‖F‖ · spread`` (``γ`` the first-order rounding bound of an inner product as long as a
        row of ``F`` or of the SMW sum), meets the tolerance; a cancelling formula has a large
        spread, and the residual is then computed with the closed-loop matrix itself.
        """
        tol = REFINE_TOL if refine_tol is None else refine_tol
        if self._norms is None:
            self._norms = tuple(float(spla.norm(m, 1)) if m.nnz else 0.0 for m in (self.A, self.M, self.G))
            # the longest row of [A(ᵀ) + qM, G] (an upper bound): the length of its inner products
            self._row_width = (max(_longest_row(self.A), _longest_row(self.A.T.tocsr()))
                               + _longest_row(self.M) + _longest_row(self.G))
        nA, nM, nG = self._norms
        scale = nA + abs(q) * nM + 2 * nG + np.abs(U).sum(axis=0).max() * np.abs(V).sum(axis=1).max()
        bnorm = column_norms(rhs)

        def backward_error(r, x):
            return column_norms(r) / np.maximum(scale * column_norms(x) + bnorm,
                                                          np.finfo(float).tiny)

        if derived is not None:
            r, spread = derived
            gamma = (self._row_width + U.shape[1] + 2) * np.finfo(float).eps
            bound = (column_norms(r) + gamma * (scale * spread + bnorm)) / np.maximum(
                scale * column_norms(x) + bnorm, np.finfo(float).tiny)
            self.stats.derived_residuals += 1
            if not np.any(bound > tol):
                return x
            self.stats.derived_rejected += 1
        for _ in range(REFINE_MAXITER):
            r = self._closed_loop_residual(form, q, U, V, rhs, x)
            bad = backward_error(r, x) > tol
            if not bad.any():
                return x
            self.stats.smw_refinements += 1
            dx = self._raw_solve(form, q, r[:, bad], refine_tol, full_solution=True)
            x[:, bad] += self._smw_correct(key, U, V, dx)[0]
        eta = backward_error(self._closed_loop_residual(form, q, U, V, rhs, x), x)
        if np.any(eta > tol):
            self.stats.shift_errors += 1
            raise ShiftError(f"the feedback solve at q={complex(q):.6g} stays at backward error {eta.max():.1e} "
                             f"(tolerance {tol:.0e}) after {REFINE_MAXITER} refinement steps: the matrix without "
                             "the feedback is nearly singular at this shift", shift=q)
        return x

    @staticmethod
    def _smw_key(form, q, U, V, refine_tol):
        q = complex(q)
        q = q.real if q.imag == 0 else q
        token = hashlib.sha1(np.ascontiguousarray(U).tobytes() + np.ascontiguousarray(V).tobytes()).hexdigest()
        return (form, q, token, refine_tol)  # an SMW factor from looser solves is not reused by stricter ones

    def _store_smw(self, key, U, V, Fu, residual=None) -> None:
        form, q = key[:2]
        small = np.eye(U.shape[1]) - V.T @ Fu[: self.n_v]
        if not np.all(np.isfinite(small)) or np.linalg.cond(small) > 1e14:
            raise ShiftError(f"Sherman-Morrison-Woodbury capacitance matrix is singular at q={complex(q):.6g}", shift=q)
        # keep only entries for the current feedback (one K at a time per shift)
        self._smw = {k: v for k, v in self._smw.items() if k[:2] != (form, q)}
        self._smw[key] = (Fu, small, residual)  # residual: Ū − F Fu, or None

    def solve_plain_mass(self, rhs: np.ndarray) -> np.ndarray:
        """``M⁻¹ rhs`` (no constraint); used for norms in the projected coordinates."""
        return self._raw_solve("plain_mass", 0.0, rhs)

    def solve_mass(self, rhs: np.ndarray) -> np.ndarray:
        """Velocity part of ``[[M, G], [Gᵀ, 0]] [x; *] = [rhs; 0]`` (the Leray projection)."""
        return self._raw_solve("mass", 0.0, rhs)

    # -- the rest of the operator interface ------------------------------------------------
    def apply_A(self, V: np.ndarray, *, transpose: bool = False) -> np.ndarray:
        """``A V`` (or ``Aᵀ V``)."""
        return self.A.T @ V if transpose else self.A @ V

    def apply_M(self, V: np.ndarray) -> np.ndarray:
        """``M V``."""
        return self.M @ V

    def project_velocity(self, v: np.ndarray) -> np.ndarray:
        """``Πᵀ v``: solve ``[[M, G], [Gᵀ, 0]] [x; p] = [M v; 0]`` and return ``x``."""
        return self.solve_mass(self.M @ v)

    def project_dual(self, f: np.ndarray) -> np.ndarray:
        """``Π f``: solve ``[[M, G], [Gᵀ, 0]] [x; p] = [f; 0]`` and return ``M x``."""
        return self.M @ self.solve_mass(f)

    def factor_cost(self) -> FactorCost:
        """One real factorisation of the transposed form (at ``q = 0``) and the shared analyses of that form.

        The factorisation is made once, on the first call: later calls reuse its size instead of
        asking for it again, which would make it the most recently used and evict the others (on
        level 6, between the rounds of ``K0``, the complex factorisation the next search began with).
        """
        ratio = PETSC_COMPLEX_RATIO if self.backend == "petsc" else 2.0
        if self._real_factor is None:
            fac = self.factor("T", 0.0)
            self._real_factor = (fac.nbytes, fac.flops, fac.substitution_flops)
        nbytes, flops, substitution = self._real_factor
        return FactorCost(nbytes, self.analysis_bytes("T"), self.memory_budget, ratio, flops, substitution)
