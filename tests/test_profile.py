"""The per-phase profile of a Riccati run adds up to the operator's counters and to its wall time."""

import time

import numpy as np
import pytest

from descriptorlqr.equations.profile import profile_floor
from descriptorlqr.synthetic import random_index2


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
def test_profile_accounts_for_every_solve_and_factorisation(method):
    sys = random_index2(60, 12, unstable=[0.3, 0.1 + 1.5j], seed=3)
    t0 = time.perf_counter()
    hist = sys.lqr(lam=1.0, method=method, progress=False).history
    wall = time.perf_counter() - t0
    iteration = {"radi": "radi", "newton-adi": "newton"}[method]
    assert list(hist.profile) == ["initial_feedback", "shifts", iteration, "certificate", "closed_loop"]
    assert hist.timings == {k: p["seconds"] for k, p in hist.profile.items()}
    total = profile_floor(hist.profile)
    stats = sys.operator.stats
    # every solve and factorisation of the run falls into exactly one phase
    assert total["solve_calls"] == stats.solve_calls
    assert total["solved_columns"] == stats.solves
    assert total["factorizations"] == stats.misses
    assert total["solve_seconds"] == pytest.approx(stats.solve_seconds, rel=1e-9)
    for p in hist.profile.values():
        assert 0.0 <= p["solve_seconds"] + p["factor_seconds"] <= p["seconds"] + 1e-9
        assert p["other_seconds"] == pytest.approx(p["seconds"] - p["solve_seconds"] - p["factor_seconds"])
    assert hist.profile[iteration]["solve_calls"] > 0
    assert total["floor_seconds"] <= total["seconds"] <= wall
    assert np.isfinite(total["other_seconds"])
