"""LQG balancing of two Riccati factors: the characteristic values, the error bound, the projections — once.

With ``X ≈ ZX ZXᵀ`` (regulator) and ``P ≈ ZP ZPᵀ`` (filter), the SVD ``ZXᵀ M ZP = U Γ Vᵀ`` gives
the LQG characteristic values ``γ₁ ≥ γ₂ ≥ …`` (the square roots of the eigenvalues of ``X M P M``)
and the square-root projections ``V_r = ZP V₁ Γ₁^{-1/2}``, ``W_r = ZX U₁ Γ₁^{-1/2}``
(``W_rᵀ M V_r = I``, both in ``ker Gᵀ``).  Truncating after ``r`` states changes the normalised
coprime factors of the plant by at most

    ε_r = 2 Σ_{k>r} γ_k / √(1 + γ_k²)

(Meyer 1990; for index-2 descriptor systems Möckel, Reis and Stykel 2011), and a controller with
the stability margin ``b = (1 + γ₁²)^{-1/2}`` keeps the loop stable under such changes below ``b``.
Both statements hold for the normalised weights (``λ = 1``, ``R = I``, ``qw = rv = 1``,
``Bw = B``); with other weights ``ε_r`` still ranks the orders but guarantees nothing, which is
why a reduced compensator's loop with the full plant is searched
(:func:`~descriptorlqr.compensator.reduced.reduce_lqg`).  The values beyond the factors' rank
(what the Riccati solvers dropped) are taken as zero.
"""

from __future__ import annotations

import numpy as np

from ..linalg.lowrank import compress_columns

__all__ = ["LQGBalancing"]


class LQGBalancing:
    """The compressed factors, their LQG characteristic values and the balancing SVD of one LQG design.

    Parameters
    ----------
    sys : DescriptorSystem
        The plant (its mass matrix weights the product).
    ZX, ZP : ndarray, (n_v, k), (n_v, l)
        Factors of the regulator and filter Riccati solutions.

    Attributes
    ----------
    values : ndarray
        The LQG characteristic values ``γ``, decreasing.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.3], seed=0)
    >>> bal = LQGBalancing(sys, sys.lqr(lam=1.0).S.Z, sys.lqe(rv=1.0).S.Z)
    >>> r = bal.order_for(1e-2)
    >>> bool(bal.error_bound(r) <= 1e-2 < bal.error_bound(r - 1))
    True
    """

    def __init__(self, sys, ZX: np.ndarray, ZP: np.ndarray):
        self._ZX, self._ZP = compress_columns(np.asarray(ZX)), compress_columns(np.asarray(ZP))
        self._U, self.values, self._Vh = np.linalg.svd(self._ZX.T @ sys.operator.apply_M(self._ZP),
                                                       full_matrices=False)
        weights = self.values / np.sqrt(1.0 + self.values ** 2)
        self._tails = 2.0 * np.concatenate([np.cumsum(weights[::-1])[::-1], [0.0]])  # ε_r for r = 0 … size

    @property
    def stability_margin(self) -> float:
        """``b = (1 + γ₁²)^{-1/2}``: the normalised coprime-factor margin of the full-order LQG loop.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> bal = LQGBalancing(sys, sys.lqr(lam=1.0).S.Z, sys.lqe(rv=1.0).S.Z)
        >>> 0 < bal.stability_margin < 1
        True
        """
        return float(1.0 / np.sqrt(1.0 + self.values[0] ** 2)) if self.values.size else 1.0

    def error_bound(self, order: int) -> float:
        """``ε_r = 2 Σ_{k>r} γ_k / √(1 + γ_k²)`` for ``r = order`` (0 beyond the factors' rank).

        Parameters
        ----------
        order : int
            The reduced order ``r ≥ 0``.

        Returns
        -------
        float
            ``ε_r``.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> bal = LQGBalancing(sys, sys.lqr(lam=1.0).S.Z, sys.lqe(rv=1.0).S.Z)
        >>> bal.error_bound(bal.values.size)
        0.0
        """
        return float(self._tails[min(int(order), self.values.size)])

    def order_for(self, bound: float) -> int:
        """The smallest order ``r`` (at least 1) with ``ε_r ≤ bound``.

        Parameters
        ----------
        bound : float
            The error bound (positive).

        Returns
        -------
        int
            The order.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> bal = LQGBalancing(sys, sys.lqr(lam=1.0).S.Z, sys.lqe(rv=1.0).S.Z)
        >>> bal.order_for(1e3)
        1
        """
        return max(1, int(np.argmax(self._tails <= bound)))

    def projections(self, order: int) -> tuple[np.ndarray, np.ndarray]:
        """``(V_r, W_r)`` of the square-root method (``W_rᵀ M V_r = I``).

        Parameters
        ----------
        order : int
            ``r``, in ``[1, number of characteristic values]``.

        Returns
        -------
        V_r, W_r : ndarray, (n_v, r)
            The right and left projections.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> bal = LQGBalancing(sys, sys.lqr(lam=1.0).S.Z, sys.lqe(rv=1.0).S.Z)
        >>> V, W = bal.projections(3)
        >>> bool(np.allclose(W.T @ sys.M @ V, np.eye(3)))
        True
        """
        scale = self.values[:order] ** -0.5
        return self._ZP @ (self._Vh[:order].T * scale), self._ZX @ (self._U[:, :order] * scale)
