"""A 3D flow through the same builder: a duct on tetrahedra, its steady state, B, C and a certified LQR."""

import gmsh
import numpy as np
import pytest

from descriptorlqr.errors import ControlArgument
from descriptorlqr.flows.builder import FlowSetup, Parabolic, build_flow_model

PROBES = ((1.2, 0.5, 0.5), (1.5, 0.5, 0.5), (1.8, 0.5, 0.5))


def _duct():
    """The box (0, 2) × (0, 1) × (0, 1): inflow x = 0, outflow x = 2, a blowing floor z = 0, walls, three probes."""
    occ = gmsh.model.occ
    occ.addBox(0, 0, 0, 2, 1, 1)
    probes = [occ.addPoint(*p) for p in PROBES]
    occ.synchronize()
    centres = {tag: gmsh.model.occ.getCenterOfMass(2, tag) for _, tag in gmsh.model.getEntities(2)}

    def face(axis, value):
        return [tag for tag, c in centres.items() if abs(c[axis] - value) < 1e-9]

    gmsh.model.addPhysicalGroup(2, face(0, 0.0), name="inflow")
    gmsh.model.addPhysicalGroup(2, face(0, 2.0), name="outflow")
    gmsh.model.addPhysicalGroup(2, face(2, 0.0), name="floor")
    gmsh.model.addPhysicalGroup(2, face(1, 0.0) + face(1, 1.0) + face(2, 1.0), name="walls")
    gmsh.model.mesh.embed(0, probes, 3, 1)
    gmsh.model.addPhysicalGroup(0, probes, name="probes")
    gmsh.model.addPhysicalGroup(3, [1], name="fluid")
    gmsh.option.setNumber("Mesh.MeshSizeMax", 0.25)


def _inflow(x):
    """Duct inflow 16 y z (1 − y)(1 − z) along x (vanishing on the walls)."""
    y, z = x[1], x[2]
    return np.vstack([16.0 * y * (1.0 - y) * z * (1.0 - z), 0.0 * y, 0.0 * y])


def _floor(x):
    """Blowing through the floor, vanishing on its edges."""
    return np.vstack([0.0 * x[0], 0.0 * x[0], 4.0 * x[0] * (2.0 - x[0]) * x[1] * (1.0 - x[1])])


def _setup(**changes):
    base = dict(inflow={"inflow": _inflow}, walls=("walls",), controls={"floor": _floor}, outflow=("outflow",),
                probes="probes", probe_component=2, name="duct")
    return FlowSetup(_duct, **{**base, **changes})


@pytest.fixture(scope="module")
def duct():
    return build_flow_model(_setup(), 20.0)


def test_the_3d_duct_builds_a_divergence_free_steady_state_and_its_system(duct):
    m = duct
    print(m.summary(), {k: round(v, 2) for k, v in m.timings.items()})
    assert m.fe.dim == 3 and m.fe.mesh.t.shape[0] == 4
    assert m.steady.residual < 1e-10 and np.abs(m.fe.D.T @ m.steady.w).max() < 1e-12
    # the inflow profile is on the inflow DOFs, the floor's control profile in the feed
    X = m.fe.velocity.doflocs
    inflow_x = np.intersect1d(m.fe.velocity.get_dofs("inflow").all(), m.fe.components[0])
    assert np.allclose(m.steady.w[inflow_x], _inflow(X[:, inflow_x])[0])
    assert m.feed[:, 0].max() > 0 and np.abs(m.feed[m.fe.components[0], 0]).max() == 0.0
    # C reads the vertical velocity at the three probe vertices
    assert m.sys.C.shape == (3, m.sys.n_v) and np.all(np.count_nonzero(m.sys.C, axis=1) == 1)
    z = np.isin(m.free, m.fe.components[2])
    assert np.all(z[np.argmax(np.abs(m.sys.C), axis=1)])
    assert np.linalg.norm(m.sys.B) > 0 and m.sys.n_v - m.sys.n_p > 0


def test_lqr_of_the_3d_flow_is_certified_and_stabilising(duct):
    res = duct.sys.lqr(lam=1.0)
    print(f"3D duct LQR: certified {res.history.certified_residual:.1e}, closed loop {res.E[:2]}")
    assert res.history.converged and res.history.certified_residual < 1e-10
    assert res.E.real.max() < 0


def test_3d_setups_are_refused_where_they_mean_2d():
    with pytest.raises(ControlArgument, match="Parabolic profile of 'floor' is defined along a curve"):
        build_flow_model(_setup(controls={"floor": Parabolic()}), 20.0)
    with pytest.raises(ControlArgument, match=r"must return an array of shape \(3, n\)"):
        build_flow_model(_setup(inflow={"inflow": lambda x: x[:2]}), 20.0)
