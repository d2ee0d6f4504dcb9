"""Large-scale LQR against dense python-control: the flow physics on the projected level-0 model, the
machinery (cache, shifts, errors, factors) on small synthetic index-2 systems."""

import logging

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

import descriptorlqr as dl
from descriptorlqr.equations.bernoulli import bernoulli_sign
from descriptorlqr.equations.dense import lyap_dense, verify
from descriptorlqr.equations.lyapunov import lyap
from descriptorlqr.equations.shifts import penzl_shifts
from descriptorlqr.errors import SolverError
from descriptorlqr.linalg.backends import available_backends
from descriptorlqr.linalg.lowrank import LowRankFactor
from descriptorlqr.linalg.saddle import SaddlePointSolver
from descriptorlqr.operators import feedback_update
from descriptorlqr.spectrum import eigs_near, unstable_eigenpairs
from descriptorlqr.synthetic import random_index2

#: The Re x lam grid; lam = 1 in the fast suite (its dense references are shared by other tests:
#: a dense level-0 LQR takes about 20 s), the rest with ``make test-slow``.
GRID = [pytest.param(Re, lam, marks=[] if lam == 1.0 else [pytest.mark.slow])
        for Re in (100.0, 300.0, 500.0) for lam in (0.1, 1.0, 2.0)]


@pytest.mark.parametrize("Re, lam", GRID)
def test_newton_adi_matches_dense_care(model_factory, dense_factory, Re, lam):
    sys = model_factory(Re).sys
    res = sys.lqr(lam=lam, method="newton-adi")
    K, S, E = res
    Kd, _, Ed = dense_factory(Re, lam)
    err = np.linalg.norm(K - Kd) / np.linalg.norm(Kd)
    check = verify(sys, K, lam, S, compare=False)
    print(f"Re={Re:g} lam={lam:g}: |K-Kd|/|Kd|={err:.2e}, residual {res.history.final_residual:.2e} "
          f"(dense {check.residual:.2e}), Newton {len(res.history.steps)}, K0 {res.history.K0_source}, "
          f"max Re(E) {check.closed_loop.real.max():.3f}")
    assert err <= 1e-6
    assert res.history.final_residual <= 1e-10
    assert check.residual <= 1e-10
    # the factored residual is the dense projected residual
    assert check.residual == pytest.approx(res.history.final_residual, rel=1e-3, abs=1e-13)
    assert check.stable and np.all(E.real < 0)
    assert res.history.K0_source == ("zero" if Re < 250 else "bernoulli")


def test_lyapunov_adi_matches_dense():
    sys = random_index2(120, 25, seed=4)  # stable, index 2
    W = sys.C.T
    S = lyap(sys, W, tol=1e-13)
    T = sys.nullspace_basis()
    ZT = T.T @ (sys.M @ S.Z)
    X = ZT @ ZT.T
    Xd = lyap_dense(sys, sys.project_dual(W))
    err = np.linalg.norm(X - Xd) / np.linalg.norm(Xd)
    print(f"ADI vs dense Lyapunov: {err:.2e} with rank {S.rank}")
    assert err <= 1e-8
    assert np.isrealobj(S.Z)


def test_lyapunov_controllability_form():
    sys = random_index2(120, 25, seed=4)
    S = sys.lyap(sys.B, transpose=False, tol=1e-13)
    T = sys.nullspace_basis()
    ZT = T.T @ (sys.M @ S.Z)
    Xd = lyap_dense(sys, sys.project_dual(sys.B), transpose=False)
    assert np.linalg.norm(ZT @ ZT.T - Xd) / np.linalg.norm(Xd) <= 1e-8


@pytest.mark.parametrize("Re", [300.0, 500.0])
def test_bernoulli_K0_mirrors_unstable_eigenvalues(model_factory, Re):
    sys = model_factory(Re).sys
    b = sys.bernoulli()
    assert b.eigenvalues.size == 2
    open_loop = eigs_near(sys, k=12)
    closed = eigs_near(sys, k=12, K=b.K0)
    mirrored = -b.eigenvalues.real + 1j * b.eigenvalues.imag
    for z in mirrored:
        d = np.min(np.abs(closed - z))
        print(f"mirrored {z:.6f}: distance {d:.1e}")
        assert d < 1e-8 * abs(z)
    stable_open = open_loop[open_loop.real < 0]
    # nothing else moved (compare the eigenvalues both computations found)
    common = [z for z in stable_open if np.min(np.abs(closed - z)) < 1e-2]
    assert len(common) >= len(stable_open) - 4
    for z in common:
        assert np.min(np.abs(closed - z)) < 1e-8 * max(1, abs(z))
    assert np.all(closed.real < 0)


def test_bernoulli_sign_solves_small_equation():
    rng = np.random.default_rng(5)
    A = np.diag([0.3 + 2j, 0.3 - 2j, 1.0]) + 0.1 * rng.standard_normal((3, 3))
    B = rng.standard_normal((3, 2))
    E = np.eye(3) + 0.1 * rng.standard_normal((3, 3))
    X = bernoulli_sign(A, B, E)
    R = A.conj().T @ X @ E + E.conj().T @ X @ A - E.conj().T @ X @ B @ B.conj().T @ X @ E
    assert np.abs(R).max() < 1e-10 * np.abs(X).max()
    cl = np.linalg.eigvals(np.linalg.solve(E, A - B @ B.conj().T @ X @ E))
    ol = np.linalg.eigvals(np.linalg.solve(E, A))
    np.testing.assert_allclose(np.sort_complex(cl), np.sort_complex(-ol.conj()), atol=1e-9)


@pytest.mark.parametrize("q", [-0.7, -0.7 + 2.5j])
@pytest.mark.parametrize("transpose", [True, False])
def test_backends_agree(model_factory, q, transpose, rng):
    sys = model_factory(300.0).sys
    names = available_backends()
    K = 1e-2 * rng.standard_normal((2, sys.n_v))
    rhs = rng.standard_normal((sys.n_v, 3))
    sols = {}
    for name in names:
        sad = SaddlePointSolver(sys.M, sys.A, sys.G, backend=name)
        sols[name] = sad.solve(q, rhs, transpose=transpose, update=feedback_update(K, sys.B, transpose))
    ref = sols["superlu"]
    for name, x in sols.items():
        assert np.linalg.norm(x - ref) / np.linalg.norm(ref) <= 1e-12, name
    # the SMW solve is the solve with the dense low-rank update
    Ablk = (sys.A.T - K.T @ sys.B.T) if transpose else (sys.A - sys.B @ K)
    F = np.block([[Ablk + q * sys.M.toarray(), sys.G.toarray()], [sys.G.T.toarray(), np.zeros((sys.n_p, sys.n_p))]])
    full = np.linalg.solve(F, np.vstack([rhs, np.zeros((sys.n_p, 3))]))[: sys.n_v]
    assert np.linalg.norm(full - ref) / np.linalg.norm(full) <= 1e-10


@pytest.mark.skipif("pardiso" not in available_backends(), reason="MKL PARDISO not available")
def test_pardiso_solves_are_refined_to_the_residual_tolerance(model_factory, rng, monkeypatch, caplog):
    from descriptorlqr.linalg import refine as backends  # where the refinement constants live

    sys = model_factory(500.0).sys
    sad = SaddlePointSolver(sys.M, sys.A, sys.G, backend="pardiso")
    F = sad.matrices.matrix(("T", -0.25))
    rhs = np.zeros((F.shape[0], 4))
    rhs[: sys.n_v] = rng.standard_normal((sys.n_v, 4))
    fac = sad.factor("T", -0.25)
    x = fac.solve(rhs)
    rel = np.linalg.norm(F @ x - rhs, axis=0) / np.linalg.norm(rhs, axis=0)
    assert rel.max() <= backends.REFINE_TOL
    # a stricter tolerance than double precision can give forces the refinement steps, which stop
    monkeypatch.setattr(backends, "REFINE_TOL", 1e-30)
    before = fac.refinements
    fac.solve(rhs)
    assert fac.refinements - before == backends.REFINE_MAXITER
    assert fac.last_unrefined == 4 and 0 < fac.last_residual < 1e-12
    # a per-call tolerance (the eigenvalue searches) overrides the default
    before = fac.refinements
    x = fac.solve(rhs, refine_tol=1e-9)
    assert fac.refinements - before < backends.REFINE_MAXITER
    assert (np.linalg.norm(F @ x - rhs, axis=0) / np.linalg.norm(rhs, axis=0)).max() <= 1e-9
    # ... and the saddle layer never accepts unrefined solves silently: it refactorises that shift,
    # first with a PARDISO analysis of its own, then with SuperLU
    assert fac.shared
    with caplog.at_level(logging.WARNING, logger="descriptorlqr.linalg"):
        x = sad.solve(-0.25, rhs[: sys.n_v])
    stats = sad.stats.as_dict()
    assert stats["own_analysis_refactorizations"] == 1 and stats["superlu_fallbacks"] == 1
    assert "its own PARDISO analysis" in caplog.text and "refactorising this shift with SuperLU" in caplog.text
    assert type(sad.factor("T", -0.25)).__name__ == "SuperLUFactor"
    ref = SaddlePointSolver(sys.M, sys.A, sys.G, backend="superlu").solve(-0.25, rhs[: sys.n_v])
    assert np.linalg.norm(x - ref) <= 1e-12 * np.linalg.norm(ref)
    with pytest.raises(SolverError, match="released"):  # the replaced factorisation is freed
        fac.solve(rhs)


@pytest.mark.parametrize("backend", available_backends())
def test_both_forms_solve_with_one_factorisation(model_factory, rng, backend):
    """``[[A + qM − BK, G], [Gᵀ, 0]]`` is solved with the transposed factorisation of ``[[Aᵀ + qM, G], [Gᵀ, 0]]``."""
    sys = model_factory(300.0).sys
    sad = SaddlePointSolver(sys.M, sys.A, sys.G, backend=backend)
    K = rng.standard_normal((sys.ninputs, sys.n_v))
    rhs = rng.standard_normal((sys.n_v, 3))
    for q in (-0.7, -0.5 - 3j):
        for KK in (None, K):
            x = sad.solve(q, rhs, transpose=False, update=feedback_update(KK, sys.B, False))
            F = sp.bmat([[sys.A + q * sys.M - (0 if KK is None else sp.csr_matrix(sys.B @ KK)), sys.G],
                         [sys.G.T, None]]).tocsc()
            full = np.vstack([rhs, np.zeros((sys.n_p, 3))])
            exact = spla.spsolve(F, full)[: sys.n_v]
            assert np.linalg.norm(x - exact) <= 1e-11 * np.linalg.norm(exact)
        sad.solve(q, rhs, transpose=True)  # the transposed form hits the same factorisation
    assert sad.stats.misses == 2 and set(sad._cache) == {("T", -0.7), ("T", -0.5 - 3j)}


@pytest.mark.skipif("pardiso" not in available_backends(), reason="MKL PARDISO not available")
def test_pardiso_shifts_share_one_analysis(model_factory, rng):
    """All shifts of one form and data type are factorised on one PARDISO analysis."""
    from descriptorlqr.linalg.pardiso import PardisoFactor

    sys = model_factory(500.0).sys
    sad = SaddlePointSolver(sys.M, sys.A, sys.G, backend="pardiso")
    ref = SaddlePointSolver(sys.M, sys.A, sys.G, backend="superlu")
    rhs = rng.standard_normal((sys.n_v, 3))
    shifts = (0.0, -0.25, -30.0, -0.5 + 2j, -3.0 + 10j, -0.05 + 0.3j)
    for q in shifts:
        x = sad.solve(q, rhs)
        assert np.linalg.norm(x - ref.solve(q, rhs)) <= 1e-12 * np.linalg.norm(x), q
    stats = sad.stats.as_dict()
    assert stats["factorizations"] == len(shifts) and stats["pardiso_analyses"] == 2  # real and complex
    assert all(f.shared for f in sad._cache.values())
    # a shared factorisation holds less than one with its own analysis (which counts the analysis)
    own = PardisoFactor.of(sad.matrices.matrix(("T", -0.25)))
    assert sad.factor("T", -0.25).nbytes < own.nbytes
    assert sad.cached_bytes == sum(f.nbytes for f in sad._cache.values()) + sum(
        a.nbytes for pool in sad._factorizer._analyses.values() for a in pool)
    # evicting frees the slots; the last factorisation of an analysis frees the analysis too
    (real,), (cplx,) = sad._factorizer._analyses[("T", "f")], sad._factorizer._analyses[("T", "c")]
    assert real.live == 3 and cplx.live == 3
    sad.memory_budget = 0
    x = sad.solve(-1.0, rhs)  # a miss: the eviction pass leaves only this factorisation
    assert len(sad._cache) == 1 and real.live == 1 and cplx.live == 0 and cplx.nbytes == 0
    assert np.linalg.norm(x - ref.solve(-1.0, rhs)) <= 1e-12 * np.linalg.norm(x)
    x = sad.solve(-1.0 + 1j, rhs)  # a new analysis on the freed handle
    assert np.linalg.norm(x - ref.solve(-1.0 + 1j, rhs)) <= 1e-12 * np.linalg.norm(x)
    assert sad.stats.analyses == 3


@pytest.mark.skipif("pardiso" not in available_backends(), reason="MKL PARDISO not available")
def test_pardiso_analysis_at_the_anchor_shift_needs_no_refinement(model_factory, rng):
    """Analysed at ``−τ(1 + i)`` (``−τ``), small and large shifts solve to 1e-12 unrefined.

    Analysed at the first shift (``−0.25``, as before) ``q = −200`` solved to 2e-10 here.
    """
    sys = model_factory(500.0).sys
    sad = SaddlePointSolver(sys.M, sys.A, sys.G, backend="pardiso")
    anchor = sad.anchor_shift(np.float64)
    assert anchor < 0 and sad.anchor_shift(np.complex128) == anchor * (1 + 1j)
    rhs = rng.standard_normal((sys.n_v, 9))
    for q in (-0.25, -200.0, -0.5 - 3j, -25.0 + 60j, -150.0 + 230j):
        sad.solve(q, rhs)
        assert sad.factor("T", q).refinements == 0, q


def test_openblas_single_thread_limits_every_openblas():
    """Regression: ``limits={"openblas": 1}`` matched no library, so BLAS threads kept spinning
    between PARDISO solves (ARPACK steps took 5 ms instead of 0.3 ms on level 1)."""
    from descriptorlqr.linalg.threads import openblas_single_thread, thread_controller

    libs = [d for d in thread_controller().info() if d["internal_api"] == "openblas"]
    assert libs
    with openblas_single_thread():
        assert all(d["num_threads"] == 1 for d in thread_controller().info() if d["internal_api"] == "openblas")


@pytest.mark.parametrize("Re", [300.0, 500.0])
def test_unstable_eigenpairs_are_polished_to_working_accuracy(model_factory, Re):
    """ARPACK runs at tolerance 1e-8; inverse iteration at the eigenvalue gives 1e-12 and better."""
    sys = model_factory(Re).sys
    lam, H, W = unstable_eigenpairs(sys)
    assert lam.size == 2 and np.allclose(lam[0], np.conj(lam[1]))
    for i, li in enumerate(lam):
        h, w = H[:, i], W[:, i]
        right = sys.operator.solve_mass(sys.A @ h - li * (sys.M @ h))  # Leray part of the residual
        left = sys.operator.solve_mass(sys.A.T @ w - np.conj(li) * (sys.M @ w))
        print(f"{li:.8f}: right {np.linalg.norm(right) / np.linalg.norm(h):.1e}, "
              f"left {np.linalg.norm(left) / np.linalg.norm(w):.1e}")
        assert np.linalg.norm(right) <= 1e-12 * np.linalg.norm(h)
        assert np.linalg.norm(left) <= 1e-12 * np.linalg.norm(w)
        assert abs(w.conj() @ (sys.M @ h) - 1) <= 1e-12


@pytest.mark.slow
def test_radi_converges_on_level4():
    """Regression: unrefined PARDISO solves (residual 1e-6) made RADI diverge here after 1e-6."""
    sys = dl.von_karman(level=4, Re=500.0).sys
    res = sys.lqr(lam=1.0, method="radi", factor=False)
    h = res.history
    print(f"level 4 RADI: {h.steps[0]['adi_steps']} steps, residual {h.final_residual:.2e}, "
          f"sketch estimate {h.certified_residual:.2e}, {h.timings}, {h.shift_memory}, {h.solver}")
    assert h.converged and h.final_residual <= 1e-10
    assert h.certificate["method"] == "sketch" and h.certified_residual <= 1e-10
    assert np.all(res.E.real < 0)
    assert h.solver["factorizations"] <= h.shift_memory["num_shifts"] + 10


def test_factor_cache_reuses_and_respects_budget(rng):
    sys = random_index2(120, 25, seed=4)
    sad = SaddlePointSolver(sys.M, sys.A, sys.G, backend="superlu")
    x = rng.standard_normal(sys.n_v)
    for q in (-1.0, -2.0, -1.0):
        sad.solve(q, x)
    assert sad.stats.misses == 2 and sad.stats.hits == 1
    one = sad.cached_bytes / 2
    small = SaddlePointSolver(sys.M, sys.A, sys.G, backend="superlu", memory_budget=int(1.5 * one))
    for q in (-1.0, -2.0, -3.0):
        small.solve(q, x)
    assert small.stats.evictions == 2 and len(small._cache) == 1
    before = sad.cached_bytes
    sad.release(-1.0)  # freed at once, not counted as an eviction; a later solve refactorises
    assert sad.cached_bytes < before and sad.stats.evictions == 0
    sad.solve(-1.0, x)
    assert sad.stats.misses == 3


def test_shifts_are_stable_and_paired():
    sys = random_index2(120, 25, seed=4)
    p = penzl_shifts(sys, num=12)
    assert np.all(p.real < 0)
    i = 0
    while i < p.size:
        if p[i].imag != 0:
            assert p[i + 1] == np.conj(p[i])
            i += 2
        else:
            i += 1


def test_bad_input_errors():
    sys = random_index2(80, 15, unstable=[0.4, 0.2 + 3j], seed=2)
    with pytest.raises(dl.ControlArgument, match="lam must be a positive"):
        sys.lqr(lam=0.0)
    with pytest.raises(dl.ControlArgument, match="lam must be a positive"):
        sys.lqr(lam=-1.0)
    with pytest.raises(dl.ControlDimension, match="K0 must have shape"):
        sys.lqr(lam=1.0, K0=np.zeros((3, 5)))
    with pytest.raises(dl.StabilityError, match="K0 does not stabilise"):
        sys.lqr(lam=1.0, K0=np.zeros((2, sys.n_v)))
    K0 = np.zeros((2, sys.n_v))
    K0[0, 0] = np.nan
    with pytest.raises(dl.ControlArgument, match="K0 has non-finite"):
        sys.lqr(lam=1.0, K0=K0)


def test_nonconvergence_carries_history():
    sys = random_index2(80, 15, unstable=[0.4, 0.2 + 3j], seed=2)
    with pytest.raises(dl.ConvergenceError) as info:
        sys.lqr(lam=1.0, method="newton-adi", maxiter=1)
    assert len(info.value.history.steps) == 1
    assert info.value.result.K.shape == (2, sys.n_v)
    with pytest.warns(RuntimeWarning, match="did not converge"):
        res = sys.lqr(lam=1.0, method="newton-adi", maxiter=1, on_failure="warn")
    assert not res.history.converged


def test_user_K0_and_kchange_criterion(model_factory, dense_factory):
    sys = model_factory(300.0).sys
    K0 = sys.stabilize()
    # the paper's rule stops on the K change; tol = 1e-14 is below this X's rounding floor, and
    # a residual at the floor is as good as double precision makes it: certified to the floor
    res = sys.lqr(lam=1.0, K0=K0, tol=1e-14, kchange_tol=1e-8, maxiter=30)
    h = res.history
    assert h.K0_source == "user" and h.method == "newton-adi" and h.converged
    c = h.certificate
    assert c["tolerance"] == 1e-14 < c["floor"] == c["target"] < 1e-11
    assert 1e-14 < h.certified_residual <= c["floor"]
    assert res.history.steps[-1]["kchange"] < 1e-8
    Kd, _, _ = dense_factory(300.0, 1.0)
    assert np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd) < 1e-6


@pytest.mark.parametrize("method", ["dense", "radi"])
def test_care_and_lowrank_factor(method):
    sys = random_index2(80, 15, unstable=[0.4, 0.2 + 3j], seed=2)
    S, E, K = dl.care(sys, lam=1.0, method=method)
    assert S.Z.shape[0] == sys.n_v and S.rank == S.Z.shape[1]
    v = np.ones(sys.n_v)
    np.testing.assert_allclose(S @ v, S.Z @ (S.Z.T @ v))
    Kx = sys.B.T @ (S @ (sys.M @ np.eye(sys.n_v)[:, :3]))
    np.testing.assert_allclose(Kx, K[:, :3], rtol=1e-8, atol=1e-12)


def test_lowrank_factor_from_blocks_assembles_once(rng):
    blocks = [rng.standard_normal((50, 3)), rng.standard_normal((50, 4))]
    S = LowRankFactor(blocks)
    assert S.rank == 7 and S.shape == (50, 50) and "rank=7" in repr(S)  # known without assembling
    Z = S.Z
    np.testing.assert_array_equal(Z, np.hstack(blocks))
    assert S.Z is Z  # assembled once
    v = rng.standard_normal(50)
    np.testing.assert_allclose(S @ v, Z @ (Z.T @ v))
    with pytest.raises(ValueError, match="Z"):
        LowRankFactor([])


@pytest.mark.parametrize("Re", [100.0, 300.0, 500.0])
def test_radi_matches_dense_and_newton(model_factory, dense_factory, Re):
    sys = model_factory(Re).sys
    res = sys.lqr(lam=1.0, method="radi")
    Kd, _, _ = dense_factory(Re, 1.0)
    err = np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd)
    check = verify(sys, res.K, 1.0, res.S, compare=False)
    print(f"RADI Re={Re:g}: |K-Kd|/|Kd| = {err:.2e}, residual {res.history.final_residual:.2e} "
          f"(dense {check.residual:.2e}), {res.history.steps[0]['adi_steps']} steps")
    assert err <= 1e-7
    assert res.history.final_residual <= 1e-10 and check.residual <= 1e-10
    assert check.stable


def test_radi_rejects_user_K0(model_factory):
    sys = model_factory(300.0).sys
    with pytest.raises(dl.ControlArgument, match="radi"):
        sys.lqr(lam=1.0, method="radi", K0=np.zeros((2, sys.n_v)))


def test_paper_stopping_rules(model_factory, dense_factory):
    """Algorithm 2 as printed: ADI and Newton both stop on the relative change of K."""
    sys = model_factory(100.0).sys
    with pytest.warns(RuntimeWarning, match="did not converge: certified residual"):  # tol 1e-14 is not met
        res = sys.lqr(lam=1.0, method="newton-adi", tol=1e-14, kchange_tol=1e-8, adi_tol=1e-14,
                      adi_kchange_tol=1e-7, maxiter=40, on_failure="warn")
    steps = res.history.steps
    assert steps[-1]["kchange"] < 1e-8
    assert all(s["adi_steps"] < 600 for s in steps)
    Kd, _, _ = dense_factory(100.0, 1.0)
    err = np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd)
    print(f"paper rules: {len(steps)} Newton steps, ADI {[s['adi_steps'] for s in steps]}, "
          f"residual {res.history.final_residual:.1e}, |K-Kd|/|Kd| {err:.1e}")
    assert err < 1e-5


@pytest.mark.slow
@pytest.mark.parametrize("Re", [100.0, 300.0, 500.0])
def test_radi_and_inexact_newton_match_exact_newton_on_level1(Re):
    sys = dl.von_karman(level=1, Re=Re).sys
    Kn = sys.lqr(lam=1.0, method="newton-adi", adi_tol="exact").K
    for kwargs in ({"method": "radi"}, {"method": "newton-adi", "adi_tol": "quadratic"}):
        K = sys.lqr(lam=1.0, **kwargs).K
        err = np.linalg.norm(K - Kn) / np.linalg.norm(Kn)
        print(f"level 1 Re {Re:g} {kwargs}: |K - K_exact| / |K_exact| = {err:.2e}")
        assert err <= 1e-7


def test_radi_checkpoint_resumes_a_stopped_run(model_factory, tmp_path):
    sys = model_factory(500.0).sys
    ck = tmp_path / "radi.npz"
    full = sys.lqr(lam=1.0, method="radi", factor=False)
    assert full.S is None and full.history.converged
    with pytest.warns(RuntimeWarning, match="RADI did not converge"):
        sys.lqr(lam=1.0, method="radi", factor=False, checkpoint=ck, maxiter=40, on_failure="warn")
    # (the warning says "RADI did not converge: certified residual ..., iteration's last residual ...")
    assert ck.exists()
    resumed = sys.lqr(lam=1.0, method="radi", factor=False, checkpoint=ck)
    h = resumed.history
    assert h.K0_source == "checkpoint" and h.converged
    assert h.steps[0]["adi_steps"] == full.history.steps[0]["adi_steps"]
    assert np.linalg.norm(resumed.K - full.K) <= 1e-10 * np.linalg.norm(full.K)
    with pytest.raises(dl.ControlArgument, match="factor=False"):
        sys.lqr(lam=1.0, method="radi", factor=True, checkpoint=tmp_path / "other.npz")
    with pytest.raises(dl.ControlArgument, match="'newton'"):
        sys.lqr(lam=1.0, method="newton-adi", checkpoint=ck)  # a RADI checkpoint is not a Newton one


def test_shift_count_fits_the_factor_cache():
    sys = dl.von_karman(level=0, Re=500.0).sys
    unit = sys.operator.factor("T", 0.0).nbytes  # one real factorisation
    sys.operator.memory_budget = int(6.5 * unit / 0.9)
    res = sys.lqr(lam=1.0, method="radi")
    mem = res.history.shift_memory
    assert mem["num_shifts"] == 6 and len(res.history.shifts) <= 7
    assert res.history.converged
    # cycling the shifts that fit factorises each once: no cyclic eviction (the default may
    # renew its shifts instead, each a factorisation of its own)
    sys.operator.clear()
    before = sys.operator.stats.as_dict()["factorizations"]
    cyclic = sys.lqr(lam=1.0, method="radi", shifts="penzl")
    assert cyclic.history.converged
    assert sys.operator.stats.as_dict()["factorizations"] - before <= len(cyclic.history.shifts) + 10


def test_newton_checkpoint_resumes(model_factory, tmp_path):
    sys = model_factory(300.0).sys
    ck = tmp_path / "newton.npz"
    with pytest.raises(dl.ConvergenceError):
        sys.lqr(lam=1.0, method="newton-adi", maxiter=3, checkpoint=ck)  # "killed" after three Newton steps
    res = sys.lqr(lam=1.0, method="newton-adi", checkpoint=ck)
    full = sys.lqr(lam=1.0, method="newton-adi")
    assert res.history.K0_source == "checkpoint"
    assert len(res.history.steps) == len(full.history.steps)
    assert np.linalg.norm(res.K - full.K) / np.linalg.norm(full.K) < 1e-8
    with pytest.raises(dl.ControlArgument, match="does not fit"):
        sys.lqr(lam=2.0, method="newton-adi", checkpoint=ck)


@pytest.mark.parametrize("method, phase", [("radi", "radi"), ("newton-adi", "newton")])
def test_a_factor_that_outgrows_the_memory_stops_with_a_clear_error(monkeypatch, method, phase):
    import descriptorlqr.equations.iteration as iteration_module

    sys = dl.synthetic.random_index2(300, 40, unstable=[0.3], seed=2)
    monkeypatch.setattr(iteration_module, "FACTOR_MEMORY_SHARE", 1e-9)  # a few bytes: the first block passes it
    with pytest.raises(dl.ConvergenceError, match="factor=False") as exc:
        sys.lqr(lam=1.0, method=method, factor=True, progress=False)
    assert exc.value.history is not None and phase in exc.value.history.profile
    res = sys.lqr(lam=1.0, method=method, factor=False, progress=False)  # without the factor it runs
    assert res.history.converged and res.S is None


def test_radi_by_default_drops_a_factor_that_outgrows_the_memory_and_certifies_by_the_sketch(monkeypatch):
    import descriptorlqr.equations.iteration as iteration_module

    sys = dl.synthetic.random_index2(300, 40, unstable=[0.3], seed=2)
    kept = sys.lqr(lam=1.0, method="radi", progress=False)
    assert kept.S is not None and kept.history.factor_dropped == {}
    monkeypatch.setattr(iteration_module, "AUTO_FACTOR_SHARE", 1e-9)
    # factor=True keeps it up to the guard's larger share, 'auto' gives it up at its own
    assert sys.lqr(lam=1.0, method="radi", factor=True, progress=False).S is not None
    res = sys.lqr(lam=1.0, method="radi", progress=False)  # factor='auto'
    h = res.history
    assert res.S is None and h.converged and h.certificate["method"] == "sketch"
    assert h.factor_dropped["step"] >= 1 and h.factor_dropped["bytes"] > 0
    without = sys.lqr(lam=1.0, method="radi", factor=False, progress=False)
    assert np.linalg.norm(res.K - without.K) <= 1e-12 * np.linalg.norm(without.K)
    assert np.linalg.norm(res.K - kept.K) <= 1e-8 * np.linalg.norm(kept.K)
    assert h.certified_residual <= 1e-10 and res.E.real.max() < 0


def test_the_certificate_frees_the_cached_factorisations_where_its_arrays_do_not_fit(monkeypatch):
    from descriptorlqr.equations import certify

    sys = dl.synthetic.random_index2(300, 40, unstable=[0.3], seed=2)
    res = sys.lqr(lam=1.0, method="radi", progress=False)
    Cp = sys.project_dual(sys.C.T)
    cleared = []
    clear = sys.operator.clear
    monkeypatch.setattr(sys.operator, "clear", lambda: (cleared.append(True), clear())[1])
    roomy = certify.riccati_residual(sys, res.S.Z, Cp)
    assert not cleared
    monkeypatch.setattr(certify, "available_memory", lambda: 1)  # nothing fits
    with pytest.warns(RuntimeWarning, match="factor=False"):
        short = certify.riccati_residual(sys, res.S.Z, Cp)
    assert cleared == [True]
    assert short.residual == pytest.approx(roomy.residual, rel=1e-6) and short.residual <= 1e-10
    assert np.linalg.norm(short.K - roomy.K) <= 1e-12 * np.linalg.norm(roomy.K)


def test_auto_counts_the_certificates_arrays_with_the_factor(monkeypatch):
    from descriptorlqr.equations import iteration
    from descriptorlqr.equations.iteration import CERTIFICATE_WORKSPACE, FactorMemoryGuard, FactorOutgrewMemory

    monkeypatch.setattr(iteration, "available_memory", lambda: 10_000)
    block = np.zeros((10, 2))  # 160 bytes
    plain = FactorMemoryGuard("RADI", keep=True)  # 40 %: 4000 bytes for the factor alone
    auto = FactorMemoryGuard("RADI", keep=True, auto=True)  # 25 %: 2500 bytes for the factor and its certificate
    assert 2500 // (160 * (1 + CERTIFICATE_WORKSPACE)) == 1
    assert plain.add(block, steps=1) == auto.add(block, steps=1) == 160
    with pytest.raises(FactorOutgrewMemory):
        auto.add(block, steps=2)
    assert plain.add(block, steps=2) == 320
