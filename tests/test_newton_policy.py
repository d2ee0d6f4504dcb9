"""The Newton–Kleinman state machine on small synthetic systems: each transition, checked against dense CARE."""

import numpy as np
import pytest

from descriptorlqr.equations import newton
from descriptorlqr.equations.dense import lqr_dense
from descriptorlqr.synthetic import random_index2


@pytest.fixture(scope="module")
def system():
    sys = random_index2(80, 15, unstable=[0.4, 0.2 + 3j], seed=2)
    return sys, lqr_dense(sys, 1.0)[0]


def _kerr(K, Kd):
    return np.linalg.norm(K - Kd) / np.linalg.norm(Kd)


def test_policy_only_gets_more_careful():
    inexact = newton.NewtonPolicy(newton.FORCING["quadratic"], line_search=True)
    assert inexact.after_backtrack() == newton.NewtonPolicy(None, line_search=True)
    assert inexact.after_backtrack().after_backtrack() == newton.CLASSICAL
    assert newton.CLASSICAL.after_backtrack() == newton.CLASSICAL
    # an inexact policy without line search goes straight to classical steps
    assert newton.NewtonPolicy(newton.FORCING["linear"], line_search=False).after_backtrack() == newton.CLASSICAL


def test_inexact_newton_on_an_index2_system_matches_dense(system):
    sys, Kd = system
    res = sys.lqr(lam=1.0, method="newton-adi", adi_tol="quadratic", shifts="penzl")
    steps = res.history.steps
    assert res.history.converged and res.history.certified_residual <= 1e-10
    assert _kerr(res.K, Kd) <= 1e-8
    assert steps[0]["adi_tol"] == pytest.approx(0.1) and steps[-1]["adi_tol"] == pytest.approx(1e-11)
    assert not any(s["fallback"] for s in steps)  # the forcing rule reaching its floor is no fallback


def test_crawling_line_search_steps_stagnate_into_classical_steps(system, monkeypatch):
    """Damped steps of length 0.01 reduce the residual by about 1 % a step: after
    NEWTON_STALL_STEPS of them without halving it, the run returns to the safe iterate and takes
    classical Kleinman steps (full, exact), which converge to the dense K."""
    sys, Kd = system

    def crawl(R, L, dK):
        return 0.01, None, None

    monkeypatch.setattr(newton, "line_search_step", crawl)
    res = sys.lqr(lam=1.0, method="newton-adi", adi_tol="exact", line_search=True, maxiter=30)
    steps = res.history.steps
    lengths = [s["step_length"] for s in steps]
    crawled = newton.NEWTON_STALL_STEPS + 1  # the reference step, then the window without halving
    assert lengths[:crawled] == [0.01] * crawled
    assert all(x == 1.0 for x in lengths[crawled:]) and len(lengths) > crawled
    assert all(s["fallback"] for s in steps[crawled:])
    # the first classical step starts from K0 again: its residual is that of one full step from K0
    assert steps[crawled]["residual"] > steps[crawled - 1]["residual"] * 1e-6
    assert res.history.converged and _kerr(res.K, Kd) <= 1e-8


def test_failed_steps_from_unsafe_iterates_go_back_to_the_safe_one_twice(system, monkeypatch, caplog):
    """The line search is made to return an overshooting ξ = 1.9.  From the safe K0 such a step
    is taken (an exact step from a safe iterate needs no decrease); from the unsafe iterate it
    leads to, steps fail the decrease test: back to K0 with exact line-searched steps, then,
    after the same again, with classical Kleinman steps, which converge to the dense K."""
    sys, Kd = system
    monkeypatch.setattr(newton, "line_search_step", lambda R, L, dK: (1.9, None, None))
    with caplog.at_level("INFO", logger="descriptorlqr"):
        res = sys.lqr(lam=1.0, method="newton-adi", adi_tol="quadratic", maxiter=30)
    returns = [r.message for r in caplog.records if "back to the last safe iterate" in r.message]
    assert len(returns) == 2
    steps = res.history.steps
    taken = [s["step_length"] for s in steps]
    classical = taken.index(1.0)
    assert set(taken[:classical]) == {1.9} and all(x == 1.0 for x in taken[classical:])
    assert all(s["adi_tol"] == pytest.approx(1e-11) for s in steps[classical:])
    assert all(s["fallback"] for s in steps[classical:])
    assert res.history.converged and _kerr(res.K, Kd) <= 1e-8


def test_the_remaining_steps_estimate_needs_a_rate():
    """Two residuals whose logarithms agree give no estimate (it was a division by zero, then an overflow)."""
    from descriptorlqr.equations.iteration import remaining_steps

    r = np.nextafter(1e-3, 0.0)
    assert r < 1e-3 and np.log(r) == np.log(1e-3)
    assert remaining_steps([1e-3, r], 1e-10, 1.0) == ""
    assert "more step" in remaining_steps([1e-2, 1e-3], 1e-10, 1.0)
