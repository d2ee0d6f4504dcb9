"""PETSc with MUMPS: sparse LU factorisations with the interface of the other backends, in one
process or across the ranks of ``mpirun``.

The program runs the same on every rank (SPMD): each rank holds the whole SciPy matrix, passes
its block of rows to a distributed PETSc AIJ matrix, MUMPS factorises it across the ranks, and
each solution is gathered back to every rank, so nothing above this file knows how many ranks
there are.  Only the factorisation and the substitutions are distributed; the dense work of the
solvers is repeated on each rank.

PETSc's **real** build is used, and a complex matrix ``A = Aᵣ + i Aᵢ`` is factorised in the
equivalent real form ``[[Aᵣ, −Aᵢ], [Aᵢ, Aᵣ]]`` (twice the unknowns): one process cannot load
PETSc's real and complex builds together, and with the real build the real shifts (Bernoulli
searches, real ADI shifts, time stepping) keep a real factorisation, not a complex one.  A solve
with the transpose ``Aᵀ`` of a complex ``A`` is the conjugate of a solve with ``Aᴴ``, whose real
form is the transpose of ``A``'s.

petsc4py is not a dependency of the package: ``make mpi-env`` builds an environment with Debian's
PETSc 3.18 (MUMPS 5.5, Open MPI 4.1), and :func:`petsc_available` says whether it can be used.
Solves are refined as PARDISO's are (:class:`~descriptorlqr.linalg.refine.RefinedSolves`).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from .refine import RefinedSolves

__all__ = ["PetscFactor", "petsc_available", "petsc_ranks", "PETSC_COMPLEX_RATIO"]

#: Bytes of a complex MUMPS factorisation (real form, twice the size) over a real one, measured at
#: a complex shift on levels 4 and 6 (docs/benchmarks.md, "MUMPS through PETSc").
PETSC_COMPLEX_RATIO = 3.7
#: MUMPS workspace increase over its estimate, in percent (``ICNTL(14)``): the zero block of a
#: saddle-point matrix delays pivots, which the default 20 % did not always hold.
MUMPS_WORKSPACE_PERCENT = 60


@functools.cache
def _petsc():
    """The ``petsc4py.PETSc`` module, or ``None`` when petsc4py cannot be imported."""
    try:
        import petsc4py
        petsc4py.init([])
        from petsc4py import PETSc
    except ImportError:
        return None
    return PETSc


def petsc_available() -> bool:
    """Whether the PETSc backend can be used: petsc4py imports and its PETSc has MUMPS.

    Returns
    -------
    bool
        ``True`` if ``backend='petsc'`` works in this process.

    Examples
    --------
    >>> isinstance(petsc_available(), bool)
    True
    """
    PETSc = _petsc()
    return PETSc is not None and bool(PETSc.Sys.hasExternalPackage("mumps"))


def petsc_ranks() -> int:
    """Number of MPI ranks of PETSc's world communicator (1 without petsc4py).

    Returns
    -------
    int
        The size of ``PETSC_COMM_WORLD``.

    Examples
    --------
    >>> petsc_ranks() >= 1
    True
    """
    PETSc = _petsc()
    return 1 if PETSc is None else PETSc.COMM_WORLD.getSize()


def _real_form(matrix: sp.csr_matrix) -> sp.csr_matrix:
    """``[[Aᵣ, −Aᵢ], [Aᵢ, Aᵣ]]`` of a complex matrix."""
    re, im = sp.csr_matrix(matrix.real), sp.csr_matrix(matrix.imag)
    return sp.bmat([[re, -im], [im, re]], format="csr")


class PetscFactor(RefinedSolves):
    """MUMPS LU factorisation of a square sparse matrix through PETSc, distributed over the ranks.

    Parameters
    ----------
    matrix : scipy.sparse matrix
        Real or complex, the same on every rank.

    Raises
    ------
    SolverError
        If petsc4py or MUMPS is missing, or MUMPS cannot factorise the matrix.

    Examples
    --------
    >>> import scipy.sparse as sp
    >>> A = sp.csr_matrix([[4.0, 1.0], [1.0, 3.0]])
    >>> fac = PetscFactor(A) if petsc_available() else None
    >>> fac is None or bool(np.allclose(A @ fac.solve(np.ones(2)), 1.0))
    True
    """

    def __init__(self, matrix: sp.spmatrix):
        PETSc = _petsc()
        if PETSc is None or not PETSc.Sys.hasExternalPackage("mumps"):
            raise SolverError("backend 'petsc' needs petsc4py with MUMPS: build the environment with `make mpi-env`")
        a = sp.csr_matrix(matrix, copy=True)
        a.sum_duplicates()
        a.sort_indices()
        self.dtype = np.dtype(np.complex128 if np.iscomplexobj(a.data) else np.float64)
        self._matrix = a
        self._n = a.shape[0]
        real = _real_form(a) if self.dtype.kind == "c" else a
        self._PETSc = PETSc
        comm = PETSc.COMM_WORLD
        self._mat = PETSc.Mat().createAIJ(size=real.shape, comm=comm)
        self._mat.setUp()
        r0, r1 = self._mat.getOwnershipRange()
        rows = real[r0:r1]
        self._mat.setPreallocationCSR((rows.indptr, rows.indices))
        self._mat.setValuesCSR(rows.indptr, rows.indices, rows.data)
        self._mat.assemble()
        self._rows = (r0, r1)
        options = PETSc.Options()
        options.setValue("mat_mumps_icntl_14", MUMPS_WORKSPACE_PERCENT)
        options.setValue("mat_mumps_icntl_4", 0)  # no MUMPS messages on standard output
        self._ksp = PETSc.KSP().create(comm)
        self._ksp.setOperators(self._mat)
        self._ksp.setType("preonly")
        pc = self._ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        try:
            self._ksp.setUp()
        except PETSc.Error as exc:
            self.release()
            raise SolverError(f"MUMPS could not factorise the matrix (PETSc error {exc.ierr})") from None
        self._factor = factor = pc.getFactorMatrix()
        #: Bytes held on all ranks: MUMPS's workspace allocated for the factorisation (``INFOG(19)``,
        #: millions of bytes; it holds the factors until they are freed: on level 4 at a complex
        #: shift 812 MB, where the factor entries, ``INFOG(29)``, are 431 MB) and the matrix kept
        #: for the residuals on every rank.
        self.nbytes = int(factor.getMumpsInfog(19) * 10**6 + petsc_ranks() * (a.data.nbytes + a.indices.nbytes))
        #: Operations of the factorisation (``RINFOG(3)``) and of one forward and backward
        #: substitution per column (two per factor entry, ``INFOG(29)``; negative: millions), in the
        #: real form of a complex matrix.  MUMPS reports them for all ranks alike, so the decisions
        #: made from them are the same on every rank (timings are not: on level 0 the timed cost,
        #: 3.61 and 3.74 solve calls on two ranks, straddled ``WIDE_SNAP_FROM``, and the ranks'
        #: RADI runs went apart and waited for each other).
        entries = factor.getMumpsInfog(29)
        self.flops = float(factor.getMumpsRinfog(3))
        self.substitution_flops = 2.0 * (entries if entries >= 0 else -entries * 10**6)
        self.refinements = 0
        self.last_unrefined, self.last_residual = 0, 0.0
        self.shared = False  # an analysis of its own, as PARDISO's ``PardisoFactor.of``

    def _solve_real(self, b: np.ndarray, transpose: bool) -> np.ndarray:
        """Solve the real (or real-form) system for all columns of ``b`` at once (every rank gets all of ``x``).

        One MUMPS multi-column solve (``MatMatSolve``); the transposed solve sets MUMPS's
        ``ICNTL(9)``, which petsc4py 3.18 offers no multi-column call for.
        """
        PETSc, comm = self._PETSc, self._mat.getComm()
        r0, r1 = self._rows
        size = ((r1 - r0, b.shape[0]), (None, b.shape[1]))
        rhs = PETSc.Mat().createDense(size=size, array=np.asfortranarray(b[r0:r1]), comm=comm)
        sol = PETSc.Mat().createDense(size=size, comm=comm)
        sol.setUp()
        rhs.assemble()
        sol.assemble()
        try:
            self._factor.setMumpsIcntl(9, 0 if transpose else 1)  # ICNTL(9) ≠ 1: solve with the transpose
            self._factor.matSolve(rhs, sol)
        except PETSc.Error as exc:
            raise SolverError(f"MUMPS solve failed (PETSc error {exc.ierr})") from None
        finally:
            self._factor.setMumpsIcntl(9, 1)
        local = np.array(sol.getDenseArray(), copy=True)
        rhs.destroy()
        sol.destroy()
        if comm.getSize() == 1:
            return local
        return np.vstack(comm.tompi4py().allgather(local))

    def _substitute(self, b: np.ndarray, transpose: bool) -> np.ndarray:
        if self.dtype.kind != "c":
            return self._solve_real(b, transpose)
        n = self._n
        if transpose:  # Aᵀ x = b  ⇔  Aᴴ x̄ = b̄, and the real form of Aᴴ is the transpose of A's
            b = b.conj()
        stacked = self._solve_real(np.vstack([b.real, b.imag]), transpose)
        x = stacked[:n] + 1j * stacked[n:]
        return x.conj() if transpose else x

    def _check_live(self) -> None:
        if self._ksp is None:
            raise SolverError("this PETSc factorisation has been released")

    def release(self) -> None:
        """Free the factors now (collective under MPI: every rank releases the same factorisations)."""
        self._factor = None  # owned by the KSP's preconditioner
        for name in ("_ksp", "_mat"):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.destroy()
            setattr(self, name, None)

