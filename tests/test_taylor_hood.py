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
