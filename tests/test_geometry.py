import numpy as np
import pytest

from descriptorlqr import ControlArgument
from descriptorlqr.flows.geometry import PAPER_TABLE1, channel_source, geometry_for_level
from descriptorlqr.flows.mesh import mesh_from_gmsh
from descriptorlqr.flows.taylor_hood import TaylorHood

DIRICHLET = ("inflow", "walls", "obstacle")


def build_mesh(geom):
    return mesh_from_gmsh(channel_source(geom)).mesh


def _counts(level):
    fe = TaylorHood.assemble(build_mesh(geometry_for_level(level)))
    dirichlet = np.unique(fe.velocity.get_dofs(list(DIRICHLET)).all())
    return fe.velocity.N - dirichlet.size, fe.pressure.N


def _check_level(level):
    n_v, n_p = _counts(level)
    pv, pp = PAPER_TABLE1[level]
    print(f"level {level}: n_v={n_v} (paper {pv}, ratio {n_v / pv:.3f}), n_p={n_p} (paper {pp}, ratio {n_p / pp:.3f})")
    assert abs(n_v / pv - 1) <= 0.25
    assert abs(n_p / pp - 1) <= 0.25


@pytest.mark.parametrize("level", [1, 2, 3])
def test_levels_match_table1(level):
    _check_level(level)


@pytest.mark.slow
@pytest.mark.parametrize("level", [4, 5, 6])
def test_large_levels_match_table1(level):
    _check_level(level)


def test_level0_is_small_and_tagged():
    mesh = build_mesh(geometry_for_level(0))
    fe = TaylorHood.assemble(mesh)
    dirichlet = np.unique(fe.velocity.get_dofs(list(DIRICHLET)).all())
    n_states = fe.velocity.N - dirichlet.size - fe.pressure.N
    assert n_states <= 1000
    for name in ("inflow", "outflow", "walls", "obstacle", "feed1", "feed2"):
        assert mesh.boundaries[name].size > 0, name


def test_feed_profiles_are_parabolic_normal_and_symmetric():
    geom = geometry_for_level(1)
    a, b = geom.semi_axes
    th = np.radians(np.linspace(30, 60, 31))
    x = np.vstack([1 + a * np.cos(th), 0.5 + b * np.sin(th)])
    q1 = geom.feed_profile(x, 0)
    xm = x.copy()
    xm[1] = 1 - xm[1]
    q2 = geom.feed_profile(xm, 1)
    mag = np.hypot(*q1)
    assert mag[0] == pytest.approx(0, abs=1e-12) and mag[-1] == pytest.approx(0, abs=1e-12)
    assert mag.max() == pytest.approx(1.0, abs=1e-3)
    # outward normal of the ellipse, pointing into the fluid
    n = np.vstack([(x[0] - 1) / a**2, (x[1] - 0.5) / b**2])
    cosang = np.sum(q1 * n, 0)[1:-1] / (mag[1:-1] * np.hypot(*n)[1:-1])
    np.testing.assert_allclose(cosang, 1.0, atol=1e-12)
    np.testing.assert_allclose(q2[0], q1[0], atol=1e-12)
    np.testing.assert_allclose(q2[1], -q1[1], atol=1e-12)


def test_bad_geometry_parameters():
    with pytest.raises(ValueError, match="feed_angles"):
        geometry_for_level(1, feed_angles=(60, 30))
    with pytest.raises(ValueError, match="level"):
        geometry_for_level(9)
    with pytest.raises(ControlArgument, match="wingspan"):
        geometry_for_level(1, wingspan=3)
