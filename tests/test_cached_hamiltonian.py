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
