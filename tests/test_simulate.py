"""Nonlinear closed-loop simulation on level 0 (and level 1, slow)."""

import warnings

import numpy as np
import pytest

import descriptorlqr as dl
from descriptorlqr import von_karman
from descriptorlqr.closed_loop import decay_rate, run_closed_loop_experiment, shedding_frequency
from descriptorlqr.flows.simulate import (
    SCHEMES,
    ConvectionEvaluator,
    FrozenConvection,
    SimulationError,
    SimulationResult,
    convective_step_limit,
    initial_perturbation,
    simulate,
)

_K0 = {}


def _k0(model):
    """The Bernoulli feedback of a level-0 model (per Re), computed once for the tests that need a stabilising K."""
    if model.Re not in _K0:
        _K0[model.Re] = model.sys.stabilize()
    return _K0[model.Re]


def test_convection_evaluator_matches_assembly(model_factory, rng):
    m = model_factory(300.0)
    z = 0.1 * rng.standard_normal(m.fe.velocity.N)
    ref = m.fe.nonlinear_term(z)
    assert np.abs(ConvectionEvaluator(m.fe.velocity)(z) - ref).max() <= 1e-12 * np.abs(ref).max()


def test_frozen_convection_matches_assembly(model_factory, rng):
    m = model_factory(300.0)
    zstar, v = 0.1 * rng.standard_normal((2, m.fe.velocity.N))
    K, _ = m.fe.convection_matrices(zstar)
    ref = K @ v
    E = FrozenConvection(ConvectionEvaluator(m.fe.velocity), zstar)
    assert np.abs(E(v) - ref).max() <= 1e-12 * np.abs(ref).max()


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
    r = simulate(m, None, T=50.0, dt=0.05, z0=initial_perturbation(m, 1e-2))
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
    r = simulate(m, None, T=80.0, dt=0.01, z0=initial_perturbation(m, 1e-2), scheme="imex")
    omega = shedding_frequency(r)
    print(f"level 1 Re 300: omega {omega:.3f} vs Im λ {im:.3f}")
    assert abs(omega - im) / im < 0.10


@pytest.mark.parametrize("Re", [300.0, 500.0])
def test_riccati_feedback_suppresses_perturbation(model_factory, Re):
    m = model_factory(Re)
    K = m.sys.lqr(lam=2.0, method="radi").K
    K0 = m.sys.stabilize()
    runs = run_closed_loop_experiment(m, {"no feedback": None, "K0": K0, "K": K}, T=30.0, dt=0.05, amplitude=1e-2)
    d = {k: r.decay() for k, r in runs.items()}
    for k, v in d.items():
        print(f"Re {Re:g} {k}: final/peak y {v['y_final_over_peak']:.2e}, state {v['state_final_over_peak']:.2e}, "
              f"decay rate {decay_rate(runs[k]):.3f}")
    assert d["K"]["y_final_over_peak"] < 1e-2
    assert d["K"]["state_final_over_peak"] < 1e-2
    assert d["no feedback"]["state_final_over_peak"] > 0.5  # the uncontrolled perturbation does not decay


@pytest.mark.parametrize("scheme", SCHEMES)
def test_time_step_convergence(model_factory, scheme):
    """Both schemes second order: halving dt divides the change of y(T) by about 4 (amplitude 0.1: N matters)."""
    m = model_factory(500.0)
    z0 = initial_perturbation(m, 1e-1)
    y = {dt: simulate(m, None, T=2.0, dt=dt, z0=z0, scheme=scheme).y[-1] for dt in (0.04, 0.02, 0.01)}
    d1 = np.linalg.norm(y[0.04] - y[0.02])
    d2 = np.linalg.norm(y[0.02] - y[0.01])
    rel = d2 / np.linalg.norm(y[0.01])
    print(f"{scheme}: |y(T; dt) - y(T; dt/2)|: {d1:.2e} -> {d2:.2e} (ratio {d1 / d2:.2f}), relative {rel:.2e}")
    assert 3.0 < d1 / d2 < 5.5  # second order (4 in the limit)
    assert rel < 5e-2


def test_semi_implicit_agrees_with_imex_at_small_dt(model_factory):
    """The schemes differ by O(dt²) in how N is evaluated: at dt = 0.01 the outputs agree to 1e-3."""
    m = model_factory(500.0)
    z0 = initial_perturbation(m, 1e-1)
    runs = {s: simulate(m, None, T=2.0, dt=0.01, z0=z0, scheme=s) for s in SCHEMES}
    diff = np.abs(runs["semi-implicit"].y - runs["imex"].y).max() / np.abs(runs["imex"].y).max()
    print(f"max |y_semi-implicit - y_imex| / max |y| = {diff:.2e}, GMRES {runs['semi-implicit'].meta}")
    assert diff < 1e-3
    assert runs["semi-implicit"].meta["gmres_iterations"] > 0 and "gmres_iterations" not in runs["imex"].meta


def test_semi_implicit_is_stable_beyond_the_imex_limit(model_factory):
    """dt = 0.25, 8x the IMEX limit of level 0, from a strong perturbation: the IMEX run blows up (see below)."""
    m = model_factory(500.0)
    assert convective_step_limit(m) < 0.25 / 8
    z0 = initial_perturbation(m, 5.0)
    # stable, and flagged as not resolving the flow (Courant number about 32); no IMEX-limit warning
    with pytest.warns(RuntimeWarning, match="no longer resolves") as caught:
        r = simulate(m, None, T=20.0, dt=0.25, z0=z0)
    assert not any("exceeds the step" in str(w.message) for w in caught)
    assert np.all(np.isfinite(r.y)) and r.energy.max() < 2 * r.energy[0]
    assert r.meta["refactorisations"] > 0  # the strong perturbation needed new preconditioners
    with pytest.raises(SimulationError), pytest.warns(RuntimeWarning):
        simulate(m, None, T=20.0, dt=0.25, z0=z0, scheme="imex")


def test_state_feedback_is_exactly_implicit(model_factory):
    """u = −K z of the same step to rounding (the control is eliminated in the step matrix), at dt = 0.1."""
    m = model_factory(500.0)
    K = _k0(m)
    z0 = initial_perturbation(m, 1e-1)
    r = simulate(m, K, T=10.0, dt=0.1, z0=z0, observe=lambda t, v, p, dvdt: (v - m.w_full)[m.free])
    z = r.observed
    assert np.abs(r.u[1:] + z[1:] @ K.T).max() < 1e-12 * np.abs(r.u).max()
    free = simulate(m, None, T=10.0, dt=0.1, z0=z0)
    print(f"final/peak state: K0 {r.decay()['state_final_over_peak']:.2e}, none "
          f"{free.decay()['state_final_over_peak']:.2e}")
    assert r.energy[-1] < 0.1 * free.energy[-1]


def test_observe_gets_the_total_pressure(model_factory, tmp_path):
    """A steady run observes p = χ, v = w, v' = 0; a perturbed one satisfies M v' + S v / Re + N(v) − D p ≈ 0."""
    m = model_factory(500.0)
    fe = m.fe
    steady = simulate(m, None, T=0.1, dt=0.05, z0=np.zeros(m.sys.n_v),
                      observe=lambda t, v, p, dvdt: np.concatenate([v, p, dvdt]))
    nv, npr = fe.velocity.N, fe.pressure.N
    assert steady.observed.shape == (3, 2 * nv + npr)
    for row in steady.observed:
        np.testing.assert_allclose(row[nv:nv + npr], m.steady.chi, rtol=0, atol=1e-10 * np.abs(m.steady.chi).max())
        np.testing.assert_allclose(row[:nv], m.w_full, rtol=0, atol=1e-12)
        assert np.abs(row[nv + npr:]).max() < 1e-10
    N = ConvectionEvaluator(fe.velocity)

    def residual(t, v, p, dvdt):
        r = (fe.M @ dvdt + fe.S @ v / m.Re + N(v) - fe.D @ p)[m.free]
        return [np.linalg.norm(r) / np.linalg.norm((fe.M @ dvdt)[m.free])]

    for scheme in SCHEMES:
        run = simulate(m, None, T=0.5, dt=0.005, z0=initial_perturbation(m, 1e-1), observe=residual, scheme=scheme)
        print(f"{scheme}: relative momentum residual {run.observed[:, 0].max():.1e}")
        assert run.observed[:, 0].max() < 1e-3
    back = SimulationResult.load(run.save(tmp_path / "run.npz"))
    assert np.array_equal(back.observed, run.observed)
    assert SimulationResult.load(simulate(m, None, T=0.1, dt=0.05).save(tmp_path / "b.npz")).observed.shape == (3, 0)


@pytest.mark.parametrize("scheme, dt", [("semi-implicit", 0.02), ("imex", 0.01)])
def test_checkpoint_resume_matches_direct_run(model_factory, tmp_path, scheme, dt):
    """The IMEX scheme keeps no GMRES guesses: its checkpoint used to fail to write them."""
    m = model_factory(500.0)
    K = _k0(m)
    every = int(round(1.0 / dt)) // 2
    direct = simulate(m, K, T=2.0, dt=dt, record_every=5, scheme=scheme)
    ck = tmp_path / "ck.npz"
    simulate(m, K, T=1.0, dt=dt, checkpoint=ck, checkpoint_every=every, record_every=5, scheme=scheme)
    resumed = simulate(m, K, T=2.0, dt=dt, checkpoint=ck, checkpoint_every=every, record_every=5, scheme=scheme)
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


def test_a_run_that_no_longer_resolves_its_flow_warns(model_factory):
    """A finite run whose Courant number exceeds RESOLVED_COURANT is flagged, a resolved one is not."""
    from descriptorlqr.flows.simulate import RESOLVED_COURANT, initial_perturbation, shortest_edge

    m = model_factory(60.0)
    quiet = simulate(m, None, T=0.1, dt=0.01, progress=False)
    assert 0 < quiet.meta["max_courant"] < RESOLVED_COURANT
    z0 = initial_perturbation(m, 200.0)  # a bump 200 times the mean inflow: max|v| about that
    dt = 5 * RESOLVED_COURANT * shortest_edge(m) / 200.0  # a Courant number of about 5x the limit
    with pytest.warns(RuntimeWarning, match="Courant number .* no longer resolves"):
        loud = simulate(m, None, T=2 * dt, dt=dt, z0=z0, progress=False)
    assert loud.meta["max_courant"] > RESOLVED_COURANT


def test_a_step_that_does_not_resolve_the_shedding_is_flagged_and_T_is_exact(model_factory):
    """Level 0, Re 300: at dt 0.25 (7.6 steps per shedding period) BDF2 turns the growing shedding
    into a decaying one at 18 % lower frequency (benchmarks/simulate_resolution.py); that run warns."""
    m = model_factory(300.0)
    with pytest.warns(RuntimeWarning, match="dt = 0.25 does not resolve the flow's dynamics: about [0-9.]+ steps per"):
        coarse = simulate(m, None, T=5.0, dt=0.25, progress=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a resolved run does not warn
        fine = simulate(m, None, T=1.0, dt=0.02, progress=False)
    assert coarse.meta["steps_per_period"] < 10 < 40 < fine.meta["steps_per_period"]
    assert fine.meta["local_error"] < 1e-3 < coarse.meta["local_error"]
    short = simulate(m, None, T=0.05, progress=False)  # the default 0.02 shortened to 0.05 / 3
    assert short.t[-1] == pytest.approx(0.05, abs=1e-15) and short.meta["dt"] == pytest.approx(0.05 / 3)


def test_bad_arguments(model_factory, tmp_path):
    m = model_factory(500.0)
    with pytest.raises(ValueError, match="dt"):
        simulate(m, None, T=1.0, dt=0.0)
    with pytest.raises(ValueError, match="K must have shape"):
        simulate(m, np.zeros((3, 3)), T=1.0, dt=0.01)
    with pytest.raises(ValueError, match="scheme must be one of 'semi-implicit', 'imex', got 'implicit'"):
        simulate(m, None, T=1.0, dt=0.01, scheme="implicit")
    with pytest.raises(ValueError, match="observe must be callable"):
        simulate(m, None, T=1.0, dt=0.01, observe=[1.0])
    # each refused by name before any work (they used to fail inside numpy or run without a step)
    with pytest.raises(dl.ControlArgument, match="dt must be a number, got '0.01'"):
        simulate(m, None, T=1.0, dt="0.01")
    with pytest.raises(ValueError, match="T = 0.004 is 0.4 steps of dt = 0.01, not a whole number: the run would end "
                                         "at 0.01; give a T that is a multiple of dt, or leave dt unset"):
        simulate(m, None, T=0.004, dt=0.01)
    with pytest.raises(ValueError, match="T = 0.015 is 1.5 steps of dt = 0.01, not a whole number: the run would end "
                                         "at 0.02"):
        simulate(m, None, T=0.015, dt=0.01)
    with pytest.raises(dl.ControlArgument, match="checkpoint_every must be"):
        simulate(m, None, T=1.0, dt=0.01, checkpoint_every=0)
    with pytest.raises(dl.ControlDimension, match=f"z0 must be a vector of the {m.free.size} free velocities"):
        simulate(m, None, T=1.0, dt=0.01, z0=np.zeros(3))
    with pytest.raises(dl.ControlArgument, match="z0 has non-finite entries"):
        simulate(m, None, T=1.0, dt=0.01, z0=np.full(m.free.size, np.nan))
    ck = tmp_path / "run.npz"
    simulate(m, None, T=0.02, dt=0.01, checkpoint=ck, checkpoint_every=1)
    with pytest.raises(dl.ControlArgument, match=r"run\.npz was written by another run \(its model or feedback"):
        simulate(m, np.zeros((m.sys.ninputs, m.free.size)), T=0.04, dt=0.01, checkpoint=ck)  # resumed it before
    K = np.zeros((m.sys.ninputs, m.free.size))
    K[0, 0] = np.nan
    with pytest.raises(dl.ControlArgument, match="K has non-finite entries"):
        simulate(m, K, T=1.0, dt=0.01)


def test_demo_pipeline_on_level0(tmp_path):
    """The demo (report, figures, GIF) end to end on the coarse mesh."""
    from descriptorlqr.cli import main

    rc = main(["demo", "--level", "0", "--re", "500", "--T", "20", "--out", str(tmp_path)])
    assert rc == 0
    report = (tmp_path / "report.md").read_text()
    assert "final relative Riccati residual" in report
    for name in ("outputs.png", "snapshots.png", "newton.png", "spectrum.png", "controlled.gif", "K.mtx"):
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
