"""The generic flow-model builder on a user's .geo file, its checks, and the DFG cylinder."""

from pathlib import Path

import numpy as np
import pytest

from descriptorlqr import ControlArgument, FlowSetup, Parabolic, build_flow_model, cylinder
from descriptorlqr.flows.cylinder import DFG_REFERENCE
from descriptorlqr.flows.mesh import mesh_from_gmsh

SLOT = Path(__file__).resolve().parents[1] / "examples" / "geometries" / "slot_channel.geo"


def _slot_setup(**changes):
    base = dict(source=SLOT, inflow={"inflow": Parabolic(1.0)}, walls=("walls",), controls={"slot": Parabolic()},
                outflow=("outflow",), probes="probes", name="slot channel")
    base.update(changes)
    return FlowSetup(**base)


@pytest.fixture(scope="module")
def slot_model():
    return build_flow_model(_slot_setup(), 50.0)


def test_geo_file_gives_poiseuille_flow_exactly(slot_model):
    """P2-P1 holds the parabolic profile and the linear pressure exactly: the steady flow is Poiseuille."""
    m = slot_model
    x, y = m.fe.velocity.doflocs
    ux, uy = m.fe.components
    np.testing.assert_allclose(m.w_full[ux], 4 * y[ux] * (1 - y[ux]), atol=1e-10)
    np.testing.assert_allclose(m.w_full[uy], 0.0, atol=1e-10)
    px = m.fe.pressure.doflocs[0]
    # do-nothing outflow at x = 3, dp/dx = -8 ν U / H² with ν = 1/Re
    np.testing.assert_allclose(m.steady.chi, 8 / 50.0 * (3 - px), atol=1e-9)
    assert m.viscosity == 1 / 50.0 and (m.sys.noutputs, m.sys.ninputs) == (1, 1)


def test_geo_file_control_profile_and_lifting(slot_model):
    m = slot_model
    q = m.feed[:, 0]
    x, y = m.fe.velocity.doflocs
    on = np.flatnonzero(q)
    # the slot (1, 1.2) on y = 0 blows upward, 4 s (1 - s) with s = (x - 1) / 0.2
    assert set(np.round(y[on], 12)) == {0.0} and np.all(q[on] > 0)
    s = (x[on] - 1.0) / 0.2
    np.testing.assert_allclose(q[on], 4 * s * (1 - s), atol=1e-12)
    assert np.isin(on, m.fe.components[1]).all()
    # B is the Leray projection of the lifting's action: nonzero, and Πᵀ-consistent (Gᵀ B-solution = 0)
    assert np.linalg.norm(m.sys.B) > 0 and np.abs(m.sys.G.T @ m.sys.project_velocity(m.lifting)).max() < 1e-10


def test_msh_file_and_python_function_give_the_same_mesh(tmp_path, write_msh):
    write_msh(SLOT, tmp_path / "slot.msh")
    from_geo, from_msh = mesh_from_gmsh(SLOT), mesh_from_gmsh(tmp_path / "slot.msh")
    assert from_geo.mesh.t.shape == from_msh.mesh.t.shape
    np.testing.assert_allclose(from_geo.mesh.p, from_msh.mesh.p, atol=1e-12)
    sizes = [{k: v.size for k, v in gm.mesh.boundaries.items()} for gm in (from_geo, from_msh)]
    assert sizes[0] == sizes[1]
    np.testing.assert_allclose(from_msh.points["probes"], [[2.0, 0.5]])


def test_setup_errors_name_the_group(tmp_path):
    with pytest.raises(ControlArgument, match="'jet' is not a 1D physical group.*'slot'"):
        build_flow_model(_slot_setup(controls={"jet": Parabolic()}), 50.0)
    with pytest.raises(ControlArgument, match="boundary edges belong to no inflow, wall, control or outflow"):
        build_flow_model(_slot_setup(outflow=()), 50.0)
    with pytest.raises(ControlArgument, match="probes: 'wake' is not a 0D physical group"):
        build_flow_model(_slot_setup(probes="wake"), 50.0)
    with pytest.raises(ValueError, match="not a mesh vertex"):
        build_flow_model(_slot_setup(probes=np.array([[2.0, 0.4321]])), 50.0)
    with pytest.raises(ControlArgument, match="controls\\['slot'\\] must be a function"):
        _slot_setup(controls={"slot": 1.0})
    with pytest.raises(ControlArgument, match="reference_length"):
        _slot_setup(reference_length=-1.0)
    with pytest.raises(ControlArgument, match="must be a .geo or .msh file"):
        mesh_from_gmsh(tmp_path / "slot.stl")
    with pytest.raises(ControlArgument, match="no such file"):
        mesh_from_gmsh(tmp_path / "missing.geo")
    with pytest.raises(ValueError, match="Re must be positive"):
        build_flow_model(_slot_setup(), -1.0)


def test_profile_function_of_the_wrong_shape_is_refused():
    with pytest.raises(ControlArgument, match="profile of 'inflow' must return an array of shape"):
        build_flow_model(_slot_setup(inflow={"inflow": lambda x: x[0]}), 50.0)


@pytest.fixture(scope="module")
def dfg_level0():
    return cylinder(level=0, Re=20)


def test_dfg_2d1_on_level0_within_half_a_percent(dfg_level0):
    """Level 0 (8038 velocity unknowns): drag, lift and Δp of case 2D-1 near the reference intervals."""
    cd, cl = dfg_level0.forces()
    dp = dfg_level0.pressure_difference()
    ref = DFG_REFERENCE["2D-1"]
    print(f"level 0: cD={cd:.5f} cL={cl:.6f} dp={dp:.5f}")
    assert cd == pytest.approx(np.mean(ref["drag_coefficient"]), rel=5e-3)
    assert cl == pytest.approx(np.mean(ref["lift_coefficient"]), rel=3e-2)
    assert dp == pytest.approx(np.mean(ref["pressure_difference"]), rel=2e-3)


def test_dfg_units_and_controls(dfg_level0):
    m = dfg_level0
    assert m.viscosity == 1e-3 and m.velocity_scale == pytest.approx(0.2)
    ux = m.fe.components[0]
    inflow = np.unique(m.fe.velocity.get_dofs("inflow").all())
    assert m.w_full[np.intersect1d(inflow, ux)].max() == pytest.approx(0.3, rel=1e-3)  # U_max = 1.5 U
    uy = m.fe.components[1]
    top, bottom = (m.feed[np.intersect1d(np.flatnonzero(m.feed[:, i]), uy), i].sum() for i in (0, 1))
    assert top > 0 > bottom  # the top jet blows upward (out of the cylinder), the bottom one downward
    assert (m.sys.noutputs, m.sys.ninputs) == (7, 2)


@pytest.mark.slow
def test_dfg_2d1_level2_inside_the_published_intervals():
    m = cylinder(level=2, Re=20)
    cd, cl = m.forces()
    dp = m.pressure_difference()
    ref = DFG_REFERENCE["2D-1"]
    print(f"level 2: n_v={m.sys.n_v} cD={cd:.5f} cL={cl:.6f} dp={dp:.5f}")
    assert ref["drag_coefficient"][0] <= cd <= ref["drag_coefficient"][1]
    assert ref["lift_coefficient"][0] <= cl <= ref["lift_coefficient"][1]
    assert ref["pressure_difference"][0] <= dp <= ref["pressure_difference"][1]


def test_force_observer_of_a_steady_run_gives_the_steady_forces(dfg_level0):
    """From z0 = 0 the flow stays steady: the volume formula with the time derivative returns the steady values."""
    from descriptorlqr.flows.simulate import simulate

    m = dfg_level0
    run = simulate(m, None, T=0.02, z0=np.zeros(m.sys.n_v), observe=m.force_observer(), record_every=1)
    cd, cl = m.forces()
    np.testing.assert_allclose(run.observed[:, 0], cd, rtol=1e-9)
    np.testing.assert_allclose(run.observed[:, 1], cl, rtol=1e-6)
    np.testing.assert_allclose(run.observed[:, 2], m.pressure_difference(), rtol=1e-9)
    assert run.meta["dt"] == pytest.approx(0.005)  # the cylinder's time unit: 0.25 of the vortex street's


def test_cylinder_perturbation_sits_in_the_wake(dfg_level0):
    from descriptorlqr.flows.simulate import initial_perturbation

    m = dfg_level0
    z0 = initial_perturbation(m, 1e-2)
    locs = m.fe.velocity.doflocs[:, m.free]
    peak = locs[:, np.argmax(np.abs(z0))]
    assert 0.25 < peak[0] < 0.45 and 0.1 < peak[1] < 0.3  # behind the cylinder (centre 0.2, 0.2)


@pytest.mark.slow
def test_cylinder_re100_one_unstable_pair_and_lqr_stops_the_shedding():
    """Level 0 at Re 100: one unstable pair near 2.46 ± 17.25i; the Riccati K (λ = 1) damps the nonlinear flow."""
    from descriptorlqr.flows.simulate import initial_perturbation, simulate

    m = cylinder(level=0, Re=100)
    lam = m.sys.eigs(k=4, sigma=m.eig_shift)
    unstable = lam[lam.real > 0]
    assert unstable.size == 1 and 2.2 < unstable[0].real < 2.7 and 16.8 < abs(unstable[0].imag) < 17.7
    res = m.sys.lqr(lam=1.0, method="radi")
    assert res.history.converged and res.E.real.max() < 0
    z0 = initial_perturbation(m, 1e-2)
    controlled = simulate(m, res.K, T=3.0, z0=z0)
    free = simulate(m, None, T=3.0, z0=z0)
    print(f"final/peak |y|: controlled {controlled.decay()['y_final_over_peak']:.2e}, "
          f"uncontrolled {free.decay()['y_final_over_peak']:.2e}")
    assert controlled.decay()["y_final_over_peak"] < 1e-2 < free.decay()["y_final_over_peak"]
