"""ParaView files: the P2 mesh carries the velocity DOFs exactly, and meshio reads back what was written."""

import meshio
import numpy as np
import pytest

import descriptorlqr as dl
from descriptorlqr.flows.export import p2_mesh, write_fields, write_model, write_time_series
from descriptorlqr.flows.simulate import simulate


@pytest.fixture(scope="module")
def model():
    return dl.von_karman(level=0, Re=60)


def test_the_p2_points_are_the_velocity_dofs_and_the_cells_are_vtk_quadratic_triangles(model):
    points, cells = p2_mesh(model)
    vb = model.fe.velocity
    dofs = np.concatenate([vb.nodal_dofs[0], vb.facet_dofs[0]])
    assert np.allclose(points[:, :2], vb.doflocs[:, dofs].T, rtol=0, atol=1e-15) and not points[:, 2].any()
    # VTK triangle6: nodes 3, 4, 5 are the midpoints of the edges 01, 12, 20
    for mid, (a, b) in zip((3, 4, 5), ((0, 1), (1, 2), (2, 0)), strict=True):
        assert np.allclose(points[cells[:, mid]], 0.5 * (points[cells[:, a]] + points[cells[:, b]]), atol=1e-14)
    # counter-clockwise, as skfem's meshes are: positive areas
    e1, e2 = points[cells[:, 1]] - points[cells[:, 0]], points[cells[:, 2]] - points[cells[:, 0]]
    assert np.all(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0)


def test_the_steady_state_reads_back_exactly_with_the_right_physics(model, tmp_path):
    path = write_fields(tmp_path / "steady.vtu", model, {"w": model.w_full}, {"pressure": model.steady.chi})
    back = meshio.read(path)
    assert back.cells_dict.keys() == {"triangle6"}
    vb = model.fe.velocity
    w = back.point_data["w"]
    for c in range(2):
        assert np.array_equal(w[:, c], model.w_full[np.concatenate([vb.nodal_dofs[c], vb.facet_dofs[c]])])
    assert np.allclose(back.point_data["w_magnitude"], np.hypot(w[:, 0], w[:, 1]))
    # the parabolic inflow (4 (1 − y) y, 0) at x = 0, at its P2 nodes
    inflow = np.isclose(back.points[:, 0], 0.0)
    y = back.points[inflow, 1]
    assert inflow.sum() >= 5 and np.allclose(w[inflow, 0], 4 * (1 - y) * y, rtol=0, atol=1e-12)
    assert not w[inflow, 1].any()
    # P1 pressure: at the vertices as given, at the midpoints the mean of the edge's ends
    p = back.point_data["pressure"]
    nv = vb.nodal_dofs.shape[1]
    assert np.array_equal(p[:nv], model.steady.chi[model.fe.pressure.nodal_dofs[0]])
    assert np.allclose(p[nv:], p[:nv][model.fe.mesh.facets].mean(axis=0))


def test_eigenvectors_are_written_as_real_and_imaginary_parts(model, tmp_path):
    steady, modes = write_model(tmp_path, model, unstable=2)
    back = meshio.read(modes)
    names = sorted(k for k in back.point_data if not k.endswith("magnitude"))
    assert len(names) == 4 and names[0].startswith("mode0_") and names[0].endswith("_imag")
    lam, V = model.sys.eigs(k=2, sigma=model.eig_shift, vectors=True)
    j = int(np.argmax(lam.real))
    full = model.full_velocity(V[:, j].real)
    vb = model.fe.velocity
    assert np.array_equal(back.point_data[names[1]][:, 1],  # mode0_..._real, vertical component
                          full[np.concatenate([vb.nodal_dofs[1], vb.facet_dofs[1]])])
    assert meshio.read(steady).point_data["w"].shape == (back.points.shape[0], 3)


def test_a_simulation_becomes_an_xdmf_time_series(model, tmp_path):
    run = simulate(model, T=0.05, dt=0.01, snapshot_times=[0.01, 0.03, 0.05])
    path = write_time_series(tmp_path / "run.xdmf", model, run)
    assert path.with_suffix(".h5").exists()
    vb = model.fe.velocity
    with meshio.xdmf.TimeSeriesReader(path) as series:
        points, cells = series.read_points_cells()
        assert points.shape[0] == vb.N // 2 and cells[0].type == "triangle6"
        for k, t in enumerate([0.01, 0.03, 0.05]):
            time, data, _ = series.read_data(k)
            assert time == pytest.approx(t)
            v = run.snapshots[t]
            assert np.array_equal(data["velocity"][:, 0], v[np.concatenate([vb.nodal_dofs[0], vb.facet_dofs[0]])])
            assert np.allclose(data["perturbation"] + meshio.read(write_fields(
                tmp_path / "w.vtu", model, {"w": model.w_full})).point_data["w"], data["velocity"])


def test_bad_export_arguments_are_named(model, tmp_path):
    with pytest.raises(dl.ControlArgument, match="path must name a .vtu file"):
        write_fields(tmp_path / "steady.vtk", model, {"w": model.w_full})
    with pytest.raises(dl.ControlDimension, match="a velocity field has"):
        write_fields(tmp_path / "steady.vtu", model, {"w": model.w_full[:-1]})
    with pytest.raises(dl.ControlArgument, match="no snapshots"):
        write_time_series(tmp_path / "run.xdmf", model, simulate(model, T=0.02, dt=0.01))
    with pytest.raises(dl.ControlArgument, match="unstable must be a positive integer"):
        write_model(tmp_path, model, unstable=0)
