"""The pieces of the simulation package on their own: a step of each scheme, the refactorisation rule, the
recorder, checkpoints, the Courant monitor and flexible GMRES (level 0, no full run)."""

from types import SimpleNamespace

import numpy as np
import pytest

from descriptorlqr.errors import ControlArgument
from descriptorlqr.flows.simulate import GMRES_RTOL, RESOLVED_COURANT, ConvectionEvaluator, initial_perturbation
from descriptorlqr.flows.simulate.accuracy import RESOLVED_STEPS_PER_PERIOD, StepResolution
from descriptorlqr.flows.simulate.fgmres import fgmres
from descriptorlqr.flows.simulate.recorder import Recorder
from descriptorlqr.flows.simulate.resume import Checkpoints, read_run, run_fingerprint
from descriptorlqr.flows.simulate.step_limits import CourantMonitor
from descriptorlqr.flows.simulate.step_matrix import FlowOperators
from descriptorlqr.flows.simulate.steppers import FactorisationCycle, FlowState, ImexStepper, SemiImplicitStepper


def _bdf1_residual(m, z0, new, dt, convection):
    """Relative residual of ``(M/dt − A) z1 + convection(z1) − D p = M z0 / dt``, ``Dᵀ z1 = 0`` in the free rows."""
    fe, free = m.fe, m.free
    v0, v1 = m.full_velocity(z0), m.full_velocity(new.z, new.u)
    rhs = (fe.M @ v0)[free] / dt
    mom = (fe.M @ v1)[free] / dt - m.A_free_rows @ v1 + convection(v1)[free] - (fe.D @ new.p)[free]
    return np.linalg.norm(mom - rhs) / np.linalg.norm(rhs), np.abs(fe.D.T @ v1).max()


@pytest.mark.parametrize("scheme", ["imex", "semi-implicit"])
def test_the_first_step_solves_its_bdf1_equations(model_factory, scheme):
    """IMEX: N(z0) on the right-hand side, exactly; semi-implicit: (z0·∇) z1 implicit, to the GMRES tolerance."""
    m = model_factory(500.0)
    dt = 0.05
    z0 = initial_perturbation(m, 0.5)
    ops = FlowOperators.of(m, None, "auto")
    stepper = (ImexStepper if scheme == "imex" else SemiImplicitStepper)(m, ops, dt)
    new = stepper.first_step(FlowState(0, z0, np.zeros(m.sys.ninputs)), None)
    assert new.step == 1 and np.array_equal(new.u, np.zeros(m.sys.ninputs))
    v0 = m.full_velocity(z0)
    if scheme == "imex":
        n0 = ConvectionEvaluator(m.fe.velocity)(v0)
        residual, divergence = _bdf1_residual(m, z0, new, dt, lambda v1: n0)
        assert residual < 1e-10
    else:
        K0, _ = m.fe.convection_matrices(v0)
        residual, divergence = _bdf1_residual(m, z0, new, dt, lambda v1: K0 @ v1)
        assert residual < 2 * GMRES_RTOL and stepper.counts.iterations > 0
    assert divergence < 1e-10 * np.abs(z0).max()


def test_a_controllers_control_is_the_next_states_boundary_data(model_factory):
    m = model_factory(500.0)
    stepper = ImexStepper(m, FlowOperators.of(m, None, "auto"), 0.05)
    control = np.array([0.3, -0.1])
    new = stepper.first_step(FlowState(0, np.zeros(m.sys.n_v), np.zeros(2)), control)
    assert np.array_equal(new.u, control) and np.abs(new.z).max() > 1e-3  # the flow answers the boundary data
    assert np.abs(m.fe.D.T @ m.full_velocity(new.z, new.u)).max() < 1e-10  # divergence-free with them


def test_the_refactorisation_rule():
    """Refactorise after a step dearer than REFACTOR_ITERATIONS and than the mean cost since the last factorisation."""
    cycle = FactorisationCycle()
    assert not cycle.refactor_next(4)  # mean cost (20 + 4) / 1
    assert not cycle.refactor_next(5)  # (20 + 9) / 2 = 14.5
    assert cycle.refactor_next(30)  # (20 + 39) / 3 = 19.7
    cheap = FactorisationCycle()
    assert not any(cheap.refactor_next(1) for _ in range(100))  # mean 1.2, but never at REFACTOR_ITERATIONS or below
    assert cheap.refactor_next(5)


def test_the_recorder_keeps_rows_observations_and_snapshots(model_factory):
    m = model_factory(500.0)
    dt, na, nr = 0.1, m.sys.C.shape[0], m.sys.ninputs
    rec = Recorder(m, dt, record_every=3, nsteps=7, observe=lambda t, v, p, dvdt: [t, p[0]],
                   snapshot_times=[0.35, -0.04, 0.3, 0.9])
    assert [s for s in range(8) if rec.due(s)] == [0, 3, 6, 7]
    z, u = initial_perturbation(m, 0.1), np.array([0.2, -0.1])
    p = np.linspace(0.0, 1.0, m.fe.pressure.N)
    rec.snapshot(FlowState(0, 0 * z, 0 * u), initial=True)  # the earliest time only, within half a step
    assert list(rec.snapshots) == [-0.04]
    state = FlowState(3, z, u, p)
    rec.record(state, None)
    rec.snapshot(state)  # 0.3 and 0.35 (half a step away); 0.9 is not near
    assert list(rec.snapshots) == [-0.04, 0.3, 0.35]
    np.testing.assert_array_equal(rec.snapshots[0.3], m.w_full + m.full_velocity(z, u))
    row = rec.rows[-1]
    Mf = m.fe.M.tocsr()[m.free][:, m.free]
    assert row[0] == 3 * dt and np.array_equal(row[1:1 + na], m.sys.C @ z) and np.array_equal(row[1 + na:-1], u)
    assert row[-1] == pytest.approx(0.5 * z @ (Mf @ z), rel=1e-14) and rec.energy_norm(z) ** 2 == pytest.approx(
        2 * row[-1], rel=1e-14)
    assert rec.observations[-1].tolist() == [3 * dt, m.steady.chi[0] + p[0]]
    assert rec.courant.largest > 0 and rec.courant.t == 3 * dt
    res = rec.result({"dt": dt})
    assert res.y.shape == (1, na) and res.u.shape == (1, nr) and res.observed.shape == (1, 2)
    assert res.meta == {"dt": dt} and list(res.snapshots) == [-0.04, 0.3, 0.35]
    flat = Recorder(m, dt, 1, 7, lambda t, v, p, dvdt: np.ones((2, 2)), ())
    with pytest.raises(ValueError, match="observe must return a 1-D array, got shape"):
        flat.record(state, None)


def test_a_checkpoint_resumes_only_a_run_of_its_kind(tmp_path):
    path = tmp_path / "ck.npz"
    now, before = FlowState(20, np.arange(4.0), np.ones(2)), FlowState(19, -np.arange(4.0), np.zeros(2))
    resolution = StepResolution(np.linalg.norm, 0.5, 4.0, 7)
    for k in range(3):
        resolution.see(np.full(4, float(k)))
    recorder = SimpleNamespace(dt=0.02, rows=[np.ones(6), 2 * np.ones(6)], observations=[np.ones(3)] * 2,
                               resolution=resolution)
    stepper = SimpleNamespace(bdf2=SimpleNamespace(zref=np.full(5, 0.5)), guesses=[np.ones(7), np.zeros(7)])
    checkpoints = Checkpoints(path, every=10, scheme="semi-implicit", fingerprint="run-a")
    assert checkpoints.due(20) and not checkpoints.due(25) and not Checkpoints(None, 10, "imex").due(20)
    checkpoints.save(now, before, recorder, stepper)
    saved = read_run(path, n=4, dt=0.02, scheme="semi-implicit", fingerprint="run-a")
    assert (saved.now.step, saved.before.step) == (20, 19)
    for got, want in [(saved.now.z, now.z), (saved.now.u, now.u), (saved.before.z, before.z),
                      (saved.before.u, before.u), (saved.zref, stepper.bdf2.zref), (saved.rows, recorder.rows),
                      (saved.observations, recorder.observations), (saved.guesses, stepper.guesses),
                      (saved.resolution, (0.5, 4.0, 7)), (saved.older, np.zeros(4))]:
        np.testing.assert_array_equal(got, want)
    # another run's checkpoint is refused by name (it used to be skipped and overwritten, or resumed)
    for kw, what in ((dict(n=5), "unknowns"), (dict(dt=0.01), "dt"), (dict(scheme="imex"), "scheme"),
                     (dict(fingerprint="run-b"), r"model or feedback \(Re, mesh, K\)")):
        args = {"n": 4, "dt": 0.02, "scheme": "semi-implicit", "fingerprint": "run-a", **kw}
        with pytest.raises(ControlArgument, match=f"ck.npz was written by another run \\(its {what} differ"):
            read_run(path, **args)
    assert read_run(tmp_path / "none.npz", n=4, dt=0.02, scheme="imex", fingerprint="run-a") is None
    assert read_run(None, n=4, dt=0.02, scheme="imex", fingerprint="run-a") is None
    stepper.bdf2.zref = None  # factorised about w alone: saved empty, resumed as None
    checkpoints.save(now, before, recorder, stepper)
    assert read_run(path, n=4, dt=0.02, scheme="semi-implicit", fingerprint="run-a").zref is None


def test_the_run_fingerprint_tells_models_and_feedbacks_apart():
    from descriptorlqr.synthetic import random_ode

    at = {Re: SimpleNamespace(sys=random_ode(6, seed=int(Re)), Re=Re, level=0) for Re in (100.0, 300.0)}
    K = np.ones((2, 6))
    prints = {run_fingerprint(at[100.0], None, None), run_fingerprint(at[300.0], None, None),
              run_fingerprint(at[100.0], K, None), run_fingerprint(at[100.0], 2 * K, None)}
    assert len(prints) == 4 and run_fingerprint(at[100.0], K, None) == run_fingerprint(at[100.0], K.copy(), None)


def test_the_courant_monitor_keeps_the_largest_and_warns_above_the_limit():
    components = (np.array([0, 1]), np.array([2, 3]))
    monitor = CourantMonitor(dt=0.1, h_min=0.01, components=components)
    monitor.see(0.5, np.array([3.0, 0.0, 4.0, 0.0]))  # speed 5: Courant 50
    monitor.see(1.0, np.array([1.0, 0.0, 0.0, 0.0]))  # Courant 10
    assert monitor.largest == pytest.approx(50.0) and monitor.t == 0.5 and monitor.largest > RESOLVED_COURANT
    assert "reached Courant number 50 (dt · max|v| / h_min) at t = 0.5, above 20" in monitor.warning()
    resolved = CourantMonitor(0.1, 0.01, components)
    resolved.see(0.0, np.array([2.0, 0.0, 0.0, 0.0]))  # Courant 20: at the limit, not above
    assert resolved.warning() is None


def test_fgmres_converges_stops_and_starts_from_a_guess():
    rng = np.random.default_rng(0)
    A = np.eye(30) + 0.5 * rng.standard_normal((30, 30)) / np.sqrt(30)
    b = rng.standard_normal(30)
    exact = np.linalg.solve(A, b)
    x, its, ok = fgmres(lambda v: A @ v, lambda v: np.linalg.solve(A, v), b, 1e-12, 5)  # the exact preconditioner
    assert (its, ok) == (1, True)
    np.testing.assert_allclose(x, exact, rtol=1e-10)
    x, its, ok = fgmres(lambda v: A @ v, lambda v: v, b, 1e-12, 3)
    assert (its, ok) == (3, False) and np.linalg.norm(A @ x - b) < np.linalg.norm(b)
    assert fgmres(lambda v: A @ v, lambda v: v, b, 1e-12, 5, x0=exact)[1:] == (0, True)


def test_step_resolution_reads_the_steps_per_period_off_the_third_differences():
    norm = lambda z: float(np.linalg.norm(z))  # noqa: E731
    for steps in (8.0, 40.0):  # an oscillation, 2π/(ω dt) steps per period, measured to 2 %
        res = StepResolution(norm)
        for t in np.arange(400) * (2 * np.pi / steps):
            res.see(np.array([np.cos(t), np.sin(t)]))
        assert res.steps_per_period() == pytest.approx(steps, rel=0.02)
        assert (res.warning(0.1) is None) == (steps >= RESOLVED_STEPS_PER_PERIOD)
    decay = StepResolution(norm)  # a decaying mode e^{-λt}: 2π/(λ dt) "steps per period" too
    for z in np.exp(-0.05 * np.arange(300)):
        decay.see(np.array([z]))
    assert decay.steps_per_period() == pytest.approx(2 * np.pi / 0.05, rel=0.03)
    few, still = StepResolution(norm), StepResolution(norm)
    for _ in range(3):
        few.see(np.ones(2))
    for _ in range(10):
        still.see(np.ones(2))
    assert np.isnan(few.steps_per_period()) and still.steps_per_period() == np.inf and still.warning(0.1) is None
    whole, first = StepResolution(norm), StepResolution(norm)  # resumed from its sums and last three states
    states = [np.array([np.cos(0.3 * k), np.sin(0.3 * k)]) for k in range(50)]
    for z in states[:20]:
        first.see(z)
    second = StepResolution(norm, first.error_sum, first.size_sum, first.samples)
    for z in (first.older_state(), *states[18:]):
        second.see(z)
    for z in states:
        whole.see(z)
    assert second.local_error() == pytest.approx(whole.local_error(), rel=1e-13)
