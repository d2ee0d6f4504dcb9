"""Sparse direct solver backends: MKL PARDISO (real and complex) and SciPy SuperLU.

:func:`factorize` returns an object with ``solve(rhs)``, ``release()`` and ``nbytes`` (memory
held by the factors); :class:`PardisoAnalysis` factorises many matrices of one sparsity pattern
on one PARDISO analysis.  PARDISO is reached through the MKL runtime that ``pypardiso`` loads; pypardiso
itself only handles real matrices, so the calls (real unsymmetric ``mtype=11`` and complex
unsymmetric ``mtype=13``) are made here directly.  SuperLU always runs with COLAMD ordering
inside ``threadpool_limits(1)`` (threaded BLAS made complex SuperLU factorisations 10-20x
slower on a loaded 2-core machine).
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from threadpoolctl import ThreadpoolController

from ..errors import SolverError

# MKL (GNU OpenMP layer) spins its threads after each PARDISO call and then competes with
# OpenBLAS (ARPACK, numpy) for the two cores: measured 16-24 ms instead of 1-3 ms per level-1
# solve interleaved with BLAS work.  A passive wait policy removes that; it must be set before
# libgomp is loaded, i.e. before pypardiso is imported (done lazily below).
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_THREADS = ThreadpoolController()  # created once: per-call threadpool_limits() rescans the libraries
# NB: ``limit(limits={"openblas": 1})`` matches no library (the keys are user APIs or
# prefixes, and the prefix is "libscipy_openblas"): select by internal API instead.
_OPENBLAS = _THREADS.select(internal_api="openblas")


def openblas_single_thread():
    """Context pinning OpenBLAS (numpy/ARPACK) to one thread while MKL keeps its threads.

    Tall-skinny BLAS work between sparse solves gains nothing from threads, and OpenBLAS
    threads spinning between calls slowed interleaved PARDISO solves 3-5x on 2 cores.
    """
    return _OPENBLAS.limit(limits=1)


def openblas_all_threads():
    """Context giving OpenBLAS every core again, for dense BLAS-3 work between the sparse phases.

    The certificate of a Riccati solution is Gram matrices and eigendecompositions of a few
    hundred columns (see :mod:`descriptorlqr.equations.certify`), where threads pay.
    """
    return _OPENBLAS.limit(limits=os.cpu_count() or 1)


__all__ = ["available_backends", "factorize", "resolve_backend", "openblas_single_thread", "openblas_all_threads",
           "PardisoAnalysis", "spd_factorize"]


@functools.cache
def _pardiso_function():
    """The MKL ``pardiso`` symbol with its argument types, or ``None`` if unavailable."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    try:
        from pypardiso import PyPardisoSolver
    except Exception:  # noqa: BLE001 - any import problem means "not available"
        return None
    try:
        solver = PyPardisoSolver()
    except Exception:  # noqa: BLE001
        return None
    return solver._mkl_pardiso, solver._pt_type


def available_backends() -> list[str]:
    """Names of the sparse direct backends that work on this machine."""
    names = ["superlu"]
    if _pardiso_function() is not None:
        names.insert(0, "pardiso")
    return names


#: Saddle-point systems smaller than this use SuperLU under ``backend='auto'``.  Measured
#: (9 right-hand sides, complex shift): level 0 (1.2k unknowns) a tie; level 1 (5.4k)
#: PARDISO 5.1 ms vs SuperLU 8.1 ms; level 2 (13.9k) 15 ms vs 37 ms per block solve.
AUTO_PARDISO_MIN_SIZE = 2_000


def resolve_backend(backend: str, size: int | None = None) -> str:
    """Map ``'auto'`` to the fastest available backend and validate explicit names."""
    names = available_backends()
    if backend == "auto":
        if "pardiso" in names and (size is None or size >= AUTO_PARDISO_MIN_SIZE):
            return "pardiso"
        return "superlu"
    if backend not in ("pardiso", "superlu"):
        raise ValueError(f"backend must be 'auto', 'pardiso' or 'superlu', got {backend!r}")
    if backend not in names:
        raise ValueError(f"backend {backend!r} is not available here (available: {names})")
    return backend


class SuperLUFactor:
    """SuperLU factorisation (COLAMD, one BLAS thread)."""

    def __init__(self, matrix: sp.spmatrix, *, symmetric: bool = False):
        with openblas_single_thread():
            try:
                if symmetric:  # diagonal pivots of a symmetric ordering: M = Pᵀ L D Lᵀ P
                    self._lu = spla.splu(sp.csc_matrix(matrix), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                                         options={"SymmetricMode": True})
                else:
                    self._lu = spla.splu(sp.csc_matrix(matrix), permc_spec="COLAMD")
            except RuntimeError as exc:
                raise SolverError(f"SuperLU could not factorise the matrix: {exc}") from None
        self.dtype = self._lu.L.dtype
        self.nbytes = int((self._lu.L.nnz + self._lu.U.nnz) * self.dtype.itemsize * 1.5)
        self.last_unrefined, self.last_residual = 0, 0.0  # no refinement: same interface as PARDISO

    def solve(self, rhs: np.ndarray, refine_tol: float | None = None, transpose: bool = False) -> np.ndarray:
        """Solve with the factors, or with their transpose (``refine_tol`` is accepted for
        symmetry with PARDISO: SuperLU solves of these matrices are accurate to 1e-14 without
        refinement)."""
        if self._lu is None:
            raise SolverError("this SuperLU factorisation has been released")
        rhs = np.asarray(rhs)
        if np.iscomplexobj(rhs) and self.dtype.kind != "c":
            return self.solve(rhs.real, transpose=transpose) + 1j * self.solve(rhs.imag, transpose=transpose)
        with openblas_single_thread():
            return self._lu.solve(np.asarray(rhs, dtype=np.result_type(self.dtype, rhs.dtype)),
                                  trans="T" if transpose else "N")

    def release(self) -> None:
        """Drop the factors (same interface as :meth:`PardisoFactor.release`)."""
        self._lu = None


def spd_factorize(matrix: sp.spmatrix) -> SuperLUFactor:
    """Factorise a symmetric matrix with diagonal pivots and check that it is positive definite.

    With a symmetric ordering and no row interchanges the pivots are the ``D`` of
    ``P M Pᵀ = L D Lᵀ``, and by Sylvester's law of inertia ``M`` is positive definite exactly
    when all of them are positive (level-1 mass matrix: 24 ms).

    Raises
    ------
    SolverError
        If ``matrix`` is not positive definite (the message gives the count of non-positive pivots).
    """
    fac = SuperLUFactor(matrix, symmetric=True)
    pivots = fac._lu.U.diagonal()
    if not np.array_equal(fac._lu.perm_r, fac._lu.perm_c):
        raise SolverError("a zero pivot forced a row interchange: the matrix is singular or indefinite")
    bad = int(np.sum(pivots <= 0))
    if bad:
        raise SolverError(f"{bad} of {pivots.size} pivots of its L D Lᵀ factorisation are not positive")
    return fac


#: Relative residual (per right-hand side) that PARDISO solves are refined to.
REFINE_TOL = 1e-12
#: Refinement steps at most; each costs one more forward/backward substitution.
REFINE_MAXITER = 3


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
        fn, pt_type = _pardiso_function()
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
            x = np.zeros_like(b)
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
        self.call(11, 1, data, np.zeros((self._n, 1), dtype=self.dtype))
        self._analysed = True
        self.nbytes = int(self._iparm[15]) * 1024  # iparm(16): permanent memory of the analysis
        self._factor_nnz = int(self._iparm[17])  # the same for every factorisation (static pivoting)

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
        return PardisoFactor(self, mnum, data, self._factor_nnz * self.dtype.itemsize)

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


class PardisoFactor:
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
        self._released = False

    @classmethod
    def of(cls, matrix: sp.spmatrix) -> PardisoFactor:
        """Analyse and factorise one matrix (an analysis of its own)."""
        a = sp.csr_matrix(matrix, copy=True)
        a.sum_duplicates()
        a.sort_indices()
        dtype = np.complex128 if np.iscomplexobj(a.data) else np.float64
        return PardisoAnalysis(a, dtype, max_factors=1).factorize(a)

    def _call(self, phase: int, rhs: np.ndarray, transpose: bool = False) -> np.ndarray:
        return self._analysis.call(phase, self._mnum, self._data, rhs, transpose)

    def solve(self, rhs: np.ndarray, refine_tol: float | None = None, transpose: bool = False) -> np.ndarray:
        """Solve (with the transpose if ``transpose``) and refine each column to relative residual
        ``refine_tol`` (default :data:`REFINE_TOL`)."""
        rhs = np.asarray(rhs)
        if np.iscomplexobj(rhs) and self.dtype.kind != "c":
            xr = self.solve(rhs.real, refine_tol, transpose)
            unrefined, worst = self.last_unrefined, self.last_residual
            xi = self.solve(rhs.imag, refine_tol, transpose)
            self.last_unrefined, self.last_residual = self.last_unrefined + unrefined, max(worst, self.last_residual)
            return xr + 1j * xi
        if self._released:
            raise SolverError("this PARDISO factorisation has been released")
        tol = REFINE_TOL if refine_tol is None else refine_tol
        vec = rhs.ndim == 1
        b = np.asarray(rhs.reshape(self._n, -1), dtype=self.dtype)
        x = self._call(33, b, transpose)
        bnorm = np.maximum(np.linalg.norm(b, axis=0), np.finfo(float).tiny)
        matrix = self._matrix.T if transpose else self._matrix
        for step in range(REFINE_MAXITER + 1):
            r = b - matrix @ x
            rel = np.linalg.norm(r, axis=0) / bnorm
            bad = rel > tol
            if not bad.any() or step == REFINE_MAXITER:
                break
            x[:, bad] += self._call(33, r[:, bad], transpose)
            self.refinements += 1
        self.last_unrefined = int(bad.sum())
        self.last_residual = float(rel.max())
        return np.ascontiguousarray(x[:, 0] if vec else x)

    def release(self) -> None:
        """Free the factors now (also done when the object is garbage-collected)."""
        if getattr(self, "_released", True):
            return
        self._released = True
        self._analysis.release(self._mnum)

    def __del__(self):
        self.release()


def factorize(matrix: sp.spmatrix, backend: str = "auto") -> SuperLUFactor | PardisoFactor:
    """Factorise a square sparse matrix with the chosen backend."""
    name = resolve_backend(backend, matrix.shape[0])
    if name == "pardiso":
        return PardisoFactor.of(matrix)
    return SuperLUFactor(matrix)
