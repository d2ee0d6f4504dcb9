"""MKL PARDISO through pypardiso: real (``mtype`` 11) and complex (``mtype`` 13) unsymmetric factorisations.

pypardiso loads the MKL runtime and wraps only real matrices, so the ``pardiso`` calls are made
here directly with the function pointer and handle type that pypardiso keeps in two private
attributes of ``PyPardisoSolver`` (``_mkl_pardiso``, ``_pt_type``).  This file is the only one that
touches them: :func:`pardiso_entry` checks the pypardiso version and that both attributes are
there, and without them PARDISO counts as unavailable (SuperLU serves every solve).

MKL's OpenMP settings are left as the user has them: a passive wait policy (threads that sleep
at once after each call instead of spinning) made no measurable difference once OpenBLAS is
pinned to one thread during the solves (``benchmarks/openmp_wait.py``, ``docs/benchmarks.md``).
"""

from __future__ import annotations

import ctypes
import functools
import logging
import platform
import warnings
from importlib import metadata

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from .refine import REFINE_MAXITER, REFINE_TOL, RefinedSolves
from .superlu import SuperLUFactor
from .threads import openblas_single_thread

__all__ = ["PardisoAnalysis", "PardisoFactor", "PardisoFactorizer", "pardiso_entry", "REFINE_TOL", "REFINE_MAXITER"]

log = logging.getLogger(__name__)

#: pypardiso versions whose private attributes this adapter was written against (``>=`` lower,
#: ``<`` upper); another version is used only if its attributes look the same, with a warning.
PYPARDISO_TESTED = ((0, 4, 6), (0, 5, 0))


def _version_tuple(text: str) -> tuple:
    parts = []
    for piece in text.split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


@functools.cache
def pardiso_entry():
    """The MKL ``pardiso`` function pointer and handle type ``(ctype, numpy dtype)``, or ``None``.

    ``None`` on machines other than x86-64, without pypardiso, or if the installed pypardiso
    does not have the private attributes used here (logged, so that the user knows why PARDISO
    is not used).

    Example
    -------
    >>> entry = pardiso_entry()
    >>> entry is None or callable(entry[0])
    True
    """
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    try:
        from pypardiso import PyPardisoSolver
        version = _version_tuple(metadata.version("pypardiso"))
        solver = PyPardisoSolver()
    except Exception:  # noqa: BLE001 - any import or MKL loading problem means "not available"
        return None
    function, handle_type = getattr(solver, "_mkl_pardiso", None), getattr(solver, "_pt_type", None)
    if not callable(function) or not (isinstance(handle_type, tuple) and len(handle_type) == 2):
        # a warning, not a log line: every sparse solve becomes several times slower
        warnings.warn(f"pypardiso {'.'.join(map(str, version))} does not have the attributes this PARDISO adapter "
                      "uses (_mkl_pardiso, _pt_type): using SuperLU", RuntimeWarning, stacklevel=2)
        return None
    low, high = PYPARDISO_TESTED
    if not low <= version < high:
        log.warning("pypardiso %s is outside the tested versions %s to %s (exclusive); its attributes look as expected",
                    ".".join(map(str, version)), ".".join(map(str, low)), ".".join(map(str, high)))
    return function, handle_type



#: Factorisations one shared PARDISO analysis holds at most (its ``maxfct``); more make a new analysis.
MAX_FACTORS_PER_ANALYSIS = 64


class PardisoAnalysis:
    """One PARDISO analysis (matching, scaling, METIS ordering, symbolic factorisation) shared by
    the numerical factorisations of all matrices with one sparsity pattern and data type.

    The shifted saddle-point matrices of one form differ only in their values, so the analysis,
    which is most of a factorisation's cost, is done once and each further shift costs the
    numerical phase only: level 1, 88-113 ms of analysis against 13-32 ms per factorisation;
    level 4, 1.0 s against 0.3 s (real) and 0.6-2.3 s (complex).  The matching and scaling are
    those of the matrix the analysis was made on (:meth:`analyse`), and that choice decides the
    accuracy of every later shift: analysed at a small shift, raw solves at large shifts were
    4e-10…7e-5 on level 1 and 1e-7…1e-2 on level 4; analysed at a shift that balances the two
    blocks (:meth:`~descriptorlqr.linalg.saddle.SaddlePointSolver.anchor_shift`), 5e-16…2e-13 at
    all shifts.  A factorisation that refinement cannot make accurate is still replaced by one
    with its own analysis (see :class:`~descriptorlqr.linalg.saddle.SaddlePointSolver`).

    Parameters
    ----------
    pattern : scipy.sparse.csr_matrix
        Square matrix with sorted indices and no duplicates; only its structure is used.
    dtype : numpy dtype
        ``float64`` (``mtype`` 11) or ``complex128`` (``mtype`` 13).
    max_factors : int
        Slots for simultaneous factorisations (PARDISO's ``maxfct``).
    """

    def __init__(self, pattern: sp.csr_matrix, dtype, max_factors: int = MAX_FACTORS_PER_ANALYSIS):
        fn, pt_type = pardiso_entry()
        self._fn, self._pt_ctype = fn, pt_type[0]
        self.dtype = np.dtype(dtype)
        self._mtype = 13 if self.dtype.kind == "c" else 11
        self.indptr, self.indices, self.shape = pattern.indptr, pattern.indices, pattern.shape
        self._ia = (pattern.indptr + 1).astype(np.int32)
        self._ja = (pattern.indices + 1).astype(np.int32)
        self._n = pattern.shape[0]
        self._pt = np.zeros(64, dtype=pt_type[1])
        self._iparm = np.zeros(64, dtype=np.int32)
        self._iparm[0] = 1  # use the values below
        self._iparm[1] = 2  # METIS nested dissection
        self._iparm[7] = 0  # iterative refinement only where pivots were perturbed (default 2 steps)
        self._iparm[9] = 13  # pivot perturbation 1e-13
        self._iparm[10] = 1  # scaling
        self._iparm[12] = 1  # weighted matching
        self.max_factors = int(max_factors)
        self._free = list(range(self.max_factors, 0, -1))  # PARDISO's matrix numbers, 1-based
        self._analysed = False
        #: Bytes of the analysis itself (PARDISO's permanent memory), shared by its factorisations.
        self.nbytes = 0
        #: Floating-point operations of one numerical factorisation (PARDISO's count, ``iparm(19)``,
        #: in whole millions: ``None`` below half a million), and the nonzeros of its factors: the
        #: same for every factorisation of this analysis.
        self.factor_flops: float | None = None
        self.factor_nnz = 0

    @property
    def analysed(self) -> bool:
        """The analysis has been done (by :meth:`analyse` or the first factorisation) and not released."""
        return self._analysed

    @property
    def full(self) -> bool:
        """No slot left for another factorisation."""
        return not self._free

    @property
    def live(self) -> int:
        """Factorisations currently held."""
        return self.max_factors - len(self._free)

    def call(self, phase: int, mnum: int, data: np.ndarray, rhs: np.ndarray, transpose: bool = False) -> np.ndarray:
        """One PARDISO call for matrix ``mnum`` with values ``data`` (OpenBLAS kept to one thread).

        ``transpose`` makes a solve phase solve with the (not conjugated) transpose.
        """
        self._iparm[11] = 2 if transpose else 0  # iparm(12): solve with Aᵀ
        with openblas_single_thread():
            b = np.asfortranarray(rhs, dtype=self.dtype)
            x = np.empty_like(b)  # PARDISO writes every entry (zeroing it took 0.3 s of RADI on level 4)
            err = ctypes.c_int32(0)
            i32 = ctypes.POINTER(ctypes.c_int32)
            self._fn(
                self._pt.ctypes.data_as(ctypes.POINTER(self._pt_ctype)),
                ctypes.byref(ctypes.c_int32(self.max_factors)),
                ctypes.byref(ctypes.c_int32(mnum)),
                ctypes.byref(ctypes.c_int32(self._mtype)),
                ctypes.byref(ctypes.c_int32(phase)),
                ctypes.byref(ctypes.c_int32(self._n)),
                data.ctypes.data_as(ctypes.c_void_p),
                self._ia.ctypes.data_as(i32),
                self._ja.ctypes.data_as(i32),
                np.zeros(1, dtype=np.int32).ctypes.data_as(i32),
                ctypes.byref(ctypes.c_int32(b.shape[1])),
                self._iparm.ctypes.data_as(i32),
                ctypes.byref(ctypes.c_int32(0)),
                b.ctypes.data_as(ctypes.c_void_p),
                x.ctypes.data_as(ctypes.c_void_p),
                ctypes.byref(err),
            )
        if err.value != 0:
            raise SolverError(f"PARDISO phase {phase} failed with error code {err.value}")
        return x

    def _check_pattern(self, matrix: sp.csr_matrix) -> None:
        if matrix.shape != self.shape or matrix.nnz != self.indices.size or not (
                np.array_equal(matrix.indptr, self.indptr) and np.array_equal(matrix.indices, self.indices)):
            raise ValueError("matrix does not have the sparsity pattern of this PARDISO analysis")

    def analyse(self, matrix: sp.csr_matrix) -> None:
        """Analyse (ordering, matching, scaling, symbolic factorisation) on the values of ``matrix``.

        Every later factorisation reuses its matching and scaling, so ``matrix`` should be one
        whose values represent all of them; without this call the first factorised matrix is used.
        """
        self._check_pattern(matrix)
        data = np.ascontiguousarray(matrix.data, dtype=self.dtype)
        self._iparm[17] = -1  # report the nonzeros of the factors in iparm(18)
        self._iparm[18] = -1  # report the factorisation's operations (millions) in iparm(19)
        self.call(11, 1, data, np.zeros((self._n, 1), dtype=self.dtype))
        self._analysed = True
        self.nbytes = int(self._iparm[15]) * 1024  # iparm(16): permanent memory of the analysis
        self.factor_nnz = int(self._iparm[17])  # the same for every factorisation (static pivoting)
        self.factor_flops = 1e6 * float(self._iparm[18]) if self._iparm[18] > 0 else None

    def factorize(self, matrix: sp.csr_matrix) -> PardisoFactor:
        """Numerical factorisation of ``matrix`` (this analysis's pattern) in a free slot."""
        if self.full:
            raise SolverError(f"all {self.max_factors} factorisation slots of this PARDISO analysis are in use")
        if self._analysed:
            self._check_pattern(matrix)
        else:
            self.analyse(matrix)  # checks the pattern
        data = np.ascontiguousarray(matrix.data, dtype=self.dtype)
        mnum = self._free.pop()
        empty = np.zeros((self._n, 1), dtype=self.dtype)
        try:
            self.call(22, mnum, data, empty)
        except SolverError:
            self._free.append(mnum)
            raise
        return PardisoFactor(self, mnum, data, self.factor_nnz * self.dtype.itemsize)

    def release(self, mnum: int) -> None:
        """Free the factors of matrix ``mnum``; the last one frees the analysis too."""
        if mnum in self._free:
            return
        empty = np.zeros((self._n, 1), dtype=self.dtype)
        self._free.append(mnum)
        try:
            if self.live == 0:
                self.call(-1, 1, np.zeros(1, dtype=self.dtype), empty)
                self._analysed, self.nbytes = False, 0
            else:
                self.call(0, mnum, np.zeros(1, dtype=self.dtype), empty)
        except Exception:  # noqa: BLE001 - releasing memory at interpreter exit may fail
            pass


class PardisoFactor(RefinedSolves):
    """MKL PARDISO factorisation of a real (mtype 11) or complex (mtype 13) unsymmetric matrix.

    :meth:`PardisoFactor.of` analyses and factorises one matrix; :meth:`PardisoAnalysis.factorize`
    makes factorisations that share one analysis (``shared`` is then true).  Solves are checked
    and refined here: on the saddle-point matrices of level 4 at small shifts the plain PARDISO
    solution had relative residual 1e-6 (no perturbed pivots reported, PARDISO's own refinement
    with ``iparm(8) = 1`` left it unchanged), which made RADI diverge after its residual reached
    1e-6.  One step of refinement in double precision restores 1e-13; it is done only for columns
    that need it (``refinements`` counts the steps).  Columns still above the tolerance after
    :data:`REFINE_MAXITER` steps are reported in ``last_unrefined`` / ``last_residual`` (never
    silently accepted: the saddle layer counts and logs them).
    """

    def __init__(self, analysis: PardisoAnalysis, mnum: int, data: np.ndarray, factor_bytes: int):
        self._analysis, self._mnum = analysis, mnum
        self.dtype = analysis.dtype
        self._n = analysis.shape[0]
        self._data = data
        self._matrix = sp.csr_matrix((data, analysis.indices, analysis.indptr), shape=analysis.shape)
        self.refinements = 0
        self.last_unrefined, self.last_residual = 0, 0.0  # of the last solve, read by the saddle layer
        #: Bytes of the factors and of the values kept for the residuals; a factorisation with its
        #: own analysis counts that too, a shared one leaves it to the analysis.
        self.nbytes = factor_bytes + data.nbytes + (analysis.nbytes if analysis.max_factors == 1 else 0)
        self.shared = analysis.max_factors > 1
        #: Operations of the factorisation and of one forward and backward substitution per column
        #: (two per factor entry; a complex multiply-add counts four real ones, as PARDISO counts).
        self.flops = analysis.factor_flops
        self.substitution_flops = (8.0 if self.dtype.kind == "c" else 2.0) * analysis.factor_nnz
        self._released = False

    @classmethod
    def of(cls, matrix: sp.spmatrix) -> PardisoFactor:
        """Analyse and factorise one matrix (an analysis of its own)."""
        a = sp.csr_matrix(matrix, copy=True)
        a.sum_duplicates()
        a.sort_indices()
        dtype = np.complex128 if np.iscomplexobj(a.data) else np.float64
        return PardisoAnalysis(a, dtype, max_factors=1).factorize(a)

    def _substitute(self, b: np.ndarray, transpose: bool) -> np.ndarray:
        return self._analysis.call(33, self._mnum, self._data, b, transpose)

    def _check_live(self) -> None:
        if self._released:
            raise SolverError("this PARDISO factorisation has been released")

    def release(self) -> None:
        """Free the factors now (also done when the object is garbage-collected)."""
        if getattr(self, "_released", True):
            return
        self._released = True
        self._analysis.release(self._mnum)

    def __del__(self):
        self.release()


class PardisoFactorizer:
    """How an operator factorises with PARDISO: its shifted saddle matrices of one form and data type share an analysis.

    The matrices of one form differ only in their values, so the analysis, most of a
    factorisation's cost, is made once (at the operator's anchor shift, whose matching and scaling
    serve every shift) and each further shift costs its numerical factorisation.  A factorisation
    whose solves refinement cannot make accurate is replaced (:meth:`repair`): one on the shared
    analysis by one with its own analysis, that one by SuperLU.

    Parameters
    ----------
    stats : CacheStats
        The operator's counters (analyses, refactorisations, SuperLU fallbacks).

    Example
    -------
    >>> from descriptorlqr.linalg.cache import CacheStats
    >>> PardisoFactorizer(CacheStats()).shared_bytes()
    0
    """

    #: Bytes of a complex factorisation over those of a real one: the values double.
    complex_ratio = 2.0

    def __init__(self, stats):
        self.stats = stats
        self._analyses: dict = {}  # (form, dtype kind) -> [PardisoAnalysis]

    def factorize(self, form: str, matrix: sp.csr_matrix, *, pattern: sp.csr_matrix | None = None, anchor=None):
        """Factorise ``matrix``: on the shared analysis of ``form`` when its ``pattern`` is given, else on its own.

        ``anchor(dtype)`` is the matrix the shared analysis is made on.
        """
        if pattern is None:
            return PardisoFactor.of(matrix)
        pool = self._analyses.setdefault((form, matrix.dtype.kind), [])
        analysis = next((a for a in pool if not a.full), None)
        if analysis is None:
            analysis = PardisoAnalysis(pattern, matrix.dtype)
            pool.append(analysis)
        if not analysis.analysed:
            analysis.analyse(anchor(matrix.dtype))
            self.stats.analyses += 1
        return analysis.factorize(matrix)

    def shared_bytes(self) -> int:
        """Bytes of the shared analyses."""
        return sum(a.nbytes for pool in self._analyses.values() for a in pool)

    def analysis_bytes(self, form: str) -> int:
        """Bytes of the largest shared analysis of ``form`` (0 without one)."""
        return max((a.nbytes for (f, _), pool in self._analyses.items() if f == form for a in pool), default=0)

    def repair(self, form: str, q: complex, factor, matrix: sp.csr_matrix):
        """A replacement for ``factor`` whose solves refinement could not make accurate, or ``None``.

        One on the shared analysis is redone with an analysis of its own; one with its own
        analysis by SuperLU (which has no such failure on these matrices, at more time and memory).
        """
        if not isinstance(factor, PardisoFactor):
            return None
        if factor.shared:
            log.warning("saddle-point factorisation (%s, q=%s): PARDISO solves stay at relative residual %.1e after "
                        "refinement; refactorising this shift with its own PARDISO analysis",
                        form, q, factor.last_residual)
            self.stats.own_analysis_refactorizations += 1
            return PardisoFactor.of(matrix)
        log.warning("saddle-point factorisation (%s, q=%s): PARDISO solves stay at relative residual %.1e after "
                    "refinement; refactorising this shift with SuperLU", form, q, factor.last_residual)
        self.stats.superlu_fallbacks += 1
        return SuperLUFactor(matrix)
