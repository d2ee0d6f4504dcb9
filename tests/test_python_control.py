"""python-control's habits: its weights, call forms, objects, method names and exception classes give its answers."""

from __future__ import annotations

import subprocess
import sys

import control
import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp

import descriptorlqr as dl
from descriptorlqr import synthetic


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(b))


@pytest.fixture(scope="module")
def plant():
    """An unstable 6-state StateSpace with two inputs and two outputs."""
    rng = np.random.default_rng(37)
    A = rng.standard_normal((6, 6)) + 0.3 * np.eye(6)
    return control.ss(A, rng.standard_normal((6, 2)), rng.standard_normal((2, 6)), np.zeros((2, 2)))


@pytest.fixture(scope="module")
def index2():
    return synthetic.random_index2(60, 10, unstable=[0.3, 0.2 + 2j], seed=37)


def _dense_reference(sys, Q, R, N=None):
    """``K = R⁻¹(B̂ᵀX̂ + N̂ᵀ) TᵀM`` of SciPy's CARE on the projected model with ``Q̂ = TᵀQT``, ``N̂ = TᵀN``."""
    p = sys.projected()
    Qh = p.T.T @ (Q @ p.T)
    Nh = None if N is None else p.T.T @ N
    X = sla.solve_continuous_are(p.A, p.B, 0.5 * (Qh + Qh.T), R, s=Nh)
    Kh = np.linalg.solve(R, p.B.T @ X + (0 if Nh is None else Nh.T))
    return Kh @ (sys.M @ p.T).T


# -- the call forms ---------------------------------------------------------------------------
def test_lqr_call_forms_give_python_controls_answer(plant):
    Q, R, N = np.diag([1.0, 0.0, 2.0, 0.0, 1.0, 3.0]), np.diag([1.0, 2.0]), 0.1 * np.ones((6, 2))
    for args in ((plant, Q, R), (plant.A, plant.B, Q, R), (plant, Q + np.eye(6), R, N),
                 (plant.A, plant.B, Q + np.eye(6), R, N)):
        K, X, E = dl.lqr(*args)
        Kc, Xc, Ec = control.lqr(*args)
        assert _rel(K, Kc) < 1e-8 and _rel(X, Xc) < 1e-8
        assert isinstance(X, np.ndarray) and X.shape == (6, 6)
        assert np.abs(np.sort_complex(E) - np.sort_complex(np.asarray(Ec, dtype=complex))).max() < 1e-5


@pytest.mark.parametrize("method", ["slycot", "scipy", None, "radi", "newton-adi"])
def test_python_controls_method_names_run_the_dense_method(plant, method):
    Q, R = np.eye(6), np.eye(2)
    res = dl.lqr(plant, Q, R, method=method)
    assert res.history.method == ("dense" if method in ("slycot", "scipy", None) else method)
    assert _rel(res.K, control.lqr(plant, Q, R)[0]) < 1e-8


def test_care_forms_with_cross_term_and_mass_matrix(plant):
    A, B = plant.A, plant.B
    rng = np.random.default_rng(1)
    W = rng.standard_normal((6, 6))
    E = W @ W.T + 6 * np.eye(6)
    Q, R, S = np.eye(6), np.diag([1.0, 3.0]), 0.05 * rng.standard_normal((6, 2))
    for args in ((A, B, Q), (A, B, Q, R), (A, B, Q, R, S, E)):
        X, L, G = dl.care(*args)
        Xc, Lc, Gc = control.care(*args)
        assert _rel(X, Xc) < 1e-8 and _rel(G, Gc) < 1e-8
    S_factor, eigenvalues, K = dl.care(dl.DescriptorSystem.from_arrays(A, B, plant.C), Q)  # the system form
    assert _rel(S_factor.Z @ S_factor.Z.T, control.care(A, B, Q)[0]) < 1e-8
    with pytest.raises(dl.ControlArgument, match="E must be symmetric positive definite"):
        dl.care(A, B, Q, R, S, np.triu(E))
    with pytest.raises(dl.ControlDimension, match=r"E must have the shape of A \(6 x 6\)"):
        dl.care(A, B, Q, R, S, np.eye(5))
    with pytest.raises(dl.ControlArgument, match="stabilizing must be True"):
        dl.care(A, B, Q, stabilizing=False)


def test_lqe_call_forms_give_python_controls_answer(plant):
    QN, RN = np.diag([1.0, 0.5]), np.diag([0.1, 0.2])
    L, P, E = dl.lqe(plant, QN, RN)
    Lc, Pc, Ec = control.lqe(plant, QN, RN)
    assert _rel(L, Lc) < 1e-8 and _rel(P, Pc) < 1e-8
    G = np.random.default_rng(2).standard_normal((6, 3))
    L, P, E = dl.lqe(plant.A, G, plant.C, np.eye(3), RN)
    Lc, Pc, _ = control.lqe(plant.A, G, plant.C, np.eye(3), RN)
    assert _rel(L, Lc) < 1e-8 and _rel(P, Pc) < 1e-8
    with pytest.raises(dl.ControlDimension, match="RN must be a 2 x 2 matrix"):  # lqe's name, not the dual's R
        dl.lqe(plant, QN, np.eye(3))
    singular = np.diag([1.0, 0.0])  # a singular noise covariance, as python-control takes it
    assert _rel(dl.lqe(plant, singular, RN)[0], control.lqe(plant, singular, RN)[0]) < 1e-8


def test_the_system_form_keeps_the_factor(index2):
    res = dl.lqr(index2, np.eye(index2.n_v), 1.0)
    assert res.S is not None and hasattr(res.S, "Z")


# -- the weights ------------------------------------------------------------------------------
@pytest.mark.parametrize("method", ["dense", "radi", "newton-adi"])
def test_a_singular_sparse_state_weight_on_an_index2_system(index2, method):
    n = index2.n_v
    rng = np.random.default_rng(3)
    rows = rng.choice(n, 5, replace=False)
    F = sp.csr_matrix((rng.standard_normal(5), (rows, np.arange(5))), shape=(n, 5))
    Q = (F @ F.T).tocsr()  # rank 5, sparse
    R = np.diag([1.0, 2.0])
    res = dl.lqr(index2, Q, R, method=method)
    assert res.history.weights["Q"] == "state"
    assert _rel(res.K, _dense_reference(index2, Q.toarray(), R)) < 1e-8


@pytest.mark.parametrize("method", ["dense", "radi", "newton-adi"])
def test_the_cross_term_as_a_low_rank_feedback_in_the_operator(index2, method):
    n = index2.n_v
    F = np.random.default_rng(4).standard_normal((n, 3))
    Q, R = F @ F.T, np.diag([1.0, 2.0])
    N = F @ np.random.default_rng(5).standard_normal((3, 2)) * 0.3  # Q − N R⁻¹ Nᵀ ⪰ 0: N in the range of F
    res = dl.lqr(index2, Q, R, N, method=method)
    assert res.history.weights["N"] == "matrix" and res.history.converged
    assert _rel(res.K, _dense_reference(index2, Q, R, N)) < 1e-8
    assert res.E.real.max() < 0
    gradients = np.linalg.solve(index2.M.toarray(), index2.G.toarray())
    assert np.abs(res.K @ gradients).max() < 1e-10 * np.abs(res.K).max()  # K reacts to no gradient force
    with pytest.raises(dl.ControlArgument, match=r"Q − N R⁻¹ Nᵀ must be positive semidefinite"):
        dl.lqr(index2, Q, R, 10 * N, method=method)


def test_auto_solves_a_high_rank_weight_densely_and_a_low_rank_one_by_radi():
    sys = synthetic.random_ode(300, unstable=[0.2], seed=6)
    assert dl.lqr(sys, np.eye(300)).history.method == "dense"
    low = sp.diags(np.r_[np.ones(3), np.zeros(297)]).tocsr()
    res = dl.lqr(sys, low)
    assert res.history.method == "radi"
    assert _rel(res.K, dl.lqr(sys, low, method="dense").K) < 1e-8


def test_a_full_rank_number_Q_on_a_large_system_is_refused_with_the_reason():
    from descriptorlqr.equations.weights import DENSE_FACTOR_MAX

    sys = synthetic.far_diagonal_ode(DENSE_FACTOR_MAX + 1)
    with pytest.raises(dl.ControlArgument, match="full rank .* need a low-rank weight"):
        dl.lqr(sys, 1.0)


# -- integral action --------------------------------------------------------------------------
def test_integral_action_matches_control_lqr(plant):
    C_i = plant.C[:1]
    Q, R = np.eye(7), np.eye(2)
    K, X, E = dl.lqr(plant, Q, R, integral_action=C_i)
    Kc, Xc, _ = control.lqr(plant, Q, R, integral_action=C_i)
    assert K.shape == (2, 7) and _rel(K, Kc) < 1e-8 and _rel(X, Xc) < 1e-8


@pytest.mark.parametrize("method", ["dense", "radi"])
def test_integral_action_on_an_index2_system(index2, method):
    C_i = index2.C[:1]
    n = index2.n_v
    Q = sla.block_diag(index2.C.T @ index2.C, np.eye(1))
    res = dl.lqr(index2, Q, np.eye(2), integral_action=C_i, method=method)
    # the reference: the projected model with the integrator, in the coordinates (x̂, ξ)
    p = index2.projected()
    k = p.A.shape[0]
    A = np.block([[p.A, np.zeros((k, 1))], [C_i @ p.T, np.zeros((1, 1))]])
    B = np.vstack([p.B, np.zeros((1, 2))])
    T = sla.block_diag(p.T, np.eye(1))
    X = sla.solve_continuous_are(A, B, T.T @ Q @ T, np.eye(2))
    Kh = B.T @ X
    K_ref = np.hstack([Kh[:, :k] @ (index2.M @ p.T).T, Kh[:, k:]])
    assert res.K.shape == (2, n + 1) and _rel(res.K, K_ref) < 1e-8


# -- objects and refusals ---------------------------------------------------------------------
@pytest.mark.parametrize("call", [
    lambda ss: dl.lyap(ss, np.ones((4, 1)), K=dl.stabilize(ss)),
    lambda ss: dl.bernoulli(ss),
    lambda ss: dl.stabilize(ss),
    lambda ss: dl.finite_eigs(ss, k=2),
    lambda ss: dl.lqr_dense(ss),
    lambda ss: dl.lqg(ss, lam=1.0),
    lambda ss: dl.LQGCompensator(ss, dl.lqr(ss, np.eye(4), 1.0).K, dl.lqe(ss, 1.0, 1.0).K),
    lambda ss: dl.save_npz(ss, "ss.npz"),
], ids=["lyap", "bernoulli", "stabilize", "finite_eigs", "lqr_dense", "lqg", "LQGCompensator", "save_npz"])
def test_a_statespace_is_taken_wherever_a_system_is(call, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    ss = control.ss(np.diag([-1.0, -2.0, 0.5, -3.0]), np.ones((4, 1)), np.ones((1, 4)), 0.0)
    call(ss)


def test_systems_python_control_cannot_hand_over_are_refused_by_name(plant):
    discrete = control.ss(0.5 * np.eye(2), np.ones((2, 1)), np.ones((1, 2)), 0.0, dt=0.1)
    with pytest.raises(dl.ControlArgument, match=r"discrete-time system \(dt = 0.1\).*dlqr"):
        dl.lqr(discrete, np.eye(2), 1.0)
    with pytest.raises(dl.ControlArgument, match="state-space form, got a TransferFunction.*control.ss"):
        dl.lqr(control.tf([1.0], [1.0, 1.0]), 1.0, 1.0)
    with pytest.raises(dl.ControlArgument, match="got NoneType"):
        dl.lqr(None)
    with pytest.raises(dl.ControlArgument, match="holds one as .sys"):
        dl.lyap(type("Model", (), {"sys": dl.DescriptorSystem.from_statespace(plant)})(), np.ones((6, 1)))
    with pytest.raises(dl.ControlArgument, match="multiple values for argument 'Q'"):
        dl.lqr(plant, np.eye(6), Q=np.eye(6))
    with pytest.raises(dl.ControlArgument, match="at most 3 weight"):
        dl.lqr(plant, np.eye(6), np.eye(2), None, 1.0)


def test_python_controls_exception_classes_catch_descriptorlqrs():
    for order in ("import descriptorlqr, control", "import control, descriptorlqr"):
        script = f"""{order}
import descriptorlqr as dl, control, numpy as np
assert control.exception.ControlArgument is control.ControlArgument
try:
    dl.lqr(control.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]]), np.eye(2), 1.0)
except control.ControlDimension:
    pass
try:
    dl.lqr(None)
except control.ControlArgument:
    pass
try:
    control.lqr(control.tf([1.0], [1.0, 1.0]), 1, 1)
except control.ControlArgument:  # python-control's own errors are as before
    pass
"""
        subprocess.run([sys.executable, "-c", script], check=True)
