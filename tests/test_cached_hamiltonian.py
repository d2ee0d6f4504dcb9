"""RADI's default shifts: Hamiltonian proposals snapped to the factorisations already made."""

import numpy as np
import pytest

from descriptorlqr.equations.dense import lqr_dense
from descriptorlqr.synthetic import oseen_square, random_index2


def _run(sys, shifts):
    res = sys.lqr(lam=1.0, method="radi", shifts=shifts, tol=1e-10, progress=False)
    return res, res.history


@pytest.mark.parametrize("make", [lambda: oseen_square(2), lambda: random_index2(300, 40, unstable=[0.3, 0.2 + 2j],
                                                                                    seed=1)])
def test_cached_hamiltonian_is_the_default_and_agrees_with_penzl(make):
    sys = make()
    res, h = _run(sys, "auto")
    strategy = h.steps[0]["shift_strategy"]
    assert strategy["mode"] == "cached-hamiltonian"
    assert h.converged and h.certified_residual <= 1e-10
    assert strategy["factor_solve_ratio"] > 0 and strategy["snap_radius"] in (np.inf, 0.1)
    K_dense = lqr_dense(sys, 1.0)[0]
    assert np.linalg.norm(res.K - K_dense) / np.linalg.norm(K_dense) < 1e-8
    ref, h_penzl = _run(make(), "penzl")
    assert np.linalg.norm(res.K - ref.K) / np.linalg.norm(ref.K) < 1e-8
    if strategy["snap_radius"] == np.inf:  # no factorisation beyond the Penzl pass
        assert h.profile["radi"]["factorizations"] <= h_penzl.profile["radi"]["factorizations"]


def test_policy_falls_back_to_penzl_and_gives_up_after_two_slow_snapped_passes():
    from descriptorlqr.equations.cached_shifts import MAX_SNAP_FAILURES, CachedHamiltonian

    penzl = np.array([-1.0, -2.0, -3.0])
    policy = CachedHamiltonian(penzl, None)
    for s in penzl:
        policy.solved(s)

    def propose():
        return np.array([-2.1])

    # after the Penzl pass (3 steps, 1 -> 1e-3): snapped
    assert np.array_equal(policy.next_pass(propose, steps=3, residual=1e-3), [-2.0])
    # the snapped step reduced the residual less than a Penzl step did: a Penzl pass
    assert np.array_equal(policy.next_pass(propose, steps=4, residual=5e-4), penzl)
    # that Penzl pass: snapping again
    assert np.array_equal(policy.next_pass(propose, steps=7, residual=5e-7), [-2.0])
    assert np.array_equal(policy.next_pass(propose, steps=8, residual=4e-7), penzl)  # second slow one
    assert policy.failures == MAX_SNAP_FAILURES and policy.info["gave_up_snapping"]
    # from now on Penzl passes only, however fast the last one was
    assert np.array_equal(policy.next_pass(propose, steps=11, residual=1e-12), penzl)
    assert policy.info["penzl_passes"] == 3
