"""LQG output feedback from the seven probes: full-order and reduced compensators (level 0, Re 500)."""

import numpy as np
import pytest
from scipy.optimize import linear_sum_assignment

from descriptorlqr import ControlArgument, StabilityError, synthetic
from descriptorlqr.compensator import LQGCompensator, ReducedCompensator, lqg, reduce_lqg
from descriptorlqr.compensator.loop import loop_spectrum
from descriptorlqr.equations.filter import lqe
from descriptorlqr.flows.simulate import initial_perturbation, simulate


@pytest.fixture(scope="module")
def design(model_factory):
    m = model_factory(500.0)
    rK = m.sys.lqr(lam=2.0, method="radi")
    rL = lqe(m.sys, rv=1e-2, method="radi")
    return m, rK, rL


def _pole_distance(poles, reference) -> float:
    """Largest distance, relative to max(1, |λ|), of a one-to-one pairing of two sets of eigenvalues."""
    d = np.abs(poles[:, None] - reference[None, :])
    rows, cols = linear_sum_assignment(d)
    assert rows.size == poles.size == reference.size
    return float((d[rows, cols] / np.maximum(1.0, np.abs(reference[cols]))).max())


def _separation_poles(sys, K, L):
    """eig(Â − B̂K̂) ∪ eig(Â − L̂Ĉ) on the projected model, with K̂ = K T and L̂ = Tᵀ L."""
    p = sys.projected()
    return np.concatenate([np.linalg.eigvals(p.A - p.B @ (K @ p.T)), np.linalg.eigvals(p.A - (p.T.T @ L) @ p.C)])


def _loop(sys, comp, **sign):
    """The loop as a python-control user builds it (by default with the default sign=-1)."""
    import control

    return control.feedback(sys.to_statespace(), comp.statespace(), **sign)


def test_reduced_compensator_order_needed(design):
    """An unstable reduced loop is refused (the full plant's loop is searched); the refused compensator's loop,
    built by python-control, is indeed unstable, and the accepted one's spectrum is python-control's."""
    m, rK, rL = design
    with pytest.raises(StabilityError, match="order 5 .* does not stabilise the plant") as refused:
        reduce_lqg(m.sys, rK.K, rL.K, rK.S.Z, rL.S.Z, 5)
    assert _loop(m.sys, refused.value.result).poles().real.max() > 0  # reduction has a visible effect
    maxre = {}
    for r in (30, 50):
        red = reduce_lqg(m.sys, rK.K, rL.K, rK.S.Z, rL.S.Z, r)
        poles = _loop(m.sys, red).poles()
        maxre[r] = poles.real.max()
        assert _pole_distance(red.loop.eigenvalues, poles) < 1e-8 and red.loop.method == "dense"
    print("closed-loop max Re by compensator order:", {r: round(v, 4) for r, v in maxre.items()})
    assert maxre[50] < 0 and maxre[30] < 0  # order 30 already stabilises


def test_the_loop_spectrum_of_a_large_loop_is_searched_and_has_the_separation_poles(design):
    """Plant + full-order compensator on the level-0 flow: 1786 states, past the dense limit, so the loop is
    searched (sparse, through SMW); its rightmost eigenvalues are those of A − BK and A − LC."""
    m, rK, rL = design
    spec = loop_spectrum(m.sys, LQGCompensator(m.sys, rK.K, rL.K))
    separation = _separation_poles(m.sys, rK.K, rL.K)
    separation = separation[np.argsort(-separation.real)]
    found = spec.eigenvalues[:6]
    dist = max(np.abs(separation - z).min() / max(1.0, abs(z)) for z in found)
    print(f"loop of {2 * m.sys.nstates} states ({spec.method}): rightmost {np.round(found[:4], 4)}, "
          f"separation {np.round(separation[:4], 4)}, distance {dist:.1e}")
    assert spec.method == "search" and spec.unstable.size == 0
    assert dist < 1e-6 and abs(found[0].real - separation[0].real) < 1e-6


@pytest.mark.parametrize("seed", range(4))
def test_the_lqg_balanced_truncation_bound_guarantees_a_stable_loop_for_normalised_weights(seed):
    """Every order whose bound ε_r is below the margin (1 + γ₁²)^(-1/2) gives a stable loop with the full plant
    (normalised weights: λ = 1, R = I, qw = rv = 1); with the weights of the flows (rv = 0.1) it need not."""
    from descriptorlqr.compensator.balancing import LQGBalancing

    checked = 0
    for sys in (synthetic.random_ode(20, unstable=[0.3, 0.1 + 1j], seed=seed),
                synthetic.random_index2(40, 6, seed=seed)):
        K, S, _ = sys.lqr(lam=1.0)
        L, P, _ = sys.lqe(rv=1.0)
        bal = LQGBalancing(sys, S.Z, P.Z)
        guaranteed = [r for r in range(1, bal.values.size + 1) if bal.error_bound(r) < bal.stability_margin]
        assert guaranteed and guaranteed[-1] == bal.values.size
        for r in guaranteed:
            red = reduce_lqg(sys, K, L, S.Z, P.Z, r, check=False, balancing=bal)
            assert red.closed_loop(sys).poles().real.max() < 0, (r, bal.error_bound(r), bal.stability_margin)
            checked += 1
    assert checked >= 10


def test_the_order_for_an_error_bound_is_the_smallest_that_meets_it():
    sys = synthetic.random_ode(20, unstable=[0.3], seed=0)
    comp = lqg(sys, lam=1.0, rv=0.1)
    bal = comp.balancing
    assert comp.balancing is bal  # balanced once
    bounds = [bal.error_bound(r) for r in range(bal.values.size + 1)]
    assert all(a >= b for a, b in zip(bounds, bounds[1:], strict=False)) and bounds[-1] == 0.0
    for target in (1e-1, 1e-2, 1e-4):
        red = comp.reduce(error_bound=target)
        assert red.error_bound <= target < bal.error_bound(red.order - 1)
        same = reduce_lqg(sys, comp.K, comp.L, comp.regulator.S.Z, comp.estimator.S.Z, red.order)
        assert np.allclose(same.Ar, red.Ar) and red.loop.unstable.size == 0
    with pytest.raises(ValueError, match="one of them"):
        comp.reduce(3, error_bound=1e-2)
    with pytest.raises(ValueError, match="error_bound must be positive"):
        comp.reduce(error_bound=0.0)
    with pytest.raises(ControlArgument, match="no Riccati factors.*lqg"):
        LQGCompensator(sys, comp.K, comp.L).reduce(3)


def test_full_order_loop_has_the_separation_poles_flow(design):
    """control.feedback(plant, comp.statespace()) with the default sign: eig(Â − B̂K̂) ∪ eig(Â − L̂Ĉ),
    on the flow with its feedthrough D (which the compensator removes)."""
    m, rK, rL = design
    assert np.abs(m.sys.D).max() > 0
    comp = LQGCompensator(m.sys, rK.K, rL.K)  # feedthrough defaults to sys.D = model.feedthrough
    assert np.array_equal(comp.D, m.feedthrough)
    poles = _loop(m.sys, comp).poles()
    dist = _pole_distance(poles, _separation_poles(m.sys, rK.K, rL.K))
    print(f"flow, {poles.size} closed-loop poles: distance to the separation poles {dist:.1e}, "
          f"max Re {poles.real.max():.4f}")
    assert dist < 1e-8 and poles.real.max() < 0


@pytest.mark.parametrize("kind", ["ode", "index2", "index2 with D"])
def test_full_order_loop_has_the_separation_poles(kind):
    if kind == "ode":
        sys = synthetic.random_ode(15, unstable=[0.3, 0.1], seed=3)
    else:
        sys = synthetic.random_index2(40, 6, seed=1)  # M ≠ I: Tᵀ L and TᵀM L differ
    if kind == "index2 with D":
        sys.D = np.random.default_rng(0).standard_normal((sys.noutputs, sys.ninputs))
    comp = lqg(sys, lam=2.0, rv=0.1)
    loop = comp.closed_loop()
    dist = _pole_distance(loop.poles(), _separation_poles(sys, comp.K, comp.L))
    again = _pole_distance(_loop(sys, comp).poles(), loop.poles())
    print(f"{kind}: distance to the separation poles {dist:.1e}, max Re {loop.poles().real.max():.3f}")
    assert dist < 1e-8 and again < 1e-12
    # L̂ = Tᵀ L, not TᵀM L (L is a force): the observer poles are those lqe reports
    p = sys.projected()
    assert _pole_distance(np.linalg.eigvals(p.A - p.T.T @ comp.L @ p.C), sys.lqe(rv=0.1).E) < 1e-8
    if kind != "ode":
        assert _pole_distance(np.linalg.eigvals(p.A - p.T.T @ (sys.M @ comp.L) @ p.C), sys.lqe(rv=0.1).E) > 1e-2


def test_signal_names(design):
    m, rK, rL = design
    # order 10 does not stabilise this plant (check=False keeps it): the names do not depend on that
    for comp in (LQGCompensator(m.sys, rK.K, rL.K), reduce_lqg(m.sys, rK.K, rL.K, rK.S.Z, rL.S.Z, 10, check=False)):
        ss = comp.statespace()
        assert ss.input_labels == [f"y[{j}]" for j in range(m.sys.noutputs)]
        assert ss.output_labels == [f"u[{i}]" for i in range(m.sys.ninputs)]
        assert ss.state_labels == [f"xc[{k}]" for k in range(comp.order)]
        loop = comp.closed_loop(m.sys)
        assert loop.input_labels == [f"u[{i}]" for i in range(m.sys.ninputs)]
        assert loop.output_labels == [f"y[{j}]" for j in range(m.sys.noutputs)]
        assert loop.state_labels[-comp.order:] == ss.state_labels


def test_statespace_refuses_a_large_system_by_name(design):
    from descriptorlqr import ControlDimension

    m, rK, rL = design
    with pytest.raises(ControlDimension, match="max_states"):
        LQGCompensator(m.sys, rK.K, rL.K).statespace(max_states=100)
    with pytest.raises(ControlDimension, match="max_states"):
        reduce_lqg(m.sys, rK.K, rL.K, rK.S.Z, rL.S.Z, 10, check=False).closed_loop(m.sys, max_states=100)
    with pytest.raises(ControlDimension, match="the plant has 2 inputs and 7 outputs"):
        ReducedCompensator(-np.eye(2), np.ones((2, 1)), np.ones((2, 2))).closed_loop(m.sys)


def _compensators(sys):
    K, S, _ = sys.lqr(lam=2.0)
    L, P, _ = sys.lqe(rv=0.1)
    return {"full": LQGCompensator(sys, K, L), "reduced": reduce_lqg(sys, K, L, S.Z, P.Z, order=12)}


@pytest.mark.parametrize("which", ["full", "reduced"])
def test_two_steps_of_the_compensator_are_bdf2_of_its_statespace(which):
    """step(y, 0, dt) from rest, twice, is BDF1 and then BDF2 of statespace() with the control u = −K(s) y."""
    sys = synthetic.random_index2(40, 6, seed=1)
    comp, dt = _compensators(sys)[which], 0.05
    y1, y2 = np.array([1.0, -0.5, 0.25]), np.array([0.3, 0.2, -1.0])
    ss = comp.statespace()
    A, B, C = (np.asarray(X) for X in (ss.A, ss.B, ss.C))
    xi1 = np.linalg.solve(1.0 / dt * np.eye(A.shape[0]) - A, B @ y1)
    xi2 = np.linalg.solve(1.5 / dt * np.eye(A.shape[0]) - A, 2.0 * xi1 / dt + B @ y2)
    u1 = comp.step(y1, np.zeros(sys.ninputs), dt)
    u2 = comp.step(y2, np.zeros(sys.ninputs), dt)
    assert np.abs(u1 - (-C @ xi1)).max() < 1e-10 * np.abs(u1).max()
    assert np.abs(u2 - (-C @ xi2)).max() < 1e-10 * np.abs(u2).max()


def _bdf2_loop(sys, comp, x0, dt, steps):
    """The projected plant stepped by BDF2 (BDF1 first) with the compensator's next measurement implicit,
    as ``simulate`` steps the flow: ``u = ū + G x`` solved with the plant's step.  Here ``y = Ĉ x + D u``, so
    ``y − D u = Ĉ x`` and ``G = H Ĉ`` (the flow's ``y = C z`` of the step's unknowns needs ``loop_gain``).

    Returns the plant's states and the compensator's (each step's, from ``t = 0``).
    """
    p = sys.projected()
    comp.reset()
    xs, states, x_old, x = [x0], [comp.xi if hasattr(comp, "xi") else comp.xhat], x0, x0
    for n in range(steps):
        c, hist = (1.0, x) if n == 0 else (1.5, 2.0 * x - 0.5 * x_old)
        G = comp.direct_gain(dt, first=n == 0) @ p.C
        ubar = comp.predict(dt)
        x_new = np.linalg.solve(c / dt * np.eye(sys.nstates) - p.A - p.B @ G, hist / dt + p.B @ ubar)
        u = ubar + G @ x_new
        comp.observe(p.C @ x_new + sys.D @ u, u)
        assert np.allclose(comp.control(), u, rtol=1e-10, atol=1e-14)  # the implicit law is the compensator's
        x_old, x = x, x_new
        xs.append(x)
        states.append(comp.xi if hasattr(comp, "xi") else comp.xhat)
    return np.array(xs), np.array(states)


@pytest.mark.parametrize("which", ["full", "reduced"])
def test_the_implicit_loop_follows_the_dense_loop_to_second_order(which):
    """BDF2 plant and compensator with the new measurement implicit (simulate's loop), on a projected plant with
    feedthrough: the dense closed loop's trajectory, with the error of a second-order scheme."""
    import scipy.linalg as sla

    sys = synthetic.random_ode(15, unstable=[0.3, 0.1], seed=3)
    sys.D = 0.1 * np.random.default_rng(0).standard_normal((sys.noutputs, sys.ninputs))
    comp = _compensators(sys)[which]
    x0 = np.random.default_rng(1).standard_normal(sys.nstates)
    loop = comp.closed_loop(sys)
    dense = (sla.expm(np.asarray(loop.A) * 3.0) @ np.concatenate([x0, np.zeros(comp.order)]))[:sys.nstates]
    errors = {}
    for dt in (0.01, 0.005):
        x = _bdf2_loop(sys, comp, x0, dt, int(round(3.0 / dt)))[0][-1]
        errors[dt] = np.linalg.norm(x - dense) / np.linalg.norm(dense)
    print(f"{which}: |x(3)| / |x(0)| = {np.linalg.norm(dense) / np.linalg.norm(x0):.3f}, "
          f"errors {errors}, order {np.log2(errors[0.01] / errors[0.005]):.2f}")
    assert errors[0.005] < 2e-4
    assert np.log2(errors[0.01] / errors[0.005]) > 1.7  # second order, not the first order of a delayed loop
    # the opposite sign diverges: the agreement is not an accident of a decaying loop
    assert _loop(sys, comp, sign=1).poles().real.max() > 0


def test_the_estimation_error_of_the_implicit_loop_is_bdf2_of_the_observer():
    """Discrete separation: with plant and observer stepped by the same scheme (BDF1, then BDF2) and the new
    measurement implicit, the error e = x − ξ (ξ = TᵀM x̂) obeys that scheme applied to Â − L̂Ĉ exactly."""
    sys = synthetic.random_ode(15, unstable=[0.3, 0.1], seed=3)
    sys.D = 0.1 * np.random.default_rng(0).standard_normal((sys.noutputs, sys.ninputs))
    comp = _compensators(sys)["full"]
    p = sys.projected()
    dt, steps = 0.01, 50
    xs, xhats = _bdf2_loop(sys, comp, np.random.default_rng(1).standard_normal(sys.nstates), dt, steps)
    err = xs - xhats @ (p.T.T @ sys.M).T
    S = 1.5 / dt * np.eye(sys.nstates) - (p.A - (p.T.T @ comp.L) @ p.C)
    first = np.linalg.solve(1.0 / dt * np.eye(sys.nstates) - (p.A - (p.T.T @ comp.L) @ p.C), err[0] / dt)
    departure = max([np.linalg.norm(err[1] - first) / np.linalg.norm(err[1])]
                    + [np.linalg.norm(err[n] - np.linalg.solve(S, (2.0 * err[n - 1] - 0.5 * err[n - 2]) / dt))
                       / np.linalg.norm(err[n]) for n in range(2, steps + 1)])
    decay = np.linalg.norm(err[-1]) / np.linalg.norm(err[0])
    print(f"the error's largest departure from the scheme applied to A − LC over {steps} steps: {departure:.1e}; "
          f"|e(0.5)| / |e(0)| = {decay:.2e}")
    assert departure < 1e-9 and decay < 1.0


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


def test_the_loop_of_a_closed_loop_plant_keeps_its_low_rank_part():
    """A plant made by feedback (its system matrix A − U Vᵀ) and a compensator of another system: the loop's
    spectrum is python-control's for the same plant and compensator."""
    sys = synthetic.random_index2(40, 6, seed=2)
    comp = lqg(sys, lam=1.0, rv=0.1)
    plant = sys.feedback(0.05 * np.random.default_rng(3).standard_normal((sys.ninputs, sys.n_v)))
    assert plant.lowrank_update is not None
    spec = loop_spectrum(plant, comp)
    dist = _pole_distance(spec.eigenvalues, _loop(plant, comp).poles())
    print(f"loop of a feedback plant: {spec.eigenvalues.size} eigenvalues, distance to python-control's {dist:.1e}")
    assert dist < 1e-8
    own = lqg(plant, lam=1.0, rv=0.1)  # a compensator whose own system carries the low-rank part
    assert _pole_distance(loop_spectrum(plant, own).eigenvalues, _loop(plant, own).poles()) < 1e-8
