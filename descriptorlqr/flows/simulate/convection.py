"""The convection of a velocity, ``∫ (z·∇)z · φ_i``, and its linearisation ``v ↦ ∫ (z*·∇)v · φ_i``, matrix-free.

Both evaluate at the quadrature points from basis values cached once per mesh, so a time step
pays a few small contractions per element and a scatter instead of an assembly.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ConvectionEvaluator", "FrozenConvection"]


class ConvectionEvaluator:
    """Fast ``∫ (z·∇)z · φ_i`` for all test functions: basis values cached at quadrature points.

    Parameters
    ----------
    basis : skfem.Basis
        The velocity basis (``model.fe.velocity``).

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=100)
    >>> N = ConvectionEvaluator(model.fe.velocity)
    >>> bool(np.allclose(N(model.w_full), model.fe.nonlinear_term(model.w_full)))
    True
    """

    def __init__(self, basis):
        self.dofs = basis.element_dofs  # (nloc, nel)
        self.N = basis.N
        self.phi = np.array([np.asarray(b[0]) for b in basis.basis])  # (nloc, 2, nel, nq)
        self.dphi = np.array([b[0].grad for b in basis.basis])  # (nloc, 2, 2, nel, nq)
        self.dx = basis.dx  # (nel, nq)
        self.phi_dx = self.phi * self.dx  # test functions times quadrature weights
        # element-major copies for the linear map of FrozenConvection (contiguous per element)
        nloc, _, nel, nq = self.phi.shape
        self.dofs_e = np.ascontiguousarray(self.dofs.T)  # (nel, nloc)
        self.phi_e = np.ascontiguousarray(self.phi.transpose(2, 0, 1, 3))  # (nel, nloc, 2, nq)
        self.dphi_e = np.ascontiguousarray(self.dphi.transpose(3, 0, 1, 2, 4))  # (nel, nloc, 2, 2, nq)
        self.phi_dx_e = np.ascontiguousarray(self.phi_dx.transpose(2, 0, 1, 3).reshape(nel, nloc, 2 * nq))

    def __call__(self, z: np.ndarray) -> np.ndarray:
        ze = z[self.dofs]  # (nloc, nel)
        zq = np.einsum("je,jceq->ceq", ze, self.phi)
        gz = np.einsum("je,jcdeq->cdeq", ze, self.dphi)
        conv = np.einsum("cdeq,deq->ceq", gz, zq)
        local = np.einsum("ceq,jceq->je", conv, self.phi_dx)
        return np.bincount(self.dofs.ravel(), weights=local.ravel(), minlength=self.N)


class FrozenConvection:
    """The linear map ``v ↦ ∫ (z*·∇)v · φ_i`` for a fixed advecting velocity ``z*``, matrix-free.

    The convection matrix ``K(z*)`` of :meth:`~descriptorlqr.flows.taylor_hood.TaylorHood.convection_matrices`
    applied without assembling it: the derivative of every local basis function along ``z*`` is
    cached at the quadrature points once, so an application costs two small contractions per
    element and a scatter.

    Parameters
    ----------
    evaluator : ConvectionEvaluator
        Supplies the cached basis values (shared, not copied).
    zstar : ndarray
        The advecting velocity on all velocity DOFs.

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=100)
    >>> E = FrozenConvection(ConvectionEvaluator(model.fe.velocity), model.w_full)
    >>> K, _ = model.fe.convection_matrices(model.w_full)
    >>> v = np.cos(np.arange(model.fe.velocity.N))
    >>> bool(np.allclose(E(v), K @ v))
    True
    """

    def __init__(self, evaluator: ConvectionEvaluator, zstar: np.ndarray):
        self.evaluator = ev = evaluator
        zq = np.einsum("ej,ejdq->edq", zstar[ev.dofs_e], ev.phi_e)  # z* at the quadrature points
        nel, nloc = ev.dofs_e.shape
        self.advected = np.einsum("ejcdq,edq->ejcq", ev.dphi_e, zq).reshape(nel, nloc, -1)  # (z*·∇) φ_j

    def __call__(self, v: np.ndarray) -> np.ndarray:
        ev = self.evaluator
        conv = np.einsum("ej,ejk->ek", v[ev.dofs_e], self.advected)  # (z*·∇)v at the quadrature points
        local = np.einsum("ejk,ek->ej", ev.phi_dx_e, conv)
        return np.bincount(ev.dofs_e.ravel(), weights=local.ravel(), minlength=ev.N)

