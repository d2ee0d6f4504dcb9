"""LTI verbs of DescriptorSystem (poles, responses, feedback) against python-control on the projected model."""

import control
import numpy as np
import pytest
import scipy.linalg as sla

from descriptorlqr import spectrum
from descriptorlqr.errors import ControlArgument, ControlDimension, SolverError
from descriptorlqr.hard_systems import double_integrator
from descriptorlqr.io import save_mtx, save_npz
from descriptorlqr.synthetic import random_index2, random_ode

UNSTABLE = [0.3, 0.2 + 1.5j]


def _systems():
    """An index-2 system (M ≠ I) and an ODE with SPD M ≠ I, both with a real and a complex unstable pole."""
    return {"index2": random_index2(40, 8, UNSTABLE, seed=0), "ode": random_ode(30, UNSTABLE, mass="spd", seed=1)}


@pytest.fixture(params=["index2", "ode"])
def system(request):
    return _systems()[request.param]


def _sorted(lam):
    return lam[np.lexsort((-lam.imag, -lam.real))]


def _gain(sys, seed=3, scale=0.3):
    """A fixed random gain (n_r, n_v) that leaves the closed loop unstable (K0 must still be found)."""
    return scale * np.random.default_rng(seed).standard_normal((sys.ninputs, sys.n_v))


# -- poles ---------------------------------------------------------------------------------------
def test_poles_are_all_eigenvalues_pairs_whole_real_ones_real(system):
    p = system.projected()
    ref = _sorted(sla.eigvals(p.A))
    lam = system.poles()
    assert lam.size == system.nstates
    assert np.abs(lam - ref).max() < 1e-9 * np.abs(ref).max()
    assert np.all(np.diff(lam.real) <= 0)
    real = lam[np.abs(ref.imag) < 1e-12]
    assert real.size > 0 and np.all(real.imag == 0)
    top = system.poles(k=2)  # the pair 0.2 ± 1.5i sits at places 2 and 3: both come
    np.testing.assert_allclose(top, [0.3, 0.2 + 1.5j, 0.2 - 1.5j], atol=1e-10)
    assert top[0].imag == 0


def test_searched_poles_agree_with_the_dense_ones(system, monkeypatch):
    ref = system.poles(k=5)
    monkeypatch.setattr(spectrum, "DENSE_EIG_MAX_STATES", 5)  # the same system, searched
    lam = system.poles(k=5)
    print(f"searched vs dense poles: {np.abs(lam - ref).max():.1e}")
    assert lam.size == ref.size and np.abs(lam - ref).max() < 1e-8
    assert all(z.imag == 0 for z, w in zip(lam, ref, strict=True) if w.imag == 0)


def test_eigs_gives_whole_pairs_and_exactly_real_eigenvalues():
    sys = random_index2(40, 8, UNSTABLE, seed=1)
    lam = sys.eigs(k=4)  # ARPACK's 4th and 5th nearest are a pair: both are returned
    for z in lam[lam.imag != 0]:
        assert np.min(np.abs(lam - np.conj(z))) < 1e-8
    near = sys.eigs(k=4, sigma=0.5j)  # a complex shift leaves rounding imaginary parts: none remain
    ref = sla.eigvals(sys.projected().A)
    for z in near:
        w = ref[np.argmin(np.abs(ref - z))]
        assert abs(z - w) < 1e-8 and (z.imag == 0) == (abs(w.imag) < 1e-12)


def test_closed_loop_eigs_nearest_zero_and_poles_rightmost():
    """eigs(sigma=0, K) returns the eigenvalues nearest 0, which need not hold the rightmost pair; poles does."""
    sys = random_index2(40, 8, UNSTABLE, seed=0)
    K = sys.lqr(method="dense").K
    p = sys.projected()
    ref = _sorted(sla.eigvals(p.A - p.B @ (K @ p.T)))
    nearest = ref[np.argsort(np.abs(ref))][:4]
    lam = sys.eigs(k=4, sigma=0, K=K)
    assert np.abs(_sorted(lam) - _sorted(nearest)).max() < 1e-9
    np.testing.assert_allclose(sys.feedback(K).poles(k=3), ref[:3], atol=1e-10)


# -- frequency responses ---------------------------------------------------------------------------
def test_evalfr_frequency_response_and_dcgain_match_python_control(system):
    sys = system.with_io()
    sys.D = np.arange(6.0).reshape(3, 2)
    ss = sys.to_statespace()
    for s in (0.7j, 1.0 - 2.0j, -0.5):
        ref = control.evalfr(ss, s)
        assert np.abs(sys.evalfr(s) - ref).max() < 1e-10 * np.abs(ref).max()
    w = np.logspace(-2, 2, 9)
    frd = sys.frequency_response(w)
    assert isinstance(frd, control.FrequencyResponseData)
    ref = control.frequency_response(ss, w)
    err = np.abs(frd.frdata - ref.frdata).max() / np.abs(ref.frdata).max()
    print(f"frequency response vs python-control: {err:.1e}")
    assert err < 1e-10
    np.testing.assert_allclose(frd.omega, w)
    np.testing.assert_allclose(sys.dcgain(), control.dcgain(ss), rtol=1e-10, atol=1e-12)
    assert sys.dcgain().dtype == float


def test_responses_plot_as_python_control_plots():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sys = random_ode(10, seed=0)
    control.bode_plot(sys.frequency_response(np.logspace(-1, 1, 7)))
    assert len(plt.gcf().axes) == 2 * 3 * 2  # magnitude and phase, per output and input
    plt.close("all")
    T = np.linspace(0.0, 1.0, 11)
    sys.step_response(T).plot()
    assert len(plt.gcf().axes) == 3 * 2  # an output per row, an input per column
    plt.close("all")
    sys.initial_response(T, np.ones(10), return_x=True).plot()
    assert len(plt.gcf().axes) == 3
    plt.close("all")


def test_infinite_gains_are_refused_by_name():
    with pytest.raises(SolverError, match="DC gain is infinite"):
        double_integrator().dcgain()
    with pytest.raises(SolverError, match="s = .*pole"):
        random_ode(20, [0.4], seed=0).evalfr(0.4)


# -- feedback ---------------------------------------------------------------------------------------
def test_feedback_is_the_projected_A_minus_BK(system):
    K1 = _gain(system)
    closed = system.feedback(K1)
    p, c = system.projected(), closed.projected()
    Acl = p.A - p.B @ (K1 @ p.T)
    assert np.abs(c.A - Acl).max() < 1e-12 * np.abs(Acl).max()
    x = np.random.default_rng(0).standard_normal(system.n_v)
    op = closed.operator
    assert np.allclose(op.apply_A(x), system.A @ x - system.B @ (K1 @ x))
    assert np.allclose(op.apply_A(x, transpose=True), system.A.T @ x - K1.T @ (system.B.T @ x))
    for transpose in (False, True):  # the solves are the closed loop's, through SMW on the open loop's factors
        z = op.solve(-1.5, system.M @ x, transpose=transpose)
        r = op.apply_A(z, transpose=transpose) - 1.5 * (system.M @ z) - system.M @ x
        assert np.abs(system.project_dual(r)).max() < 1e-10 * np.abs(system.M @ x).max()
    positive = system.feedback(-K1, sign=1)
    assert np.abs(positive.projected().A - Acl).max() < 1e-12 * np.abs(Acl).max()
    twice = system.feedback(0.5 * K1).feedback(0.5 * K1)
    assert twice.lowrank_update[0].shape[1] == 2 * system.ninputs
    assert np.abs(twice.projected().A - Acl).max() < 1e-12 * np.abs(Acl).max()
    np.testing.assert_allclose(closed.poles(), _sorted(sla.eigvals(Acl)), atol=1e-9)


@pytest.mark.parametrize("method", ["dense", "radi", "newton-adi"])
def test_lqr_of_a_closed_loop_matches_python_control(system, method):
    K1 = _gain(system)
    closed = system.feedback(K1)
    p = system.projected()
    Acl = p.A - p.B @ (K1 @ p.T)
    Kref, Sref, _ = control.lqr(Acl, p.B, p.C.T @ p.C, np.eye(system.ninputs))
    res = closed.lqr(method=method)
    err = np.abs(res.K @ p.T - Kref).max() / np.abs(Kref).max()
    print(f"{method}: |K - K_ref| / |K_ref| = {err:.1e}, certified residual {res.history.certified_residual:.1e}")
    assert err < 1e-9
    assert res.history.converged and res.history.certified_residual < 1e-10
    Aref = Acl - p.B @ Kref
    assert np.all(sla.eigvals(Aref).real < 0) and np.all(res.E.real < 0)
    np.testing.assert_allclose(_sorted(res.E)[:4], _sorted(sla.eigvals(Aref))[:4], atol=1e-8)
    np.testing.assert_allclose(closed.feedback(res.K).poles()[:4], _sorted(sla.eigvals(Aref))[:4], atol=1e-8)


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
def test_lqr_of_a_searched_closed_loop_matches_python_control(method, monkeypatch):
    """The same closed loop with the large-scale eigenvalue searches (K0, the certificate) instead of dense ones."""
    sys = random_index2(40, 8, UNSTABLE, seed=0)
    K1 = _gain(sys)
    p = sys.projected()
    Kref, _, _ = control.lqr(p.A - p.B @ (K1 @ p.T), p.B, p.C.T @ p.C, np.eye(sys.ninputs))
    monkeypatch.setattr(spectrum, "DENSE_EIG_MAX_STATES", 5)
    res = sys.feedback(K1).lqr(method=method)
    err = np.abs(res.K @ p.T - Kref).max() / np.abs(Kref).max()
    print(f"searched {method}: {err:.1e}, certified residual {res.history.certified_residual:.1e}")
    assert res.E.size == spectrum.CLOSED_LOOP_COUNT  # the searched certificate's count, not all 32
    assert err < 1e-9 and res.history.converged and res.history.certified_residual < 1e-10


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
def test_weighted_lqr_of_a_closed_loop_matches_python_control(method):
    """Q and R make copies with other outputs and inputs (with_io): the closed loop's A − B K1 stays."""
    sys = random_index2(40, 8, UNSTABLE, seed=0)
    K1 = _gain(sys)
    p = sys.projected()
    Q, R = np.diag([1.0, 2.0, 0.5]), np.array([[2.0, 0.3], [0.3, 1.0]])
    Kref, _, _ = control.lqr(p.A - p.B @ (K1 @ p.T), p.B, p.C.T @ Q @ p.C, R)
    res = sys.feedback(K1).lqr(Qy=Q, R=R, method=method)
    err = np.abs(res.K @ p.T - Kref).max() / np.abs(Kref).max()
    print(f"weighted {method}: {err:.1e}, certified residual {res.history.certified_residual:.1e}")
    assert err < 1e-9 and res.history.converged


def test_feedback_keeps_its_low_rank_part_through_copies(system):
    K1 = _gain(system)
    closed = system.feedback(K1)
    Acl = closed.projected().A
    assert "feedback_rank=2" in repr(closed) and system.lowrank_update is None
    dual = closed.dual()
    x = np.random.default_rng(1).standard_normal(system.n_v)
    assert np.allclose(dual.operator.apply_A(x), system.A.T @ x - K1.T @ (system.B.T @ x))
    assert np.abs(dual.projected().A - Acl.T).max() < 1e-10 * np.abs(Acl).max()
    other = closed.with_io(C=system.C[:1])
    assert other.lowrank_update is closed.lowrank_update and np.abs(other.projected().A - Acl).max() == 0
    fresh = closed.with_backend("superlu")
    assert fresh.operator.base is not closed.operator.base
    assert np.abs(fresh.projected().A - Acl).max() < 1e-12 * np.abs(Acl).max()
    mine = closed.with_operator(system.operator)  # an operator of the sparse part: wrapped with the feedback
    assert np.allclose(mine.operator.apply_A(x), closed.operator.apply_A(x))
    with pytest.raises(ControlArgument, match="without the feedback"):
        closed.with_operator(closed.operator)
    for writer in (save_mtx, save_npz):
        with pytest.raises(ControlArgument, match=f"{writer.__name__} .*closed loop"):
            writer(closed, "/nonexistent/never_written")


@pytest.mark.parametrize("with_D", [False, True])
def test_output_feedback_matches_python_control(with_D):
    sys = random_index2(40, 8, UNSTABLE, seed=0).with_io()
    if with_D:
        sys.D = 0.1 * np.arange(6.0).reshape(3, 2)
    Ky = 0.2 * np.random.default_rng(5).standard_normal((sys.ninputs, sys.noutputs))
    closed = sys.feedback(Ky, output=True)
    ref = control.feedback(sys.to_statespace(), control.ss([], [], [], Ky))  # u = v − Ky y
    for s in (0.3j, 2.0 + 1j):
        want = control.evalfr(ref, s)
        assert np.abs(closed.evalfr(s) - want).max() < 1e-10 * np.abs(want).max()
    np.testing.assert_allclose(closed.poles(), _sorted(np.linalg.eigvals(ref.A)), atol=1e-9)


def test_state_feedback_with_feedthrough_changes_the_outputs():
    sys = random_ode(20, seed=0).with_io()
    sys.D = np.ones((3, 2))
    K = _gain(sys)
    closed = sys.feedback(K)
    np.testing.assert_allclose(closed.C, sys.C - sys.D @ K)
    p = sys.projected()
    ref = control.ss(p.A - p.B @ (K @ p.T), p.B, p.C - sys.D @ (K @ p.T), sys.D)
    assert np.abs(closed.evalfr(1j) - control.evalfr(ref, 1j)).max() < 1e-10


# -- time responses ---------------------------------------------------------------------------------
def _stable():
    return {"index2": random_index2(40, 8, seed=2), "ode": random_ode(30, mass="spd", seed=2)}


@pytest.mark.parametrize("name", ["index2", "ode"])
def test_forced_response_is_second_order_against_python_control(name):
    sys = _stable()[name]
    ss = sys.to_statespace()
    errors = []
    for n in (41, 81, 161):
        T = np.linspace(0.0, 2.0, n)
        U = np.vstack([np.sin(3 * T), np.cos(T)])
        y = sys.forced_response(T, U).outputs
        ref = control.forced_response(ss, T, U).outputs
        errors.append(np.abs(y - ref).max() / np.abs(ref).max())
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    print(f"{name}: relative errors {errors[0]:.1e} {errors[1]:.1e} {errors[2]:.1e}, ratios {ratios}")
    assert all(3.6 < r < 4.4 for r in ratios) and errors[-1] < 1e-3
    T = np.linspace(0.0, 2.0, 2001)  # h = 1e-3: the error of h = 1/80, times (80/1000)²
    fine = sys.forced_response(T, np.vstack([np.sin(3 * T), np.cos(T)])).outputs
    ref = control.forced_response(ss, T, np.vstack([np.sin(3 * T), np.cos(T)])).outputs
    err = np.abs(fine - ref).max() / np.abs(ref).max()
    print(f"{name}: relative error {err:.1e} at h = 1e-3")
    assert err < 1.2 * errors[-1] * (80 / 1000) ** 2 and err < 2e-6


def test_step_and_initial_responses_match_python_control():
    sys = _stable()["index2"]
    ss = sys.to_statespace()
    T = np.linspace(0.0, 3.0, 1201)
    step = sys.step_response(T)
    ref = control.step_response(ss, T)
    assert step.outputs.shape == ref.outputs.shape == (3, 2, T.size)
    err = np.abs(step.outputs - ref.outputs).max() / np.abs(ref.outputs).max()
    x0 = sys.project_velocity(np.random.default_rng(0).standard_normal(sys.n_v))
    free = sys.initial_response(T, x0, return_x=True)
    ref_free = control.initial_response(ss, T, X0=ss.basis.T @ (sys.M @ x0))
    err_free = np.abs(free.outputs - ref_free.outputs).max() / np.abs(ref_free.outputs).max()
    print(f"step response {err:.1e}, initial response {err_free:.1e} (h = {T[1]:.1e})")
    assert err < 1e-5 and err_free < 1e-5
    assert free.states.shape == (sys.n_v, T.size) and np.abs(sys.G.T @ free.states).max() < 1e-10
    np.testing.assert_allclose(free.outputs, sys.C @ free.states, atol=1e-12)


def test_time_response_of_a_closed_loop_with_feedthrough():
    sys = _stable()["ode"].with_io()
    sys.D = np.ones((3, 2))
    closed = sys.feedback(_gain(sys))
    T = np.linspace(0.0, 1.0, 1001)
    U = np.vstack([np.sin(T), T])
    y = closed.forced_response(T, U).outputs
    ref = control.forced_response(closed.to_statespace(), T, U).outputs
    assert np.abs(y - ref).max() / np.abs(ref).max() < 1e-6


def test_initial_velocity_off_ker_G_is_refused_or_projected():
    sys = _stable()["index2"]
    T = np.linspace(0.0, 1.0, 11)
    x0 = np.ones(sys.n_v)
    with pytest.raises(ControlArgument, match="X0 must satisfy Gᵀ X0 = 0.*project=True"):
        sys.initial_response(T, x0)
    a = sys.initial_response(T, x0, project=True).outputs
    b = sys.initial_response(T, sys.project_velocity(x0)).outputs
    np.testing.assert_allclose(a, b, atol=1e-12)


# -- bad input ----------------------------------------------------------------------------------------
def test_bad_input_is_named():
    sys = random_index2(40, 8, seed=0)
    T = np.linspace(0, 1, 11)
    cases = [
        (lambda: sys.feedback(np.ones((2, 39))), ControlDimension, r"K must have shape \(n_r, n_v\)"),
        (lambda: sys.feedback(np.ones((2, 3))), ControlDimension, "output=True"),
        (lambda: sys.feedback(np.ones((2, 40)), output=True), ControlDimension, "state feedback, output=False"),
        (lambda: sys.feedback(np.full((2, 40), np.nan)), ControlArgument, "K has non-finite"),
        (lambda: sys.feedback(np.ones((2, 40)), sign=2), ControlArgument, "sign must be"),
        (lambda: sys.feedback(np.ones((2, 40)) * 1j), ControlArgument, "K has complex"),
        (lambda: sys.evalfr(np.inf), ControlArgument, "s must be finite"),
        (lambda: sys.evalfr([1j, 2j]), ControlArgument, "s must be one complex number"),
        (lambda: sys.frequency_response([1.0, np.nan]), ControlArgument, "omega has non-finite"),
        (lambda: sys.frequency_response([]), ControlDimension, "omega must be a non-empty"),
        (lambda: sys.frequency_response(np.ones((2, 2))), ControlDimension, "omega must be a non-empty 1-D"),
        (lambda: sys.frequency_response([1j]), ControlArgument, "omega must be real"),
        (lambda: sys.forced_response(T, np.ones((2, 10))), ControlDimension, r"U must have shape \(n_r, len\(T\)\)"),
        (lambda: sys.forced_response(T, np.full((2, 11), np.inf)), ControlArgument, "U has non-finite"),
        (lambda: sys.forced_response(T**2), ControlArgument, "T must be a uniform grid"),
        (lambda: sys.forced_response(T[::-1]), ControlArgument, "T must be strictly increasing"),
        (lambda: sys.forced_response([0.0]), ControlDimension, "T must be a 1-D array of at least two"),
        (lambda: sys.forced_response(T, X0=np.zeros(39)), ControlDimension, "X0 must be a velocity of n_v = 40"),
        (lambda: sys.initial_response(T, np.full(40, np.nan)), ControlArgument, "X0 has non-finite"),
        (lambda: sys.initial_response(T, None), ControlArgument, "X0 is required"),
        (lambda: sys.step_response(T, project="yes"), ControlArgument, "project must be"),
        (lambda: sys.poles(k=0), ControlArgument, "k must be"),
        (lambda: sys.forced_response(T, UU=1.0), ControlArgument, "unexpected keyword"),
    ]
    for call, error, message in cases:
        with pytest.raises(error, match=message):
            call()
    D = sys.with_io()
    D.D = np.ones((3, 2))
    with pytest.raises(ControlArgument, match="I - sign·K D is singular"):
        D.feedback(np.full((2, 3), -1.0 / 6.0), output=True)  # I + K D = I − ones(2, 2) / 2: singular
