"""Every method on the systems a control engineer brings (descriptorlqr.hard_systems), against dense references.

Each member is solved to its reference ``K`` within 1e-8, or raises an error that says why the
problem is hard; the closed loop is stable; the conditioning estimate is small on the
well-conditioned members and large (with a warning) on the one whose Hamiltonian has
eigenvalues next to the imaginary axis.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import scipy.linalg as sla

import descriptorlqr as dl
from descriptorlqr.hard_systems import hard_family, ode
from descriptorlqr.operators import real_pole
from descriptorlqr.spectrum import axis_band

FAMILY = hard_family()
METHODS = ("dense", "radi", "newton-adi")
#: Newton–ADI on these takes 10–25 s (ADI factors of thousands of columns on 30 states).
SLOW = {("zero-eigenvalue-x19", "newton-adi")}
#: (system, method) → (the reason in the error at the default tol, a tolerance that is certified).
HARD = {("nilpotent-chain", "newton-adi"): ("solves lost accuracy", 1e-8)}
#: Hamiltonian eigenvalues 1e-13 from the axis: the dense path warns; the iterations raise saying so.
ILL_CONDITIONED = "hamiltonian-near-axis"


@pytest.fixture(scope="module")
def references():
    return {name: case.reference() for name, case in FAMILY.items()}


def _cases() -> list:
    return [pytest.param(name, method, marks=[pytest.mark.slow] if (name, method) in SLOW else [],
                         id=f"{name}-{method}") for name in FAMILY for method in METHODS]


def _solve(case, method, **kw):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = dl.lqr(case.sys, Qy=case.Qy, R=case.R, method=method, **kw)
    ill = [w for w in caught if "ill-conditioned" in str(w.message)]
    return res, ill


@pytest.mark.parametrize("name, method", _cases())
def test_every_method_on_every_hard_system(references, name, method):
    case, Kd = FAMILY[name], references[name]
    tol = 1e-10
    if (name, method) in HARD:
        reason, tol = HARD[name, method]
        with pytest.raises(dl.ConvergenceError, match=reason):
            dl.lqr(case.sys, Qy=case.Qy, R=case.R, method=method)
    if name == ILL_CONDITIONED and method != "dense":
        with pytest.raises(dl.ConvergenceError, match="ill-conditioned.*imaginary axis"):
            dl.lqr(case.sys, Qy=case.Qy, R=case.R, method=method)
        return
    res, ill = _solve(case, method, tol=tol)
    h = res.history
    err = np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd)
    print(f"{name:24s} {method:10s} |K-Kd|/|Kd| {err:.1e} certified {h.certified_residual:.1e} "
          f"(target {h.certificate['target']:.0e}) X error estimate {h.conditioning['x_error']:.0e}")
    assert h.converged and h.certified_residual <= h.certificate["target"]
    assert err <= 1e-8
    assert np.all(res.E.real < 0) and res.E.size == case.sys.nstates
    if name == ILL_CONDITIONED:
        assert ill and h.conditioning["x_error"] > 1e-3 and h.conditioning["gap"] < 1e-12
    else:
        assert not ill and h.conditioning["x_error"] < 1e-6


@pytest.mark.parametrize("name", list(FAMILY))
def test_stabilize_moves_every_eigenvalue_off_the_axis(name):
    sys = FAMILY[name].sys
    p = sys.projected()
    lam = np.linalg.eigvals(p.A)
    if name == ILL_CONDITIONED:  # its mode at -1e-13 ± 3i cannot be reached and needs no moving
        pytest.skip("an unreachable stable mode next to the axis stays")
    K0 = dl.stabilize(sys)
    closed = np.linalg.eigvals(p.A - p.B @ (K0 @ p.T))
    print(f"{name:24s} open loop max Re {lam.real.max():+.1e} -> with K0 {closed.real.max():+.2e}")
    assert closed.real.max() < -axis_band(lam)  # off the axis, not on it within rounding


@pytest.mark.parametrize("name", list(FAMILY))
def test_unstable_eigenpairs_are_complete_or_refused(name):
    sys = FAMILY[name].sys
    lam = np.linalg.eigvals(sys.projected().A)
    expected = lam[lam.real >= -axis_band(lam)]
    if name in ("double-integrator", "nilpotent-chain"):
        with pytest.raises(dl.ConvergenceError, match="defective"):
            dl.unstable_eigenpairs(sys)
        return
    found, H, W = dl.unstable_eigenpairs(sys)
    assert found.size == expected.size
    assert np.allclose(np.sort_complex(found), np.sort_complex(expected), atol=1e-8 * max(1.0, np.abs(lam).max()))


@pytest.mark.parametrize("name", [n for n, c in FAMILY.items() if c.stable])
def test_lyap_on_tiny_stable_systems(name):
    sys = FAMILY[name].sys
    S = dl.lyap(sys, sys.C.T)
    A = sys.A.toarray()
    X = sla.solve_continuous_lyapunov(A.T, -sys.C.T @ sys.C)
    assert np.linalg.norm(S.Z @ S.Z.T - X) <= 1e-10 * np.linalg.norm(X)


@pytest.mark.parametrize("name, q", [("double-integrator", -1e-3), ("nilpotent-chain", -0.1),
                                     ("periodic-laplacian", None), ("two-state", 0.0)])
def test_real_pole_avoids_a_singular_A(name, q):
    op = FAMILY[name].sys.operator
    got = real_pole(op)
    if q is None:  # the Laplacian's zero eigenvalue is not exactly singular in floating point: moved anyway
        assert got < 0
    else:
        assert got == q


def test_routine_small_systems_are_certified_to_their_rounding_floor():
    """Random 4–8-state systems with ``Q = I``: ``tol = 1e-10`` is below the floor of some; they are not refused."""
    below = 0
    for seed in range(12):
        rng = np.random.default_rng(seed)
        n, m = int(rng.integers(4, 9)), int(rng.integers(1, 4))
        A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
        sys = ode(A, B, np.eye(n))
        X = sla.solve_continuous_are(A, B, np.eye(n), np.eye(m))
        res = dl.lqr(sys, np.eye(n), np.eye(m), method="dense")
        c = res.history.certificate
        assert res.history.converged and res.history.certified_residual <= c["target"] == max(1e-10, c["floor"])
        assert np.linalg.norm(res.K - B.T @ X) <= 1e-10 * np.linalg.norm(B.T @ X)
        below += c["floor"] > 1e-10
    assert below >= 2  # seeds 0 and 2: floors 9e-9 and 7e-9, certified residuals 1e-9


def test_a_wrong_answer_is_still_refused():
    from descriptorlqr.equations.certify import riccati_residual

    case = FAMILY["random-6"]
    res = dl.lqr(case.sys, Qy=case.Qy, R=case.R, method="dense")
    cert = riccati_residual(case.sys, res.S.Z * (1 + 1e-7), case.sys.project_dual(case.sys.C.T))
    assert cert.residual > 100 * max(cert.floor, 1e-10)  # finish_lqr would raise
    with pytest.raises(dl.ConvergenceError, match="did not converge"):
        dl.lqr(case.sys, Qy=case.Qy, R=case.R, method="radi", maxiter=3)


def test_newton_returns_the_factor_its_residual_describes():
    """x' = −2x + u: the line search's first step is exact (ξ = 0.944), the ADI solution ξ = 1 is not."""
    sys = ode([[-2.0]], [[1.0]], [[1.0]])
    res = dl.lqr(sys, method="newton-adi")
    h = res.history
    assert h.converged and h.steps[0]["step_length"] < 0.95 and len(h.steps) == 2
    assert abs(res.K[0, 0] - (np.sqrt(5) - 2)) < 1e-11 and h.certified_residual < 1e-10


@pytest.mark.parametrize("M", [[[2.0, 1.0], [1.0, 2.0]], [[1.0, 0.5], [0.5, 1.0]]])
def test_newton_on_non_diagonal_mass_matrices(M):
    import scipy.sparse as sp

    failures = []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        sys = ode(rng.standard_normal((2, 2)), rng.standard_normal((2, 1)), rng.standard_normal((1, 2)),
                  M=sp.csr_matrix(M))
        K = dl.lqr(sys, method="newton-adi").K
        Kd = dl.lqr(sys, method="dense").K
        if np.linalg.norm(K - Kd) > 1e-8 * np.linalg.norm(Kd):
            failures.append(seed)
    assert not failures


def test_a_search_without_hints_says_it_may_be_incomplete():
    from descriptorlqr.synthetic import far_diagonal_ode

    sys = far_diagonal_ode(1200)  # searched: more than DENSE_EIG_MAX_STATES states, no search shifts
    with pytest.warns(RuntimeWarning, match="can be missed. Pass search_shifts"):
        lam, _, _ = dl.unstable_eigenpairs(sys)
    assert np.allclose(lam, [30.0])  # the detector found this one
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        dl.unstable_eigenpairs(sys, search_shifts=[30.0])


@pytest.mark.parametrize("name", ["double-integrator", "periodic-laplacian", "imaginary-axis"])
def test_lyap_refuses_a_marginal_operator_and_solves_its_stabilised_one(name):
    sys = FAMILY[name].sys
    with pytest.raises(dl.StabilityError, match="needs a stable A - BK.*imaginary axis"):
        dl.lyap(sys, sys.C.T)
    K0 = dl.stabilize(sys)
    S = dl.lyap(sys, sys.C.T, K=K0)
    p = sys.projected()
    F = (p.A - p.B @ (K0 @ p.T)).T
    X = sla.solve_continuous_lyapunov(F, -(p.C.T @ p.C))
    Z = p.T.T @ (sys.M @ S.Z)
    assert np.linalg.norm(Z @ Z.T - X) <= 1e-9 * np.linalg.norm(X)


def test_the_closed_loop_check_confirms_what_it_reports():
    """A true unstable eigenvalue is confirmed by inverse iteration; the rightmost part's pseudo-eigenvalues are not."""
    from descriptorlqr.spectrum import closed_loop_spectrum
    from descriptorlqr.synthetic import far_diagonal_ode

    sys = far_diagonal_ode(1200)
    spec = closed_loop_spectrum(sys, np.zeros((sys.ninputs, sys.n_v)))  # the open loop: +30 stays
    assert spec.method == "search" and np.allclose(spec.unstable, [30.0])
