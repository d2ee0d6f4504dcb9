"""Inexact Newton–Kleinman with line search: factored residual algebra and agreement with exact Newton."""

import numpy as np
import pytest

import descriptorlqr as dl
from descriptorlqr.equations import newton
from descriptorlqr.equations.line_search import SymmetricFactor, line_search
from descriptorlqr.synthetic import random_index2


def _factor(sys, rng, r, signs=None):
    U = sys.project_dual(rng.standard_normal((sys.n_v, r)))
    d = rng.choice([-1.0, 1.0], size=r) * rng.uniform(0.5, 2.0, r) if signs is None else signs
    return SymmetricFactor(U, d, sys.operator.solve_plain_mass(U))


def _dense(sys, f):
    T = sys.nullspace_basis()
    UT = T.T @ f.U  # residual-type (dual) matrices are measured as Tᵀ U D Uᵀ T
    return UT @ (f.d[:, None] * UT.T)


def test_symmetric_factor_norms_and_compression_match_dense(rng):
    sys = random_index2(60, 12, seed=3)
    f = _factor(sys, rng, 6)
    twice = SymmetricFactor.combine([(1.0, f), (0.5, f)])  # rank 12, represents 1.5 f
    X = _dense(sys, f)
    assert f.norm() == pytest.approx(np.abs(np.linalg.eigvalsh(X)).max(), rel=1e-10)
    assert f.norm("fro") == pytest.approx(np.linalg.norm(X), rel=1e-10)
    c = twice.compressed()
    assert c.rank == 6
    assert np.linalg.norm(_dense(sys, c) - 1.5 * X) <= 1e-10 * np.linalg.norm(X)


def test_line_search_polynomial_is_the_residual_along_the_step(rng):
    sys = random_index2(60, 12, seed=3)
    R, L = _factor(sys, rng, 5), _factor(sys, rng, 4)
    D = _factor(sys, rng, 2, signs=np.ones(2))
    xi, fro, poly = line_search(R, L, D)
    Rd, Ld, Dd = (_dense(sys, f) for f in (R, L, D))
    grid = np.linspace(0.0, 2.0, 201)
    direct = [np.linalg.norm((1 - x) * Rd + x * Ld - x**2 * Dd) for x in grid]
    assert np.allclose(np.sqrt(np.maximum(np.polyval(poly, grid), 0)), direct, rtol=1e-9)
    assert 0 < xi <= 2
    assert fro <= min(direct) * (1 + 1e-9)
    assert fro == pytest.approx(np.linalg.norm((1 - xi) * Rd + xi * Ld - xi**2 * Dd), rel=1e-9)


@pytest.mark.parametrize("Re", [300.0, 500.0])
@pytest.mark.parametrize("forcing", [pytest.param("linear", marks=pytest.mark.slow),
                                     pytest.param("superlinear", marks=pytest.mark.slow), "quadratic"])
def test_inexact_newton_matches_exact_and_dense(model_factory, dense_factory, Re, forcing):
    """The default forcing in the fast suite; the other two with ``make test-slow``."""
    sys = model_factory(Re).sys
    exact = sys.lqr(lam=1.0, method="newton-adi", adi_tol="exact")
    res = sys.lqr(lam=1.0, method="newton-adi", adi_tol=forcing)
    Kd = dense_factory(Re, 1.0)[0]
    err_exact = np.linalg.norm(res.K - exact.K) / np.linalg.norm(exact.K)
    err_dense = np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd)
    h = res.history
    adi_inexact = sum(s["adi_steps"] for s in h.steps)
    adi_exact = sum(s["adi_steps"] for s in exact.history.steps)
    print(f"Re {Re:g} {forcing}: vs exact {err_exact:.1e}, vs dense {err_dense:.1e}, ADI steps {adi_inexact} "
          f"(exact {adi_exact}), step lengths {[round(s['step_length'], 3) for s in h.steps]}")
    assert err_exact <= 1e-7 and err_dense <= 1e-7
    assert h.final_residual <= 1e-10
    assert adi_inexact < adi_exact
    assert all(0 < s["step_length"] <= 2 for s in h.steps)


@pytest.mark.parametrize("eta", [0.5])
def test_unstabilising_inexact_steps_fall_back_to_exact_steps(model_factory, dense_factory, monkeypatch, eta):
    sys = model_factory(300.0).sys
    # very loose forcing: the first inexact step from the Bernoulli K0 does not stabilise (measured)
    monkeypatch.setitem(newton.FORCING, "linear", lambda m, res: eta)
    # a constant forcing converges linearly only
    res = sys.lqr(lam=1.0, method="newton-adi", adi_tol="linear", maxiter=100)
    steps = res.history.steps
    print([(round(s["residual"], 4), s["adi_steps"], s["fallback"]) for s in steps])
    assert any(s["fallback"] for s in steps)
    assert res.history.final_residual <= 1e-10
    Kd = dense_factory(300.0, 1.0)[0]
    assert np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd) <= 1e-7


def test_bad_adi_tol_is_named(model_factory):
    sys = model_factory(300.0).sys
    with pytest.raises(dl.ControlArgument, match="adi_tol"):
        sys.lqr(lam=1.0, method="newton-adi", adi_tol="fast")
    with pytest.raises(dl.ControlArgument, match="adi_tol"):
        sys.lqr(lam=1.0, method="newton-adi", adi_tol=2.0)


def test_user_K0_first_step_is_exact_then_inexact(model_factory, dense_factory):
    """A user K0 has no known residual: its first step is an exact full Kleinman step (an
    inexact one at forcing 0.1 would discard a good K0, e.g. a coarse-level feedback)."""
    sys = model_factory(500.0).sys
    tol = 1e-10
    res = sys.lqr(lam=1.0, K0=sys.stabilize(), tol=tol, adi_tol="quadratic")  # K0 passed as a user K0
    steps = res.history.steps
    assert res.history.K0_source == "user" and res.history.converged
    assert steps[0]["adi_tol"] == pytest.approx(tol / 10) and steps[0]["step_length"] == 1.0
    assert any(s["adi_tol"] > tol / 10 for s in steps[1:])  # the forcing rule takes over
    Kd, _, _ = dense_factory(500.0, 1.0)
    assert np.linalg.norm(res.K - Kd) / np.linalg.norm(Kd) <= 1e-7
