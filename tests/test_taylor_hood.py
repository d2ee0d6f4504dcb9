"""Taylor–Hood P2–P1 on triangles and tetrahedra: the same forms reproduce a Poiseuille flow exactly."""

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from skfem import MeshQuad, MeshTet, MeshTri

from descriptorlqr.flows.taylor_hood import TaylorHood


def _stokes_with_dirichlet_data(fe: TaylorHood, u: np.ndarray, nu: float):
    """Solve ``ν S z − D p = 0``, ``Dᵀ z = 0`` with ``z = u`` on the boundary, the mean pressure zero."""
    bnd = fe.velocity.get_dofs().all()
    free = np.setdiff1d(np.arange(fe.velocity.N), bnd)
    A = (nu * fe.S).tocsr()
    n_p = fe.D.shape[1]
    saddle = sp.bmat([[A[free][:, free], -fe.D[free], None],
                      [-fe.D[free].T, None, np.ones((n_p, 1))],
                      [None, np.ones((1, n_p)), None]], format="csc")
    rhs = np.concatenate([-(A[free][:, bnd] @ u[bnd]), fe.D[bnd].T @ u[bnd], [0.0]])
    x = spla.spsolve(saddle, rhs)
    z = u.copy()
    z[free] = x[:free.size]
    return z, x[free.size:free.size + n_p]


@pytest.mark.parametrize("mesh", [MeshTri.init_sqsymmetric().refined(2),
                                  MeshTet.init_tensor(*(np.linspace(0, 1, 4),) * 3)], ids=["triangles", "tetrahedra"])
def test_plane_poiseuille_flow_is_reproduced_exactly(mesh):
    """u = (y(1 − y), 0[, 0]), p = −2ν x is quadratic / linear: P2–P1 holds it, in 2D and in 3D."""
    fe = TaylorHood.assemble(mesh)
    nu = 0.01
    X = fe.velocity.doflocs
    u = np.zeros(fe.velocity.N)
    u[fe.components[0]] = X[1, fe.components[0]] * (1.0 - X[1, fe.components[0]])
    z, p = _stokes_with_dirichlet_data(fe, u, nu)
    p_exact = -2.0 * nu * fe.pressure.doflocs[0]
    p_exact -= p_exact.mean()
    print(f"{fe.dim}D, {fe.velocity.N} velocity / {p.size} pressure DOFs: velocity error {np.abs(z - u).max():.1e}, "
          f"pressure error {np.abs(p - p_exact).max():.1e}")
    assert len(fe.components) == fe.dim == mesh.dim()
    assert np.abs(z - u).max() < 1e-12 and np.abs(p - p_exact).max() < 1e-12
    assert np.abs(fe.D.T @ z).max() < 1e-12  # discretely divergence free


def test_other_meshes_are_refused_by_name():
    with pytest.raises(ValueError, match="MeshTri or a MeshTet, got a MeshQuad"):
        TaylorHood.assemble(MeshQuad.init_tensor(np.linspace(0, 1, 3), np.linspace(0, 1, 3)))


def test_a_gmsh_volume_gives_tetrahedra_with_named_surfaces_and_exact_poiseuille_flow():
    """A box meshed by gmsh: a MeshTet whose 'inflow' facets lie on x = 0 and whose groups cover the boundary;
    the unstructured tetrahedra reproduce the plane Poiseuille flow exactly too."""
    import gmsh

    from descriptorlqr.flows.mesh import mesh_from_gmsh

    def box():
        gmsh.model.occ.addBox(0, 0, 0, 2, 1, 1)
        gmsh.model.occ.synchronize()
        faces = {round(gmsh.model.occ.getCenterOfMass(2, tag)[0], 6): tag for _, tag in gmsh.model.getEntities(2)}
        inflow = faces[0.0]
        gmsh.model.addPhysicalGroup(2, [inflow], name="inflow")
        gmsh.model.addPhysicalGroup(2, [t for _, t in gmsh.model.getEntities(2) if t != inflow], name="rest")
        gmsh.model.addPhysicalGroup(3, [1], name="fluid")
        gmsh.option.setNumber("Mesh.MeshSizeMax", 0.4)

    mesh = mesh_from_gmsh(box).mesh
    assert mesh.dim() == 3 and mesh.t.shape[0] == 4
    inflow, rest = mesh.boundaries["inflow"], mesh.boundaries["rest"]
    assert np.abs(mesh.p[0, mesh.facets[:, inflow]]).max() == 0.0
    assert np.array_equal(np.sort(np.concatenate([inflow, rest])), np.sort(mesh.boundary_facets()))
    fe = TaylorHood.assemble(mesh)
    X = fe.velocity.doflocs
    u = np.zeros(fe.velocity.N)
    u[fe.components[0]] = X[1, fe.components[0]] * (1.0 - X[1, fe.components[0]])
    z, _ = _stokes_with_dirichlet_data(fe, u, 0.01)
    print(f"gmsh box: {mesh.t.shape[1]} tetrahedra, {inflow.size} inflow facets, "
          f"velocity error {np.abs(z - u).max():.1e}")
    assert np.abs(z - u).max() < 1e-12
