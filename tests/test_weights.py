"""Weights: ``Qy`` (output weight), ``Q_factor`` (a state weight's factor), ``lam``, ``R``, and ``lqe``'s noise."""

import control
import numpy as np
import pytest

import descriptorlqr as dl
from descriptorlqr.synthetic import random_index2, random_ode

METHODS = ["dense", "radi", "newton-adi"]


def _spd(n, seed):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((n, n))
    S = X @ X.T + n * np.eye(n)
    return 0.5 * (S + S.T)


@pytest.fixture(scope="module")
def ode():
    return random_ode(24, unstable=[0.4, 0.1 + 2j], inputs=2, outputs=3, seed=5)


def _dense_K(sys, Qhat, R):
    """python-control's K on the projected model, lifted: ``K = K̂ TᵀM``."""
    p = sys.projected()
    Khat, _, _ = control.lqr(p.A, p.B, 0.5 * (Qhat + Qhat.T), R)
    return Khat @ p.T.T @ sys.M


def _err(K, Kref):
    return np.linalg.norm(K - Kref) / np.linalg.norm(Kref)


@pytest.mark.parametrize("method", METHODS)
def test_output_weight_and_input_weight_match_control_lqr(ode, method):
    Q, R = _spd(3, 1), _spd(2, 2)
    p = ode.projected()
    res = ode.lqr(Qy=Q, R=R, method=method)
    assert _err(res.K, _dense_K(ode, p.C.T @ Q @ p.C, R)) < 1e-8
    assert res.history.weights == {"Q": "output", "lam": 1.0, "R": "matrix"} and res.history.converged


@pytest.mark.parametrize("method", METHODS)
def test_state_weight_factor_on_an_index2_system_matches_control_lqr(method):
    sys = random_index2(70, 12, unstable=[0.3, 0.2 + 2j], seed=6)
    F = np.random.default_rng(7).standard_normal((sys.n_v, 2))
    R = np.diag([1.0, 4.0])
    p = sys.projected()
    TF = p.T.T @ F
    res = dl.lqr(sys, Q_factor=F, R=R, method=method)
    assert _err(res.K, _dense_K(sys, TF @ TF.T, R)) < 1e-8
    assert res.history.weights["Q"] == "state factor"


def test_a_number_Q_is_q_times_the_identity_and_a_user_K0_is_used_with_R(ode):
    R = _spd(2, 3)
    a = ode.lqr(2.0, R, method="newton-adi")
    b = ode.lqr(2.0 * np.eye(ode.n_v), R=R, K0=ode.stabilize(), method="newton-adi")
    assert b.history.K0_source == "user"
    assert _err(a.K, b.K) < 1e-8
    assert _err(a.K, _dense_K(ode, 2.0 * np.eye(ode.nstates), R)) < 1e-8


def test_bad_weights_are_named(ode):
    with pytest.raises(dl.ControlArgument, match="Q − N R⁻¹ Nᵀ must be positive semidefinite"):
        ode.lqr(N=np.ones((ode.n_v, ode.ninputs)))
    with pytest.raises(dl.ControlArgument, match="got Q and lam"):
        ode.lqr(np.eye(ode.n_v), lam=2.0)
    with pytest.raises(dl.ControlArgument, match="Q must be positive semidefinite"):
        ode.lqr(-np.eye(ode.n_v))
    with pytest.raises(dl.ControlArgument, match="R must be positive definite"):
        ode.lqr(R=-np.eye(2))
    with pytest.raises(dl.ControlArgument, match="R must be symmetric"):
        ode.lqr(R=np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(dl.ControlDimension, match=r"Q must be a state weight \(24 x 24\)"):
        ode.lqr(np.eye(3))
    with pytest.raises(dl.ControlArgument, match="Q must be a non-negative"):
        ode.lqr(-1.0)


def test_noise_covariances_of_lqe_match_control_lqe(ode):
    rng = np.random.default_rng(8)
    Bw = rng.standard_normal((ode.n_v, 2))
    QN, RN = _spd(2, 9), _spd(3, 10)
    L, P, E = ode.lqe(QN, RN, Bw=Bw)
    # M = I and G empty: the projected model is the ODE in an orthonormal basis T
    p = ode.projected()
    W = p.T.T @ Bw @ QN @ Bw.T @ p.T  # the noise covariance of the projected model
    Lhat, _, _ = control.lqe(p.A, np.eye(ode.nstates), p.C, 0.5 * (W + W.T), RN)
    assert _err(L, p.T @ Lhat) < 1e-8
    assert E.real.max() < 0
    with pytest.raises(dl.ControlArgument, match="either as qw or as QN"):
        ode.lqe(QN, Bw=Bw, qw=2.0)
