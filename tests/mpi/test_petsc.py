"""The PETSc/MUMPS backend against PARDISO/SuperLU, on one rank or under ``mpirun -n 2`` (``make test-mpi``).

Skipped where petsc4py is missing (the environment of ``make test``).  Every rank runs the same
test; the factorisations are distributed and each rank checks the gathered result.
"""

import os

import numpy as np
import pytest
import scipy.sparse as sp

from descriptorlqr.linalg.petsc import PetscFactor, petsc_available, petsc_ranks

pytestmark = pytest.mark.skipif(not petsc_available(), reason="petsc4py with MUMPS is not installed (make mpi-env)")


def test_ranks_are_those_of_the_launcher():
    assert petsc_ranks() == int(os.environ.get("OMPI_COMM_WORLD_SIZE", "1"))


@pytest.mark.parametrize("complex_matrix", [False, True])
@pytest.mark.parametrize("transpose", [False, True])
def test_solves_real_and_complex_matrices_and_their_transposes(complex_matrix, transpose):
    rng = np.random.default_rng(7)
    n = 300
    A = sp.random(n, n, 0.03, random_state=1) + 4 * sp.eye(n)
    if complex_matrix:
        A = A + 1j * sp.random(n, n, 0.03, random_state=2)
    A = sp.csr_matrix(A)
    b = rng.standard_normal((n, 4)) + 1j * rng.standard_normal((n, 4))
    fac = PetscFactor(A)
    x = fac.solve(b, transpose=transpose)
    op = A.T if transpose else A
    assert np.linalg.norm(op @ x - b) / np.linalg.norm(b) < 1e-13
    assert fac.last_unrefined == 0 and fac.nbytes > 0
    fac.release()


def test_mumps_counts_the_operations_of_its_factorisations_alike_on_every_rank():
    """Dense LU's counts (2n³/3 flops, n² entries) on a dense pattern; the same numbers on all ranks."""
    from petsc4py import PETSc

    n = 600
    A = np.random.default_rng(0).standard_normal((n, n)) + n * np.eye(n)
    fac = PetscFactor(sp.csr_matrix(A))
    assert fac.flops == pytest.approx(2 * n**3 / 3, rel=0.02)
    assert fac.substitution_flops == pytest.approx(2 * n**2, rel=1e-3)
    counts = PETSc.COMM_WORLD.tompi4py().allgather((fac.flops, fac.substitution_flops))
    assert len(set(counts)) == 1
    fac.release()


def test_a_singular_matrix_is_a_solver_error():
    from descriptorlqr.errors import SolverError

    A = sp.csr_matrix(np.array([[1.0, 2.0], [2.0, 4.0]]))
    with pytest.raises(SolverError, match="MUMPS"):
        PetscFactor(A).solve(np.ones(2))


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
def test_lqr_on_level0_matches_the_default_backend(model_factory, method):
    """Re 300, λ 1: the same K as PARDISO (or SuperLU) to 1e-9, certified."""
    sys = model_factory(300.0).sys
    ref = sys.lqr(lam=1.0, method=method, progress=False)
    res = sys.with_backend("petsc").lqr(lam=1.0, method=method, progress=False)
    assert np.linalg.norm(res.K - ref.K) / np.linalg.norm(ref.K) < 1e-9
    if method == "radi":  # decided from MUMPS's counts, alike on every rank, not from each rank's timings
        assert res.history.steps[0]["shift_strategy"]["factor_solve_ratio_from"] == "operations"
    assert res.history.certified_residual < 1e-10
    assert res.E.real.max() < 0


def test_eigenvalues_on_level0_match_the_default_backend(model_factory):
    sys = model_factory(300.0).sys
    for sigma in (0.0, 0.5 + 3j):
        ref = sys.eigs(k=6, sigma=sigma)
        ref = np.concatenate([ref, ref.conj()])  # a real pencil: a pair may straddle the 6th place
        for z in sys.with_backend("petsc").eigs(k=6, sigma=sigma):
            assert np.abs(ref - z).min() < 1e-9 * max(1.0, abs(z)), (sigma, z)


def test_the_shift_budget_knows_what_a_complex_factorisation_holds(model_factory):
    """MUMPS's real form of a complex matrix: the ratio the cyclic-shift count is sized by, measured."""
    op = model_factory(300.0).sys.with_backend("petsc").operator
    cost = op.factor_cost()
    op.clear()
    op.stats.peak_bytes = 0
    op.solve(-1.68 + 3.67j, np.ones((op.n, 1)))
    measured = op.stats.peak_bytes / cost.factor_bytes
    assert 0.75 * cost.complex_ratio < measured < 1.25 * cost.complex_ratio, measured
