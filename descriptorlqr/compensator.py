"""LQG output feedback: a Kalman observer driven by the probe outputs, feeding ``u = −K x̂``.

The full-order compensator is itself an index-2 descriptor system on the saddle-point layer,

    M x̂' = (A − BK − LC) x̂ + G p + L y,   Gᵀ x̂ = 0,   u = −K x̂,

stepped by implicit Euler: one factorisation of ``[[A − M/dt, G], [Gᵀ, 0]]`` and a
Sherman–Morrison–Woodbury update of rank ``n_r + n_a`` for ``BK + LC``.  The measured output
of the flow includes the feedthrough of the boundary control (``y = C x + D u``, see
:mod:`descriptorlqr.flows.model`); the compensator removes ``D u`` since it knows ``u``.

Sign convention (that of ``control.feedback``): a compensator's ``statespace()`` is the transfer
function ``K(s)`` from the plant's measured outputs to its inputs with ``u = −K(s) y``, so
``control.feedback(sys.to_statespace(), comp.statespace())`` (default ``sign=-1``) is the closed
loop, also returned by ``comp.closed_loop(sys)``.  In the projected model of
:meth:`~descriptorlqr.DescriptorSystem.projected` (``z = T x``, ``x = TᵀM z``) the gains are
``K̂ = K T`` (``K = K̂ TᵀM``) and ``L̂ = Tᵀ L``: ``L`` is a force like the columns of ``B``
(``B̂ = TᵀB``, ``L = M T L̂``), not a velocity, so it is not ``TᵀM L``.
"""

from __future__ import annotations

import numpy as np

from .equations.api import lqr
from .equations.filter import lqe
from .errors import ControlArgument, ControlDimension
from .linalg.dense import DenseLU
from .linalg.lowrank import compress_columns
from .operators import feedback_update
from .validation import checked_arguments

__all__ = ["LQGCompensator", "ReducedCompensator", "lqg", "reduce_lqg"]


class LQGCompensator:
    """Observer-based output feedback for a :class:`~descriptorlqr.DescriptorSystem`.

    :meth:`step` advances it in time (the nonlinear simulation's use); :meth:`statespace` and
    :meth:`closed_loop` give it, and its loop, as dense python-control systems for small plants.

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The plant.
    K : ndarray, (n_r, n_v)
        State feedback ``u = −K x̂`` (a row acts on velocities: ``K̂ = K T`` in the projected model).
    L : ndarray, (n_v, n_a)
        Observer gain (a column is a force, like ``B``'s: ``L̂ = Tᵀ L`` in the projected model).
    feedthrough : ndarray, (n_a, n_r), optional
        ``D`` in ``y = C x + D u`` (default ``sys.D``; ``model.feedthrough`` for the flow models).
    noise : float
        Standard deviation of additive measurement noise in :meth:`step` (0: none).
    seed : int
        Seed of the measurement noise.

    Attributes
    ----------
    order : int
        State dimension of the compensator (``n_v − n_p`` on ``ker Gᵀ``).
    xhat : ndarray, (n_v,)
        The observer state.

    Raises
    ------
    ControlDimension
        If ``K`` or ``L`` has the wrong shape.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.3], seed=0)
    >>> comp = LQGCompensator(sys, sys.lqr(lam=1.0).K, sys.lqe(rv=0.1).K)
    >>> comp.order, comp.control().shape
    (20, (2,))
    """

    def __init__(self, sys, K: np.ndarray, L: np.ndarray, feedthrough: np.ndarray | None = None,
                 noise: float = 0.0, seed: int = 0):
        from .interop import as_system  # the front end imports this module: a python-control system converted here

        sys = as_system(sys)
        self.sys = sys
        self.K = np.asarray(K, dtype=float)
        self.L = np.asarray(L, dtype=float)
        if self.K.shape != (sys.ninputs, sys.n_v):
            raise ControlDimension(f"K must have shape {(sys.ninputs, sys.n_v)}, got {self.K.shape}")
        if self.L.shape != (sys.n_v, sys.noutputs):
            raise ControlDimension(f"L must have shape {(sys.n_v, sys.noutputs)}, got {self.L.shape}")
        self.D = sys.D if feedthrough is None else np.asarray(feedthrough)
        self.noise = float(noise)
        self.seed = seed
        self.reset()

    @property
    def order(self) -> int:
        """State dimension of the compensator (``n_v − n_p`` on ``ker Gᵀ``)."""
        return self.sys.nstates

    def reset(self) -> None:
        """Zero observer state and restart the noise sequence.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> comp = LQGCompensator(sys, sys.lqr(lam=1.0).K, sys.lqe(rv=0.1).K)
        >>> _ = comp.step(np.ones(3), np.zeros(2), dt=0.01)
        >>> comp.reset()
        >>> float(np.abs(comp.xhat).max())
        0.0
        """
        self.xhat = np.zeros(self.sys.n_v)
        self.rng = np.random.default_rng(self.seed)

    def control(self) -> np.ndarray:
        """Current control ``u = −K x̂``.

        Returns
        -------
        ndarray, (n_r,)
            The control of the current observer state.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> comp = LQGCompensator(sys, sys.lqr(lam=1.0).K, sys.lqe(rv=0.1).K)
        >>> bool(np.all(comp.control() == 0))  # the observer starts at rest
        True
        """
        return -self.K @ self.xhat

    def step(self, y: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Advance the observer by ``dt`` with the measured ``y`` (noise added here) and applied ``u``.

        One implicit Euler step of ``M x̂' = (A − BK − LC) x̂ + G p + L (y − D u)``.

        Parameters
        ----------
        y : ndarray, (n_a,)
            Measured output.
        u : ndarray, (n_r,)
            The control applied during the step (its feedthrough ``D u`` is removed from ``y``).
        dt : float
            Step size.

        Returns
        -------
        ndarray, (n_r,)
            The next control ``u = −K x̂``.

        Raises
        ------
        SolverError
            If the shifted saddle-point matrix cannot be factorised, or (:class:`ShiftError`)
            the low-rank update makes the step's matrix singular.
        ValueError
            If ``y`` or ``u`` has the wrong length (from numpy's matrix products).

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> comp = LQGCompensator(sys, sys.lqr(lam=1.0).K, sys.lqe(rv=0.1).K)
        >>> comp.step(np.ones(3), np.zeros(2), dt=0.01).shape
        (2,)
        """
        y = np.asarray(y, dtype=float)
        if self.noise:
            y = y + self.noise * self.rng.standard_normal(y.shape)
        y_model = y - self.D @ u
        sys = self.sys
        # (M/dt − A + BK + LC) x⁺ = M x/dt + L y   <=>   (A − M/dt − [B L][K; C]) x⁺ = −(M x/dt + L y)
        rhs = -(sys.operator.apply_M(self.xhat) / dt + self.L @ y_model)
        Bs = np.hstack([sys.B, self.L])
        Ks = np.vstack([self.K, sys.C])
        self.xhat = sys.operator.solve(-1.0 / dt, rhs, transpose=False, update=feedback_update(Ks, Bs, False))
        return self.control()

    def statespace(self, max_states: int = 3000):
        """The compensator as a dense ``control.StateSpace`` ``K(s)`` with ``u = −K(s) y`` (small systems).

        On the coordinates ``ξ = TᵀM x̂`` of the projected model (:meth:`~descriptorlqr.DescriptorSystem.projected`,
        ``x̂ = T ξ``), with ``K̂ = K T`` and ``L̂ = Tᵀ L`` (``L`` is a force, like ``B``):

            ξ' = (Â − B̂K̂ − L̂ (Ĉ − D K̂)) ξ + L̂ y,   u = −K̂ ξ,

        the feedthrough removed as in :meth:`step`.  Its inputs are the plant's outputs
        ``y[0], ...``, its outputs the plant's inputs ``u[0], ...``, its states ``xc[0], ...``;
        ``control.feedback(sys.to_statespace(), comp.statespace())`` (default ``sign=-1``) is the
        closed loop (:meth:`closed_loop`).

        Parameters
        ----------
        max_states : int
            Refuse systems with more states than this (as
            :meth:`~descriptorlqr.DescriptorSystem.to_statespace`).

        Returns
        -------
        control.StateSpace
            ``(Â − B̂K̂ − L̂ (Ĉ − D K̂), L̂, K̂, 0)``.

        Raises
        ------
        ControlDimension
            If ``n_v − n_p`` exceeds ``max_states``.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> comp = LQGCompensator(sys, sys.lqr(lam=1.0).K, sys.lqe(rv=0.1).K)
        >>> ss = comp.statespace()
        >>> ss.nstates, ss.input_labels, ss.output_labels
        (20, ['y[0]', 'y[1]', 'y[2]'], ['u[0]', 'u[1]'])
        """
        p = self.sys.projected(max_states)
        Kh, Lh = self.K @ p.T, p.T.T @ self.L
        return _statespace(p.A - p.B @ Kh - Lh @ (p.C - self.D @ Kh), Lh, Kh)

    def closed_loop(self, plant=None, max_states: int = 3000):
        """The linear closed loop of the projected plant with this compensator, built by ``control.feedback``.

        By the separation principle its poles are those of ``Â − B̂K̂`` and of ``Â − L̂Ĉ`` when
        the plant is the compensator's own system.

        Parameters
        ----------
        plant : DescriptorSystem, optional
            The plant (default the compensator's system); its outputs feed the compensator.
        max_states : int
            Refuse systems with more states than this.

        Returns
        -------
        control.StateSpace
            ``control.feedback(plant.to_statespace(), self.statespace())``: inputs ``u[i]`` (added
            to the control), outputs ``y[i]``, states ``x[i]`` (the plant's) and ``xc[k]``; its
            eigenvalues are ``.poles()``.

        Raises
        ------
        ControlDimension
            If the plant or the compensator has more than ``max_states`` states, or the plant's
            numbers of inputs and outputs are not the compensator's.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> comp = LQGCompensator(sys, sys.lqr(lam=1.0).K, sys.lqe(rv=0.1).K)
        >>> loop = comp.closed_loop()
        >>> loop.nstates, bool(loop.poles().real.max() < 0)
        (40, True)
        """
        return _closed_loop(self.sys if plant is None else plant, self.statespace(max_states), max_states)


@checked_arguments
def lqg(sys, Q=None, R=None, QN=None, RN=None, *, lam: float | None = None, qw: float | None = None,
        rv: float | None = None, Bw=None, feedthrough=None, noise: float = 0.0, seed: int = 0, method: str = "auto",
        **kwargs) -> LQGCompensator:
    """LQG compensator: ``K`` from :func:`~descriptorlqr.lqr`, ``L`` from :func:`~descriptorlqr.lqe`.

    The positional weights follow python-control's ``lqr(sys, Q, R)`` and ``lqe(sys, QN, RN)``:
    ``lqg(sys, Q, R, QN, RN)``.  ``Q`` and ``R`` are passed to :func:`~descriptorlqr.lqr`, ``QN``
    and ``RN`` to :func:`~descriptorlqr.lqe`, as keywords and unchanged; the paper's scalar weights
    are keywords (``lqg(sys, lam=2.0, rv=0.1)``).

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The plant.
    Q, R : optional
        Regulator weights, as ``Q`` and ``R`` of :func:`~descriptorlqr.lqr` (default there).
    QN, RN : ndarray, optional
        Process- and measurement-noise covariances, as ``QN`` and ``RN`` of
        :func:`~descriptorlqr.lqe` (not together with ``qw``, ``rv``).
    lam : float, optional
        Output weight of the regulator (``lam`` of :func:`~descriptorlqr.lqr`, default 1; not
        together with ``Q``).
    qw, rv : float, optional
        Process- and measurement-noise intensities of the filter (see :func:`~descriptorlqr.lqe`,
        default 1).
    Bw : ndarray, (n_v, k), optional
        Process-noise input of the filter (default ``sys.B``).
    feedthrough : ndarray, (n_a, n_r), optional
        ``D`` in ``y = C x + D u`` (default ``sys.D``, see :class:`LQGCompensator`).
    noise : float
        Standard deviation of the measurement noise added in :meth:`LQGCompensator.step`.
    seed : int
        Seed of that noise.
    method : str
        Riccati solver for both equations (as in :func:`~descriptorlqr.lqr`, default ``'auto'``).
    **kwargs
        Further options of :func:`~descriptorlqr.lqr`, passed to both solves (not the ones that
        belong to one of them: ``N``, ``K0``, ``checkpoint``).

    Returns
    -------
    LQGCompensator
        The compensator with ``K`` and ``L``.

    Raises
    ------
    ControlArgument, ControlDimension
        For invalid arguments (named in the message).
    ConvergenceError
        If one of the two Riccati solves misses its tolerance.
    StabilityError
        If the system is not stabilisable from ``B`` or not detectable from ``C``.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.3], seed=0)
    >>> comp = lqg(sys, lam=1.0, rv=0.1)
    >>> comp.order
    20
    >>> comp = lqg(sys, None, np.diag([2.0, 1.0]), np.eye(2), 0.1 * np.eye(3))   # Q, R, QN, RN
    >>> bool(comp.closed_loop().poles().real.max() < 0)
    True
    """
    one_of_the_two = sorted(set(kwargs) & {"N", "K0", "checkpoint"})
    if one_of_the_two:
        raise ControlArgument(f"lqg() passes its options to both Riccati solves, so it takes no {one_of_the_two} "
                              "(an option of one of them): compute K with lqr and L with lqe and give them to "
                              "LQGCompensator")
    K = lqr(sys, Q=Q, R=R, lam=lam, method=method, **kwargs).K
    L = lqe(sys, Bw=Bw, qw=qw, rv=rv, QN=QN, RN=RN, method=method, **kwargs).K
    return LQGCompensator(sys, K, L, feedthrough=feedthrough, noise=noise, seed=seed)


class ReducedCompensator:
    """Dense reduced-order compensator ``ξ' = Ar ξ + Br (y − D u)``, ``u = Cr ξ``.

    Built by :func:`reduce_lqg` (``Cr = −K V_r``); stepped by implicit Euler with one dense LU
    per step size.  ``Cr`` gives the control itself; :meth:`statespace` has the sign convention
    of ``control.feedback``, ``u = −K(s) y`` with ``K(s) = (Ar − Br D Cr, Br, −Cr, 0)``.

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
        Standard deviation of the measurement noise added in :meth:`step`.
    seed : int
        Seed of that noise.

    Attributes
    ----------
    order : int
        The reduced order ``r``.
    xi : ndarray, (r,)
        The compensator state.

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
        self.noise = float(noise)
        self.seed = seed
        self._lu = {}
        self.reset()

    @property
    def order(self) -> int:
        """The reduced order ``r``."""
        return self.Ar.shape[0]

    def reset(self) -> None:
        """Zero the compensator state and restart the noise sequence.

        Examples
        --------
        >>> comp = ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2)))
        >>> _ = comp.step(np.ones(3), np.zeros(1), dt=0.1)
        >>> comp.reset()
        >>> comp.xi
        array([0., 0.])
        """
        self.xi = np.zeros(self.order)
        self.rng = np.random.default_rng(self.seed)

    def control(self) -> np.ndarray:
        """Current control ``u = Cr ξ``.

        Returns
        -------
        ndarray, (n_r,)
            The control of the current state.

        Examples
        --------
        >>> ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2))).control()
        array([0.])
        """
        return self.Cr @ self.xi

    def step(self, y: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
        """Advance ``ξ`` by one implicit Euler step with the measured ``y`` (noise added here) and applied ``u``.

        Parameters
        ----------
        y : ndarray, (n_a,)
            Measured output.
        u : ndarray, (n_r,)
            The control applied during the step (its feedthrough ``D u`` is removed from ``y``).
        dt : float
            Step size (one LU factorisation per distinct ``dt``, cached).

        Returns
        -------
        ndarray, (n_r,)
            The next control ``u = Cr ξ``.

        Raises
        ------
        ValueError
            If ``y`` or ``u`` has the wrong length (from numpy's matrix products).

        Examples
        --------
        >>> comp = ReducedCompensator(-np.eye(2), np.ones((2, 3)), np.ones((1, 2)))
        >>> comp.step(np.ones(3), np.zeros(1), dt=0.1).round(4)
        array([0.5455])
        """
        y = np.asarray(y, dtype=float)
        if self.noise:
            y = y + self.noise * self.rng.standard_normal(y.shape)
        if dt not in self._lu:
            self._lu[dt] = DenseLU(np.eye(self.order) / dt - self.Ar)
        self.xi = self._lu[dt].solve(self.xi / dt + self.Br @ (y - self.D @ u))
        return self.control()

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
        return _statespace(self.Ar - self.Br @ (self.D @ self.Cr), self.Br, -self.Cr)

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
        return _closed_loop(plant, self.statespace(), max_states)


def _statespace(A: np.ndarray, B: np.ndarray, C: np.ndarray):
    """``control.StateSpace(A, B, C, 0)`` of a compensator: inputs ``y[j]``, outputs ``u[i]``, states ``xc[k]``."""
    import control

    return control.StateSpace(A, B, C, np.zeros((C.shape[0], B.shape[1])),
                              inputs=[f"y[{j}]" for j in range(B.shape[1])],
                              outputs=[f"u[{i}]" for i in range(C.shape[0])],
                              states=[f"xc[{k}]" for k in range(A.shape[0])])


def _closed_loop(plant, comp, max_states: int):
    """``control.feedback`` of the projected plant and a compensator's ``StateSpace`` (``u = −K(s) y``)."""
    import control

    if (comp.ninputs, comp.noutputs) != (plant.noutputs, plant.ninputs):
        raise ControlDimension(f"the plant has {plant.ninputs} inputs and {plant.noutputs} outputs, the "
                               f"compensator {comp.noutputs} outputs and {comp.ninputs} inputs: they must match")
    ss = plant.to_statespace(max_states)
    loop = control.feedback(ss, comp)
    loop.set_states(ss.state_labels + comp.state_labels)  # feedback() renumbers them all x[i]
    return loop


@checked_arguments
def reduce_lqg(sys, K, L, ZX: np.ndarray, ZP: np.ndarray, order: int, *, feedthrough=None, noise: float = 0.0,
               seed: int = 0) -> ReducedCompensator:
    """LQG balanced truncation (Jonckheere–Silverman) by the square-root method on low-rank factors.

    With ``X ≈ ZX ZXᵀ`` (regulator) and ``P ≈ ZP ZPᵀ`` (filter), the SVD
    ``ZXᵀ M ZP = U Σ Vᵀ`` gives the LQG characteristic values ``Σ`` and the projections
    ``V_r = ZP V₁ Σ₁^{-1/2}``, ``W_r = ZX U₁ Σ₁^{-1/2}`` (``W_rᵀ M V_r = I``; both in ``ker Gᵀ``,
    so the pressure drops out); the reduced compensator is ``(W_rᵀ (A − BK − LC) V_r, W_rᵀ L,
    −K V_r)``.  Valid for unstable plants.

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
    order : int
        Reduced order ``r``, at most the number of non-zero characteristic values.
    feedthrough : ndarray, (n_a, n_r), optional
        ``D`` of the plant's measured output (default ``sys.D``).
    noise : float
        Standard deviation of the measurement noise added in :meth:`ReducedCompensator.step`.
    seed : int
        Seed of that noise.

    Returns
    -------
    ReducedCompensator
        The reduced compensator, with the characteristic values ``Σ`` as ``.hsv``.

    Raises
    ------
    ValueError
        If ``order`` is not in ``[1, number of characteristic values]``.
    ControlArgument
        If an argument is unknown.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.3], seed=0)
    >>> K, S, _ = sys.lqr(lam=1.0)
    >>> L, P, _ = sys.lqe(rv=0.1)
    >>> red = reduce_lqg(sys, K, L, S.Z, P.Z, order=4)
    >>> red.order, bool(np.all(np.diff(red.hsv) <= 0))
    (4, True)
    """
    ZX, ZP = compress_columns(ZX), compress_columns(ZP)
    Um, s, Vh = np.linalg.svd(ZX.T @ sys.operator.apply_M(ZP), full_matrices=False)
    if not 1 <= order <= s.size:
        raise ValueError(f"order must be in [1, {s.size}], got {order}")
    sr = s[:order] ** -0.5
    Vr = ZP @ (Vh[:order].T * sr)
    Wr = ZX @ (Um[:, :order] * sr)
    AVr = sys.operator.apply_A(Vr) - sys.B @ (K @ Vr) - L @ (sys.C @ Vr)
    return ReducedCompensator(Wr.T @ AVr, Wr.T @ L, -K @ Vr, feedthrough=sys.D if feedthrough is None else feedthrough,
                              hsv=s, noise=noise, seed=seed)
