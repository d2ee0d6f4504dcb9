"""LQG output feedback from the seven probes: full-order and reduced compensators (level 0, Re 500)."""

import numpy as np
import pytest

from descriptorlqr.compensator import LQGCompensator, reduce_lqg
from descriptorlqr.equations.filter import lqe
from descriptorlqr.flows.simulate import initial_perturbation, simulate


@pytest.fixture(scope="module")
def design(model_factory):
    m = model_factory(500.0)
    rK = m.sys.lqr(lam=2.0, method="radi")
    rL = lqe(m.sys, rv=1e-2, method="radi")
    return m, rK, rL


def _closed_loop_max_real(m, comp):
    ss = m.sys.to_statespace()
    A, B, C = np.array(ss.A), np.array(ss.B), np.array(ss.C)
    Acl = np.block([[A, B @ comp.Cr], [comp.Br @ C, comp.Ar]])
    return np.linalg.eigvals(Acl).real.max()


def test_reduced_compensator_order_needed(design):
    m, rK, rL = design
    maxre = {r: _closed_loop_max_real(m, reduce_lqg(m.sys, rK.K, rL.K, rK.S.Z, rL.S.Z, r)) for r in (5, 10, 30, 50)}
    print("closed-loop max Re by compensator order:", {r: round(v, 4) for r, v in maxre.items()})
    assert maxre[50] < 0  # order 50 stabilises
    assert maxre[5] > 0  # too small an order does not: reduction has a visible effect


def test_full_order_lqg_suppresses_shedding_from_outputs_only(design):
    m, rK, rL = design
    comp = LQGCompensator(m.sys, rK.K, rL.K, feedthrough=m.feedthrough)
    assert comp.order == m.sys.nstates
    run = simulate(m, comp, T=40.0, dt=0.01, z0=initial_perturbation(m, 1e-2), scheme="imex")
    d = run.decay()
    print(f"full-order LQG: final/peak y {d['y_final_over_peak']:.2e}, state {d['state_final_over_peak']:.2e}")
    assert d["y_final_over_peak"] < 1e-2 and d["state_final_over_peak"] < 1e-2
    assert run.meta["controller"] == "output feedback"


def test_reduced_lqg_order50_suppresses_shedding(design):
    m, rK, rL = design
    comp = reduce_lqg(m.sys, rK.K, rL.K, rK.S.Z, rL.S.Z, 50, feedthrough=m.feedthrough)
    run = simulate(m, comp, T=40.0, dt=0.01, z0=initial_perturbation(m, 1e-2), scheme="imex")
    d = run.decay()
    print(f"order-50 LQG: final/peak y {d['y_final_over_peak']:.2e}")
    assert d["y_final_over_peak"] < 1e-2


def test_measurement_noise_is_reproducible(design):
    m, rK, rL = design
    comp = LQGCompensator(m.sys, rK.K, rL.K, feedthrough=m.feedthrough, noise=1e-4, seed=7)
    z0 = initial_perturbation(m, 1e-2)
    a = simulate(m, comp, T=2.0, dt=0.02, z0=z0)
    b = simulate(m, comp, T=2.0, dt=0.02, z0=z0)
    np.testing.assert_array_equal(a.u, b.u)
    clean = simulate(m, LQGCompensator(m.sys, rK.K, rL.K, feedthrough=m.feedthrough), T=2.0, dt=0.02, z0=z0)
    assert np.abs(a.u - clean.u).max() > 0


def test_compensator_shape_errors(design):
    from descriptorlqr import ControlDimension

    m, rK, rL = design
    with pytest.raises(ControlDimension, match="L must have shape"):
        LQGCompensator(m.sys, rK.K, rL.K[:, :3])


@pytest.mark.slow
def test_level1_re300_lqg_from_outputs_only():
    from descriptorlqr import von_karman

    m = von_karman(level=1, Re=300.0)
    rK = m.sys.lqr(lam=2.0, method="radi")
    rL = lqe(m.sys, rv=1e-2, method="radi")
    z0 = initial_perturbation(m, 1e-2)
    for comp in (LQGCompensator(m.sys, rK.K, rL.K, feedthrough=m.feedthrough),
                 reduce_lqg(m.sys, rK.K, rL.K, rK.S.Z, rL.S.Z, 50, feedthrough=m.feedthrough)):
        d = simulate(m, comp, T=60.0, dt=0.01, z0=z0, scheme="imex").decay()
        print(f"level 1 Re 300, compensator order {comp.order}: final/peak y {d['y_final_over_peak']:.2e}")
        assert d["y_final_over_peak"] < 1e-2
