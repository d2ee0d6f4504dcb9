"""Observer gain by the dual GARE, against dense control.lqe; separation principle."""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from descriptorlqr import ControlArgument
from descriptorlqr.equations.filter import lqe


@pytest.mark.parametrize("Re", [pytest.param(100.0, marks=pytest.mark.slow), 300.0])
def test_lqe_matches_dense(model_factory, Re):
    import control

    sys = model_factory(Re).sys
    L, P, E = res = lqe(sys, qw=1.0, rv=0.1, method="radi")
    ss = sys.to_statespace()
    T = ss.basis
    with threadpool_limits(1):
        Ld, _, _ = control.lqe(np.array(ss.A), np.array(ss.B), np.array(ss.C), np.eye(2), 0.1 * np.eye(7))
    err = np.linalg.norm(T.T @ L - Ld) / np.linalg.norm(Ld)
    print(f"Re {Re:g}: |Tᵀ L - L_dense| / |L_dense| = {err:.2e}, K0 of the dual: {res.history.K0_source}")
    assert err <= 1e-6
    assert np.all(E.real < 0)
    # L is a projected force
    assert np.linalg.norm(sys.project_dual(L) - L) <= 1e-10 * np.linalg.norm(L)


def test_separation_principle(model_factory):
    sys = model_factory(300.0).sys
    K = sys.lqr(lam=2.0, method="radi").K
    L = lqe(sys, rv=0.1, method="radi").K
    ss = sys.to_statespace()
    T = ss.basis
    A, B, C = np.array(ss.A), np.array(ss.B), np.array(ss.C)
    Kh, Lh = K @ T, T.T @ L
    closed = np.block([[A, -B @ Kh], [Lh @ C, A - B @ Kh - Lh @ C]])
    with threadpool_limits(1):
        ev = np.linalg.eigvals(closed)
        expected = np.concatenate([np.linalg.eigvals(A - B @ Kh), np.linalg.eigvals(A - Lh @ C)])
    assert np.all(ev.real < 0)
    # every closed-loop eigenvalue is one of spec(A − BK) ∪ spec(A − LC)
    dist = np.array([np.min(np.abs(expected - z)) for z in ev])
    print(f"max distance to spec(A-BK) ∪ spec(A-LC): {dist.max():.1e}; max Re {ev.real.max():.3f}")
    assert dist.max() < 1e-6 * np.abs(ev).max()


def test_lqe_bad_noise_weights(model_factory):
    sys = model_factory(100.0).sys
    with pytest.raises(ControlArgument, match="rv must be a positive"):
        lqe(sys, rv=0.0)
