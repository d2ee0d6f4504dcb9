"""Reduced LQG compensators: LQG balanced truncation from the two Riccati factors."""

from __future__ import annotations

import numpy as np

from ..errors import StabilityError
from ..linalg.dense import DenseLU
from ..validation import checked_arguments
from .balancing import LQGBalancing
from .dense_loop import closed_loop_statespace, compensator_statespace
from .loop import loop_spectrum
from .stepping import SteppedCompensator

__all__ = ["ReducedCompensator", "reduce_lqg"]


class ReducedCompensator(SteppedCompensator):
    """Dense reduced-order compensator ``ξ' = Ar ξ + Br (y − D u)``, ``u = Cr ξ``.

    Built by :func:`reduce_lqg` (``Cr = −K V_r``); stepped by BDF1, then BDF2, with a dense LU
    per step size (:mod:`~descriptorlqr.compensator.stepping`).  ``Cr`` gives the control itself;
    :meth:`statespace` has the sign convention of ``control.feedback``, ``u = −K(s) y`` with
    ``K(s) = (Ar − Br D Cr, Br, −Cr, 0)``.

    Parameters
    ----------
    Ar : ndarray, (r, r)
        State matrix.
    Br : ndarray, (r, n_a)
        Input matrix (driven by ``y − D u``).
    Cr : ndarray, (n_r, r)
        Output matrix (the control).
    feedthrough : ndarray, (n_a, n_r), optional
        ``D`` of the plant's measured output (default zero).
    hsv : ndarray, optional
        The LQG characteristic values of the truncation (kept as ``.hsv``).
    noise : float
        Standard deviation of the measurement noise added in the steps.
    seed : int
        Seed of that noise.

    Attributes
    ----------
    order : int
        The reduced order ``r``.
    xi : ndarray, (r,)
        The compensator state.
    error_bound : float or None
        ``ε_r`` of the truncation (:func:`reduce_lqg`), else ``None``.
    loop : ClosedLoopSpectrum or None
        The spectrum of the loop with the full plant that :func:`reduce_lqg` checked, else ``None``.
    loop_plant : DescriptorSystem or None
        That plant.

    Examples
    --------
    >>> comp = ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2)))
    >>> comp.order, comp.step(np.ones(3), np.zeros(1), dt=0.1).round(4)
    (2, array([0.5455]))
    """

    def __init__(self, Ar, Br, Cr, feedthrough=None, hsv=None, noise: float = 0.0, seed: int = 0):
        self.Ar, self.Br, self.Cr = np.asarray(Ar), np.asarray(Br), np.asarray(Cr)
        self.D = np.zeros((self.Br.shape[1], self.Cr.shape[0])) if feedthrough is None else np.asarray(feedthrough)
        self.hsv = hsv
        self.error_bound = None
        self.loop = self.loop_plant = None
        self.noise = float(noise)
        self.seed = seed
        self._lu = {}
        self.reset()

    @property
    def order(self) -> int:
        """The reduced order ``r``."""
        return self.Ar.shape[0]

    @property
    def xi(self) -> np.ndarray:
        """The compensator state."""
        return self._s

    def _state_size(self) -> int:
        return self.order

    def _apply_E(self, s: np.ndarray) -> np.ndarray:
        return s

    def _solve(self, c: float, rhs: np.ndarray) -> np.ndarray:
        if c not in self._lu:
            self._lu = {**dict(list(self._lu.items())[-1:]), c: DenseLU(c * np.eye(self.order) - self.Ar)}
        return self._lu[c].solve(rhs)

    def _input_matrix(self) -> np.ndarray:
        return self.Br

    def _output(self, s: np.ndarray) -> np.ndarray:
        return self.Cr @ s

    def statespace(self):
        """The compensator as a ``control.StateSpace`` ``K(s)`` with ``u = −K(s) y``.

        With ``u = Cr ξ`` the feedthrough's ``D u`` is folded into the state matrix:

            ξ' = (Ar − Br D Cr) ξ + Br y,   u = −(−Cr) ξ.

        Its inputs are the plant's outputs ``y[0], ...``, its outputs the plant's inputs
        ``u[0], ...``, its states ``xc[0], ...`` (for :func:`reduce_lqg`, ``ξ = W_rᵀ M x̂`` and
        ``x̂ ≈ V_r ξ``); ``control.feedback(sys.to_statespace(), comp.statespace())`` (default
        ``sign=-1``) is the closed loop (:meth:`closed_loop`).

        Returns
        -------
        control.StateSpace
            ``(Ar − Br D Cr, Br, −Cr, 0)``.

        Examples
        --------
        >>> ss = ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2))).statespace()
        >>> ss.nstates, ss.input_labels, ss.output_labels, ss.C
        (2, ['y[0]', 'y[1]', 'y[2]'], ['u[0]'], array([[-1., -1.]]))
        """
        return compensator_statespace(self.Ar - self.Br @ (self.D @ self.Cr), self.Br, -self.Cr)

    def closed_loop(self, plant, max_states: int = 3000):
        """The linear closed loop of the projected plant with this compensator, built by ``control.feedback``.

        Parameters
        ----------
        plant : DescriptorSystem
            The plant whose outputs feed the compensator.
        max_states : int
            Refuse plants with more states than this (as
            :meth:`~descriptorlqr.DescriptorSystem.to_statespace`).

        Returns
        -------
        control.StateSpace
            ``control.feedback(plant.to_statespace(), self.statespace())``: inputs ``u[i]`` (added
            to the control), outputs ``y[i]``, states ``x[i]`` (the plant's) and ``xc[k]``; its
            eigenvalues are ``.poles()``.

        Raises
        ------
        ControlDimension
            If the plant has more than ``max_states`` states, or its numbers of inputs and outputs
            are not the compensator's.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> K, S, _ = sys.lqr(lam=1.0)
        >>> L, P, _ = sys.lqe(rv=0.1)
        >>> loop = reduce_lqg(sys, K, L, S.Z, P.Z, order=6).closed_loop(sys)
        >>> loop.nstates, bool(loop.poles().real.max() < 0)
        (26, True)
        """
        return closed_loop_statespace(plant, self.statespace(), max_states)


@checked_arguments
def reduce_lqg(sys, K, L, ZX: np.ndarray, ZP: np.ndarray, order: int | None = None, *, error_bound: float | None = None,
               check: bool = True, feedthrough=None, noise: float = 0.0, seed: int = 0,
               balancing: LQGBalancing | None = None) -> ReducedCompensator:
    """LQG balanced truncation (Jonckheere–Silverman) by the square-root method on low-rank factors.

    The projections of :class:`~descriptorlqr.compensator.balancing.LQGBalancing` (``V_r``,
    ``W_r`` with ``W_rᵀ M V_r = I``, both in ``ker Gᵀ``, so the pressure drops out) give the
    reduced compensator ``(W_rᵀ (A − BK − LC) V_r, W_rᵀ L, −K V_r)``; valid for unstable plants.
    The order is given, or the smallest whose error bound ``ε_r`` (the normalised coprime-factor
    bound of LQG balanced truncation) is at most ``error_bound``.  With ``check`` the linear loop of
    the full plant with the reduced compensator is searched
    (:func:`~descriptorlqr.compensator.loop.loop_spectrum`: all of its eigenvalues for small
    plants, the rightmost by the sparse searches for large ones), and a compensator whose loop is
    not stable is refused: the bound guarantees a stable loop only for normalised weights.

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The plant.
    K : ndarray, (n_r, n_v)
        Regulator feedback.
    L : ndarray, (n_v, n_a)
        Observer gain.
    ZX : ndarray, (n_v, k)
        Low-rank factor of the regulator Riccati solution (``lqr(...).S.Z``).
    ZP : ndarray, (n_v, l)
        Low-rank factor of the filter Riccati solution (``lqe(...).S.Z``).
    order : int, optional
        Reduced order ``r``, at most the number of non-zero characteristic values.
    error_bound : float, optional
        Instead of ``order``: the largest ``ε_r`` allowed.
    check : bool
        Search the loop with the full plant and refuse an unstable one (default).
    feedthrough : ndarray, (n_a, n_r), optional
        ``D`` of the plant's measured output (default ``sys.D``).
    noise : float
        Standard deviation of the measurement noise added in the compensator's steps.
    seed : int
        Seed of that noise.
    balancing : LQGBalancing, optional
        The balancing of ``ZX`` and ``ZP`` if computed already (an
        :class:`~descriptorlqr.compensator.full.LQGCompensator` keeps its own): they are not
        compressed again.

    Returns
    -------
    ReducedCompensator
        The reduced compensator, with the characteristic values as ``.hsv``, its bound
        ``ε_r`` as ``.error_bound`` and (with ``check``) its loop's spectrum as ``.loop``.

    Raises
    ------
    ValueError
        If ``order`` is not in ``[1, number of characteristic values]``, ``error_bound`` not positive,
        or neither or both of them are given.
    StabilityError
        With ``check``, if the loop with the full plant has an eigenvalue in the closed right
        half-plane (``error.result`` is the compensator).
    ControlArgument
        If an argument is unknown.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.3], seed=0)
    >>> K, S, _ = sys.lqr(lam=1.0)
    >>> L, P, _ = sys.lqe(rv=0.1)
    >>> red = reduce_lqg(sys, K, L, S.Z, P.Z, order=6)
    >>> red.order, bool(np.all(np.diff(red.hsv) <= 0)), red.loop.unstable.size
    (6, True, 0)
    >>> red = reduce_lqg(sys, K, L, S.Z, P.Z, error_bound=1e-3)
    >>> red.order, bool(red.error_bound <= 1e-3)
    (11, True)
    """
    bal = LQGBalancing(sys, ZX, ZP) if balancing is None else balancing
    if (order is None) == (error_bound is None):
        raise ValueError(f"give the order or the error bound, one of them: got order={order!r}, "
                         f"error_bound={error_bound!r}")
    if error_bound is not None:
        if not error_bound > 0:
            raise ValueError(f"error_bound must be positive, got {error_bound!r}")
        order = bal.order_for(error_bound)
    if not 1 <= order <= bal.values.size:
        raise ValueError(f"order must be in [1, {bal.values.size}], got {order}")
    Vr, Wr = bal.projections(order)
    AVr = sys.operator.apply_A(Vr) - sys.B @ (K @ Vr) - L @ (sys.C @ Vr)
    red = ReducedCompensator(Wr.T @ AVr, Wr.T @ L, -K @ Vr, feedthrough=sys.D if feedthrough is None else feedthrough,
                             hsv=bal.values, noise=noise, seed=seed)
    red.error_bound = bal.error_bound(order)
    if check:
        red.loop, red.loop_plant = loop_spectrum(sys, red), sys
        if red.loop.unstable.size:
            raise StabilityError(f"the reduced compensator of order {order} (error bound {red.error_bound:.2e}, the "
                                 f"full loop's margin {bal.stability_margin:.2e}) does not stabilise the plant: its "
                                 f"loop has the eigenvalues {np.round(red.loop.unstable, 4)} ({red.loop.method} "
                                 "search); take a larger order", result=red)
    return red
