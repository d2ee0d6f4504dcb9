"""Nonlinear closed-loop simulation on level 0 (and level 1, slow)."""

import numpy as np
import pytest

from descriptorlqr import von_karman
from descriptorlqr.closed_loop import decay_rate, run_closed_loop_experiment, shedding_frequency
from descriptorlqr.flows.simulate import (
    ConvectionEvaluator,
    SimulationError,
    SimulationResult,
    initial_perturbation,
    simulate,
)


def test_convection_evaluator_matches_assembly(model_factory, rng):
    m = model_factory(300.0)
    z = 0.1 * rng.standard_normal(m.fe.velocity.N)
    ref = m.fe.nonlinear_term(z)
    assert np.abs(ConvectionEvaluator(m.fe.velocity)(z) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_initial_perturbation_is_divergence_free(model_factory):
    m = model_factory(300.0)
    z0 = initial_perturbation(m, amplitude=1e-2)
    assert np.abs(m.sys.G.T @ z0).max() < 1e-12
    assert 1e-4 < np.abs(z0).max() < 2e-2


def test_uncontrolled_shedding_frequency_level0(model_factory):
    """Re = 500 on level 0 (Re = 300 grows too slowly there: Re λ = 0.022); Re = 300 on level 1 is slow."""
    m = model_factory(500.0)
    lam = m.sys.eigs(k=4, sigma=0.5 + 3j)
    im = abs(lam[0].imag)
    r = simulate(m, None, T=50.0, dt=0.01, z0=initial_perturbation(m, 1e-2))
    ny = np.linalg.norm(r.y, axis=1)
    omega = shedding_frequency(r)
    print(f"level 0 Re 500: saturated ‖y‖ ~ {ny[-500:].max():.3f}, omega {omega:.3f} vs Im λ {im:.3f}")
    assert ny[-500:].max() > 100 * ny[0]  # grew and saturated
    assert ny[-500:].max() < 10.0
    assert abs(omega - im) / im < 0.10


@pytest.mark.slow
def test_uncontrolled_shedding_frequency_level1_re300():
    m = von_karman(level=1, Re=300.0)
    im = abs(m.sys.eigs(k=4, sigma=0.5 + 3j)[0].imag)
    r = simulate(m, None, T=80.0, dt=0.01, z0=initial_perturbation(m, 1e-2))
    omega = shedding_frequency(r)
    print(f"level 1 Re 300: omega {omega:.3f} vs Im λ {im:.3f}")
    assert abs(omega - im) / im < 0.10


@pytest.mark.parametrize("Re", [300.0, 500.0])
def test_riccati_feedback_suppresses_perturbation(model_factory, Re):
    m = model_factory(Re)
    K = m.sys.lqr(lam=2.0, method="radi").K
    K0 = m.sys.stabilize()
    runs = run_closed_loop_experiment(m, {"no feedback": None, "K0": K0, "K": K}, T=30.0, dt=0.01, amplitude=1e-2)
    d = {k: r.decay() for k, r in runs.items()}
    for k, v in d.items():
        print(f"Re {Re:g} {k}: final/peak y {v['y_final_over_peak']:.2e}, state {v['state_final_over_peak']:.2e}, "
              f"decay rate {decay_rate(runs[k]):.3f}")
    assert d["K"]["y_final_over_peak"] < 1e-2
    assert d["K"]["state_final_over_peak"] < 1e-2
    assert d["no feedback"]["state_final_over_peak"] > 0.5  # the uncontrolled perturbation does not decay


def test_time_step_convergence(model_factory):
    m = model_factory(500.0)
    z0 = initial_perturbation(m, 1e-2)
    y = {dt: simulate(m, None, T=4.0, dt=dt, z0=z0).y[-1] for dt in (0.02, 0.01, 0.005)}
    d1 = np.linalg.norm(y[0.02] - y[0.01])
    d2 = np.linalg.norm(y[0.01] - y[0.005])
    rel = d2 / np.linalg.norm(y[0.005])
    print(f"|y(T; dt) - y(T; dt/2)|: {d1:.2e} -> {d2:.2e} (ratio {d1 / d2:.2f}), relative {rel:.2e}")
    assert d1 / d2 > 3.0  # second order
    assert rel < 1e-2  # halving dt = 0.01 changes y(T) by less than 1 %


def test_checkpoint_resume_matches_direct_run(model_factory, tmp_path):
    m = model_factory(500.0)
    K = m.sys.stabilize()
    direct = simulate(m, K, T=2.0, dt=0.02, record_every=5)
    ck = tmp_path / "ck.npz"
    simulate(m, K, T=1.0, dt=0.02, checkpoint=ck, checkpoint_every=50, record_every=5)
    resumed = simulate(m, K, T=2.0, dt=0.02, checkpoint=ck, checkpoint_every=50, record_every=5)
    np.testing.assert_allclose(resumed.y[-1], direct.y[-1], rtol=1e-10, atol=1e-16)
    assert len(resumed.t) == len(direct.t)


def test_save_load_round_trip(model_factory, tmp_path):
    m = model_factory(500.0)
    r = simulate(m, None, T=0.2, dt=0.02, snapshot_times=[0.1])
    back = SimulationResult.load(r.save(tmp_path / "run.npz"))
    assert np.array_equal(back.y, r.y) and back.meta["dt"] == 0.02
    assert np.array_equal(back.snapshots[0.1], r.snapshots[0.1])


def test_blow_up_is_reported_with_time(model_factory):
    m = model_factory(500.0)
    with pytest.raises(SimulationError, match=r"non-finite at t ="), \
            pytest.warns(RuntimeWarning, match="exceeds the step that resolves the convection"):
        simulate(m, None, T=50.0, dt=0.25, z0=initial_perturbation(m, 5.0), scheme="imex")


def test_bad_arguments(model_factory):
    m = model_factory(500.0)
    with pytest.raises(ValueError, match="dt"):
        simulate(m, None, T=1.0, dt=0.0)
    with pytest.raises(ValueError, match="K must have shape"):
        simulate(m, np.zeros((3, 3)), T=1.0, dt=0.01)


def test_demo_pipeline_on_level0(tmp_path):
    """The demo (report, figures, GIF) end to end on the coarse mesh."""
    from descriptorlqr.cli import main

    rc = main(["demo", "--level", "0", "--re", "500", "--T", "20", "--out", str(tmp_path)])
    assert rc == 0
    report = (tmp_path / "report.md").read_text()
    assert "final relative Riccati residual" in report
    for name in ("outputs.png", "snapshots_t25.png", "newton.png", "spectrum.png", "controlled.gif", "K.mtx"):
        assert (tmp_path / name).exists(), name
    import json

    numbers = json.loads((tmp_path / "numbers.json").read_text())
    assert numbers["final_residual"] < 1e-10 and numbers["certified_residual"] < 1e-10
    assert numbers["runs"]["K"]["y_final_over_peak"] < 1e-2
    import meshio

    assert numbers["paraview_files"] == ["paraview/steady.vtu", "paraview/eigenvectors.vtu",
                                         "paraview/snapshots_t20.vtu", "paraview/controlled.xdmf"]
    fields = meshio.read(tmp_path / "paraview" / "snapshots_t20.vtu").point_data
    assert {"no_feedback", "K0", "K"} <= set(fields)
    # the controlled flow at t = 20 is closer to the steady state than the uncontrolled one
    steady = meshio.read(tmp_path / "paraview" / "steady.vtu").point_data["w"]
    assert np.abs(fields["K"] - steady).max() < np.abs(fields["no_feedback"] - steady).max()
