"""Conversions between python-control ``StateSpace`` models, plain arrays and ``DescriptorSystem``."""

import control
import numpy as np
import pytest

import descriptorlqr as dl
from descriptorlqr.synthetic import random_ode


def _statespace(n=12, inputs=2, outputs=3, seed=0, unstable=True):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) / np.sqrt(n) - 0.5 * np.eye(n)
    if unstable:
        A[0, 0] += 1.5
    return control.ss(A, rng.standard_normal((n, inputs)), rng.standard_normal((outputs, n)),
                      rng.standard_normal((outputs, inputs)))


def _frequency_error(a, b, omegas=(0.0, 0.3, 1.0, 4.0, 20.0)):
    worst = 0.0
    for w in omegas:
        ga, gb = control.evalfr(a, 1j * w), control.evalfr(b, 1j * w)
        worst = max(worst, float(np.abs(ga - gb).max() / max(np.abs(gb).max(), 1e-300)))
    return worst


def test_statespace_round_trip_keeps_the_transfer_function_and_D():
    ss = _statespace()
    sys = dl.DescriptorSystem.from_statespace(ss)
    assert (sys.n_v, sys.n_p, sys.ninputs, sys.noutputs) == (12, 0, 2, 3)
    np.testing.assert_array_equal(sys.D, ss.D)
    back = sys.to_statespace()
    np.testing.assert_array_equal(back.D, ss.D)
    assert _frequency_error(back, ss) < 1e-12


@pytest.mark.parametrize("method", ["dense", "radi", "newton-adi"])
def test_lqr_of_a_converted_model_is_control_lqr(method):
    """K of every method equals python-control's LQR with ``Q = λ CᵀC``, ``R = I`` on the same model."""
    ss, lam = _statespace(seed=1), 2.0
    K_ref, _, _ = control.lqr(ss, lam * ss.C.T @ ss.C, np.eye(2))
    K = dl.DescriptorSystem.from_statespace(ss).lqr(lam=lam, method=method).K
    assert np.linalg.norm(K - K_ref) / np.linalg.norm(K_ref) < 1e-8


def test_from_arrays_with_a_mass_matrix_is_the_generalised_system():
    base = random_ode(10, unstable=[0.3], mass="spd", seed=3)
    D = np.full((base.noutputs, base.ninputs), 0.25)
    sys = dl.DescriptorSystem.from_arrays(base.A, base.B, base.C, D, M=base.M)
    M, A = base.M.toarray(), base.A.toarray()
    for w in (0.0, 1.0, 5.0):
        direct = base.C @ np.linalg.solve(1j * w * M - A, base.B) + D
        assert np.abs(control.evalfr(sys.to_statespace(), 1j * w) - direct).max() < 1e-10 * np.abs(direct).max()


def test_conversion_errors_name_the_argument():
    with pytest.raises(dl.ControlArgument, match="continuous-time"):
        dl.DescriptorSystem.from_statespace(control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 0.1))
    with pytest.raises(dl.ControlArgument, match="StateSpace"):
        dl.DescriptorSystem.from_statespace(np.eye(2))
    with pytest.raises(dl.ControlDimension, match="D must have shape"):
        dl.DescriptorSystem.from_arrays(-np.eye(3), np.ones((3, 2)), np.ones((1, 3)), D=np.ones((2, 2)))


def test_a_zero_D_follows_new_B_and_a_nonzero_one_must_be_reassigned():
    sys = random_ode(6, seed=0)
    sys.B = np.ones((6, 1))
    assert sys.D.shape == (sys.noutputs, 1) and not sys.D.any()
    sys.D = np.ones((sys.noutputs, 1))
    with pytest.raises(dl.ControlDimension, match="assign sys.D first"):
        sys.B = np.ones((6, 2))


def test_npz_files_keep_D(tmp_path):
    sys = dl.DescriptorSystem.from_statespace(_statespace(seed=2))
    back = dl.load_npz(dl.save_npz(sys, tmp_path / "ss"))
    np.testing.assert_array_equal(back.D, sys.D)


def test_the_flow_model_carries_its_feedthrough(model_factory):
    model = model_factory(300.0)
    np.testing.assert_array_equal(model.sys.D, model.feedthrough)
    assert np.abs(model.sys.D).max() > 0  # the lifting of the boundary control reaches the probes


def test_models_and_results_print_in_one_line(model_factory):
    model = model_factory(300.0)
    assert repr(model).startswith("FlowModel('von Karman', level=0, Re=300") and len(repr(model)) < 120
    res = random_ode(20, unstable=[0.3], seed=0).lqr()
    text = repr(res)
    assert "method 'dense'" in text and "converged True" in text and "\n" not in text and len(text) < 200


def test_lqr_dense_returns_the_closed_loop_spectrum_in_double_precision():
    """python-control's eigenvalues come back as complex64 with slycot; ``lqr_dense`` recomputes them."""
    from descriptorlqr.equations.dense import lqr_dense
    from descriptorlqr.synthetic import random_ode

    sys = random_ode(20, unstable=[0.5], seed=0)
    K, _, E = lqr_dense(sys, lam=1.0)
    assert E.dtype == np.complex128
    exact = np.linalg.eigvals(sys.A.toarray() - sys.B @ K)  # M = I: the ODE's own closed loop
    assert np.allclose(np.sort_complex(E), np.sort_complex(exact), rtol=1e-12, atol=1e-12)
