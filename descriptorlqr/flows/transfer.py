"""Coarse-to-fine transfer of feedbacks between refinement levels.

A feedback acts on velocities as a functional, ``u_i = K_i z = ∫ k_i · z dx``, with the gain
function ``k_i`` (FE coefficients ``M⁻¹ K_iᵀ``).  The gain functions are interpolated from the
coarse to the fine mesh (P2 interpolation at the fine DOF locations; fine nodes just outside the
coarse polygonal boundary take the nearest coarse nodal value) and turned back into a
functional with the fine mass matrix, then projected (only ``K Πᵀ`` acts on ``ker Gᵀ``).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = ["transfer_feedback", "gain_functions"]


def gain_functions(model, K: np.ndarray) -> np.ndarray:
    """Gain functions ``k_i`` on all velocity DOFs (zero on Dirichlet DOFs), shape ``(n_all, n_r)``."""
    k_free = model.sys.operator.solve_plain_mass(np.ascontiguousarray(K.T))
    out = np.zeros((model.fe.velocity.N, K.shape[0]))
    out[model.free] = k_free
    return out


def _interpolate(coarse, values: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Evaluate coarse vector P2 fields (columns of ``values``) at ``points`` (2, n): (2, n, k).

    Points are located with matplotlib's trifinder (a search structure, ``O(n log n)``); the
    basis is then evaluated cell by cell as in ``skfem``'s ``probes``, whose own element finder
    compares every point with every candidate cell and so runs out of memory between the large
    levels (``docs/benchmarks.md``, memory).
    """
    import matplotlib.tri as mtri
    from scipy.spatial import cKDTree

    mesh, basis = coarse.fe.mesh, coarse.fe.velocity
    cells = mtri.Triangulation(mesh.p[0], mesh.p[1], mesh.t.T).get_trifinder()(points[0], points[1])
    inside = cells >= 0
    out = np.zeros((2, points.shape[1], values.shape[1]))
    if inside.any():
        P = _probes(basis, points[:, inside], cells[inside])
        ev = P @ values
        m = int(inside.sum())
        out[0, inside], out[1, inside] = ev[:m], ev[m:]
    if (~inside).any():  # fine nodes just outside the polygonal coarse boundary: nearest nodal value
        locs = basis.doflocs
        for c, idx in enumerate(coarse.fe.components[:2]):
            near = idx[cKDTree(locs[:, idx].T).query(points[:, ~inside].T)[1]]
            out[c, ~inside] = values[near]
    return out


def _probes(basis, points: np.ndarray, cells: np.ndarray) -> sp.coo_matrix:
    """Point-evaluation matrix of ``basis`` at ``points`` lying in the given ``cells``; rows are
    component-major (``2 n`` rows for a 2D vector basis)."""
    local = basis.mapping.invF(points[:, :, np.newaxis], tind=cells)
    phis = np.array([basis.elem.gbasis(basis.mapping, local, j, tind=cells)[0]
                     for j in range(basis.Nbfun)]).flatten()
    comp = 2  # a 2D vector field
    rows = np.tile(np.arange(comp * points.shape[1], dtype=np.int64), basis.Nbfun)
    cols = basis.element_dofs[:, np.tile(cells, comp)].flatten()
    return sp.coo_matrix((phis, (rows, cols)), shape=(comp * points.shape[1], basis.N))


def transfer_feedback(K_coarse: np.ndarray, coarse, fine) -> np.ndarray:
    """Feedback for ``fine`` (``n_r x n_v``) from one computed on ``coarse`` (same geometry)."""
    if K_coarse.shape != (coarse.sys.ninputs, coarse.sys.n_v):
        raise ValueError(f"K_coarse must have shape {(coarse.sys.ninputs, coarse.sys.n_v)}, got {K_coarse.shape}")
    k = gain_functions(coarse, K_coarse)
    locs = fine.fe.velocity.doflocs[:, fine.free]
    vals = _interpolate(coarse, k, locs)
    ycomp = np.isin(fine.free, fine.fe.components[1])
    k_fine = np.where(ycomp[:, None], vals[1], vals[0])
    K_fine = (fine.sys.M @ k_fine).T
    return fine.sys.project_dual(K_fine.T).T
