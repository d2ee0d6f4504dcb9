"""Coarse-to-fine feedback transfer (level 0 onto a finer wake-resolving mesh)."""

import numpy as np
import pytest

from descriptorlqr import von_karman
from descriptorlqr.flows.simulate import initial_perturbation, simulate
from descriptorlqr.flows.transfer import _interpolate, transfer_feedback
from descriptorlqr.spectrum import eigs_near


@pytest.fixture(scope="module")
def pair(model_factory):
    # Re = 300 (section 4.5); at Re = 500 the level-0 K did not stabilise this finer mesh
    # (closed-loop max Re +0.078): level 0 is too coarse for transfer at the higher Re
    coarse = model_factory(300.0)
    fine = von_karman(level=0, Re=300.0, h_far=0.4, h_wake=0.11, h_obstacle=0.035)
    return coarse, fine


def test_interpolation_is_exact_for_quadratics(pair):
    coarse, _ = pair
    locs, comps = coarse.fe.velocity.doflocs, coarse.fe.components
    v = np.zeros((coarse.fe.velocity.N, 1))
    v[comps[0], 0] = locs[0, comps[0]] ** 2
    v[comps[1], 0] = locs[0, comps[1]] * locs[1, comps[1]]
    pts = np.array([[1.7, 3.2, 0.4], [0.3, 0.7, 0.9]])
    got = _interpolate(coarse, v, pts)[:, :, 0]
    np.testing.assert_allclose(got, [pts[0] ** 2, pts[0] * pts[1]], rtol=1e-12)


@pytest.mark.slow
def test_coarse_feedback_stabilises_and_warm_starts_fine_level(pair):
    coarse, fine = pair
    Kc = coarse.sys.lqr(lam=2.0, method="radi").K
    Kf0 = transfer_feedback(Kc, coarse, fine)
    E = eigs_near(fine.sys, K=Kf0)
    print(f"fine n_v {fine.sys.n_v} vs coarse {coarse.sys.n_v}; "
          f"closed loop with the coarse K: max Re {E.real.max():.4f}")
    assert E.real.max() < 0
    warm = fine.sys.lqr(lam=2.0, K0=Kf0)
    cold = fine.sys.lqr(lam=2.0, method="newton-adi")
    err = np.linalg.norm(warm.K - cold.K) / np.linalg.norm(cold.K)
    print(f"Newton steps: from the coarse K {len(warm.history.steps)}, from Bernoulli {len(cold.history.steps)}; "
          f"difference of the results {err:.1e}")
    assert err < 1e-8
    assert len(warm.history.steps) <= len(cold.history.steps)
    run = simulate(fine, Kf0, T=40.0, dt=0.01, z0=initial_perturbation(fine, 1e-2), scheme="imex")
    print(f"coarse K in the fine nonlinear simulation: final/peak y {run.decay()['y_final_over_peak']:.2e}")
    assert run.decay()["y_final_over_peak"] < 1e-2


def test_transfer_shape_error(pair):
    coarse, fine = pair
    with pytest.raises(ValueError, match="K_coarse must have shape"):
        transfer_feedback(np.zeros((2, 3)), coarse, fine)
