"""Taylor–Hood P2–P1 forms and assembly with scikit-fem, on triangles (2D) or tetrahedra (3D).

Conventions (system-theoretic signs, section 2.2 of the paper):
``M`` mass, ``S`` vector Laplacian (``-S z`` ~ ``Δz``), ``D`` with ``D[i, j] = ∫ φ_j div ψ_i``
(so that the momentum equation reads ``M z' = A z + D p`` and ``Dᵀ z = 0`` is the discrete
divergence), ``K(w)`` the convection ``(w·∇)z`` and ``R(w)`` the reaction ``(z·∇)w``.
The do-nothing outflow condition is the natural boundary condition of the ``∇z : ∇v`` form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from skfem import (
    Basis,
    BilinearForm,
    ElementTetP1,
    ElementTetP2,
    ElementTriP1,
    ElementTriP2,
    ElementVector,
    Mesh,
    MeshTet,
    MeshTri,
    asm,
)
from skfem.helpers import ddot, div, dot, grad, mul

__all__ = ["TaylorHood", "ELEMENTS", "mass", "laplace", "divergence", "convection", "reaction"]

#: The P2 and P1 elements of each mesh type: the forms below do not depend on the dimension.
ELEMENTS = {MeshTri: (ElementTriP2, ElementTriP1), MeshTet: (ElementTetP2, ElementTetP1)}


@BilinearForm
def mass(u, v, _):
    return dot(u, v)


@BilinearForm
def laplace(u, v, _):
    return ddot(grad(u), grad(v))


@BilinearForm
def divergence(p, v, _):
    return p * div(v)


@BilinearForm
def convection(u, v, w):
    return dot(mul(grad(u), w["w"]), v)


@BilinearForm
def reaction(u, v, w):
    return dot(mul(w["w"].grad, u), v)


@dataclass
class TaylorHood:
    """P2–P1 bases on a mesh and the constant matrices on all degrees of freedom.

    Attributes
    ----------
    mesh : skfem.MeshTri or skfem.MeshTet
        Triangles (2D) or tetrahedra (3D).
    velocity, pressure : skfem.Basis
        Vector P2 and scalar P1 bases.
    M, S, D : scipy.sparse.csr_matrix
        Mass, vector Laplacian and gradient/divergence coupling on all DOFs
        (``D`` is ``n_velocity x n_pressure``).
    """

    mesh: Mesh
    velocity: Basis
    pressure: Basis
    M: sp.csr_matrix
    S: sp.csr_matrix
    D: sp.csr_matrix

    @classmethod
    def assemble(cls, mesh: Mesh) -> TaylorHood:
        """Build the bases and assemble the constant matrices on ``mesh`` (a MeshTri or a MeshTet).

        Raises
        ------
        ValueError
            If the mesh is of another type (quadrilaterals, hexahedra, higher order).

        Examples
        --------
        >>> from skfem import MeshTet
        >>> fe = TaylorHood.assemble(MeshTet.init_tensor(*(np.linspace(0, 1, 3),) * 3))
        >>> fe.dim, len(fe.components), fe.D.shape[1] == fe.mesh.p.shape[1]
        (3, 3, True)
        """
        kind = type(mesh)
        if kind not in ELEMENTS:
            raise ValueError(f"Taylor–Hood P2–P1 needs a MeshTri or a MeshTet, got a {kind.__name__}")
        p2, p1 = ELEMENTS[kind]
        velocity = Basis(mesh, ElementVector(p2()), intorder=4)
        pressure = velocity.with_element(p1())
        M = asm(mass, velocity).tocsr()
        S = asm(laplace, velocity).tocsr()
        D = asm(divergence, pressure, velocity).tocsr()
        return cls(mesh, velocity, pressure, M, S, D)

    def convection_matrices(self, w: np.ndarray) -> tuple[sp.csr_matrix, sp.csr_matrix]:
        """Convection ``K(w)`` and reaction ``R(w)`` for a velocity ``w`` on all DOFs."""
        wf = self.velocity.interpolate(w)
        K = asm(convection, self.velocity, w=wf).tocsr()
        R = asm(reaction, self.velocity, w=wf).tocsr()
        return K, R

    def nonlinear_term(self, w: np.ndarray) -> np.ndarray:
        """Vector of ``∫ (w·∇)w · v`` for all test functions ``v``."""
        K, _ = self.convection_matrices(w)
        return K @ w

    @property
    def dim(self) -> int:
        """The space dimension (2 or 3)."""
        return self.mesh.dim()

    @property
    def components(self) -> list[np.ndarray]:
        """DOF indices of the velocity components (x, y and, in 3D, z)."""
        return self.velocity.split_indices()
