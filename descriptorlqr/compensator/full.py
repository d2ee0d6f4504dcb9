"""The full-order LQG compensator: a Kalman observer on the saddle-point layer, feeding ``u = −K x̂``.

The compensator is itself an index-2 descriptor system,

    M x̂' = (A − BK − LC) x̂ + G p + L (y − D u),   Gᵀ x̂ = 0,   u = −K x̂,

stepped by BDF2 (:mod:`~descriptorlqr.compensator.stepping`): one factorisation of
``[[A − 3M/(2dt), G], [Gᵀ, 0]]`` and a Sherman–Morrison–Woodbury update of rank ``n_r + n_a``
for ``BK + LC``.  The measured output of the flow includes the feedthrough of the boundary
control (``y = C x + D u``, see :mod:`descriptorlqr.flows.model`); the compensator removes
``D u`` since it knows ``u``.
"""

from __future__ import annotations

import numpy as np

from ..equations.api import lqr
from ..equations.filter import lqe
from ..errors import ControlArgument, ControlDimension
from ..operators import feedback_update
from ..validation import checked_arguments
from .balancing import LQGBalancing
from .dense_loop import closed_loop_statespace, compensator_statespace
from .reduced import ReducedCompensator, reduce_lqg
from .stepping import SteppedCompensator

__all__ = ["LQGCompensator", "lqg"]


class LQGCompensator(SteppedCompensator):
    """Observer-based output feedback for a :class:`~descriptorlqr.DescriptorSystem`.

    It is stepped in time by BDF2 with the new measurement implicit
    (:class:`~descriptorlqr.compensator.stepping.SteppedCompensator`: ``simulate`` takes it in
    place of ``K``); :meth:`statespace` and :meth:`closed_loop` give it, and its loop, as dense
    python-control systems for small plants.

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
        Standard deviation of additive measurement noise in the steps (0: none).
    seed : int
        Seed of the measurement noise.
    factors : tuple of ndarray, optional
        ``(ZX, ZP)``, factors of the regulator and filter Riccati solutions
        (``lqr(...).S.Z``, ``lqe(...).S.Z``), for :meth:`reduce`.

    Attributes
    ----------
    order : int
        State dimension of the compensator (``n_v − n_p`` on ``ker Gᵀ``).
    xhat : ndarray, (n_v,)
        The observer state.
    regulator, estimator : LQRResult or None
        The results of the two Riccati solves (:func:`lqg` sets them: ``K``, ``S``, the
        closed-loop eigenvalues of ``A − BK``; ``L``, ``P``, those of ``A − LC``).

    Raises
    ------
    ControlDimension
        If ``K`` or ``L`` has the wrong shape, or a factor has not ``n_v`` rows.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.3], seed=0)
    >>> comp = LQGCompensator(sys, sys.lqr(lam=1.0).K, sys.lqe(rv=0.1).K)
    >>> comp.order, comp.control().shape
    (20, (2,))
    """

    def __init__(self, sys, K: np.ndarray, L: np.ndarray, feedthrough: np.ndarray | None = None,
                 noise: float = 0.0, seed: int = 0, factors: tuple | None = None):
        from ..interop import as_system  # the front end imports this module: a python-control system converted here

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
        if factors is not None and any(np.shape(Z)[0] != sys.n_v for Z in factors):
            raise ControlDimension(f"the factors must have {sys.n_v} rows, got shapes {[np.shape(Z) for Z in factors]}")
        self._factors = factors
        self._balancing = None
        self.regulator = self.estimator = None
        # BK + LC of every step's solve, as the low-rank update [B L][K; C]
        self._update = feedback_update(np.vstack([self.K, sys.C]), np.hstack([sys.B, self.L]), False)
        self.reset()

    @classmethod
    def from_results(cls, sys, regulator, estimator, **options) -> LQGCompensator:
        """The compensator of an ``lqr`` and an ``lqe`` result, keeping both and their factors.

        Parameters
        ----------
        sys : DescriptorSystem or control.StateSpace
            The plant.
        regulator, estimator : LQRResult
            Of :func:`~descriptorlqr.lqr` (``K``) and :func:`~descriptorlqr.lqe` (``L``).
        **options
            ``feedthrough``, ``noise``, ``seed`` of the constructor.

        Returns
        -------
        LQGCompensator
            With ``regulator``, ``estimator`` and, where both kept their factor, the factors.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> sys = random_ode(20, unstable=[0.3], seed=0)
        >>> comp = LQGCompensator.from_results(sys, sys.lqr(lam=1.0), sys.lqe(rv=0.1))
        >>> comp.reduce(error_bound=1e-2).order
        8
        """
        factors = None if regulator.S is None or estimator.S is None else (regulator.S.Z, estimator.S.Z)
        comp = cls(sys, regulator.K, estimator.K, factors=factors, **options)
        comp.regulator, comp.estimator = regulator, estimator
        return comp

    @property
    def balancing(self) -> LQGBalancing:
        """The LQG balancing of the two factors (compressed and decomposed once, on first use).

        Raises
        ------
        ControlArgument
            If the compensator has no factors.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> comp = lqg(random_ode(20, unstable=[0.3], seed=0), lam=1.0, rv=0.1)
        >>> bool(comp.balancing.values[0] >= comp.balancing.values[-1])
        True
        """
        if self._factors is None:
            raise ControlArgument("this compensator has no Riccati factors to reduce: build it with lqg(), or give "
                                  "LQGCompensator(..., factors=(S.Z, P.Z)) from lqr and lqe")
        if self._balancing is None:
            self._balancing = LQGBalancing(self.sys, *self._factors)
        return self._balancing

    def reduce(self, order: int | None = None, *, error_bound: float | None = None,
               check: bool = True) -> ReducedCompensator:
        """The reduced compensator of LQG balanced truncation (:func:`~descriptorlqr.compensator.reduce_lqg`).

        The factors are balanced once per compensator (:attr:`balancing`); the reduced one keeps
        this one's feedthrough, noise and seed.

        Parameters
        ----------
        order : int, optional
            The reduced order.
        error_bound : float, optional
            Instead of ``order``: the largest error bound ``ε_r`` allowed.
        check : bool
            Refuse a reduced compensator whose loop with this plant is not stable (default).

        Returns
        -------
        ReducedCompensator
            With ``.hsv``, ``.error_bound`` and (with ``check``) ``.loop``.

        Raises
        ------
        ControlArgument
            If the compensator has no factors.
        StabilityError
            With ``check``, if the loop with the plant is not stable.
        ValueError
            For an order out of range, or neither or both of ``order`` and ``error_bound``.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> comp = lqg(random_ode(20, unstable=[0.3], seed=0), lam=1.0, rv=0.1)
        >>> red = comp.reduce(error_bound=1e-2)
        >>> red.order, red.loop.unstable.size
        (8, 0)
        """
        balancing = self.balancing  # refuses a compensator without factors, by name
        return reduce_lqg(self.sys, self.K, self.L, *self._factors, order, error_bound=error_bound, check=check,
                          feedthrough=self.D, noise=self.noise, seed=self.seed, balancing=balancing)

    @property
    def order(self) -> int:
        """State dimension of the compensator (``n_v − n_p`` on ``ker Gᵀ``)."""
        return self.sys.nstates

    @property
    def xhat(self) -> np.ndarray:
        """The observer state (a velocity field in ``ker Gᵀ``)."""
        return self._s

    def _state_size(self) -> int:
        return self.sys.n_v

    def _apply_E(self, s: np.ndarray) -> np.ndarray:
        return self.sys.operator.apply_M(s)

    def _solve(self, c: float, rhs: np.ndarray) -> np.ndarray:
        # (c M − A + BK + LC) x = rhs  <=>  (A − c M − [B L][K; C]) x = −rhs, in ker Gᵀ
        return self.sys.operator.solve(-c, -rhs, transpose=False, update=self._update)

    def _input_matrix(self) -> np.ndarray:
        return self.L

    def _output(self, s: np.ndarray) -> np.ndarray:
        return -self.K @ s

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
        return compensator_statespace(p.A - p.B @ Kh - Lh @ (p.C - self.D @ Kh), Lh, Kh)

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
        return closed_loop_statespace(self.sys if plant is None else plant, self.statespace(max_states), max_states)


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
        The compensator with ``K`` and ``L``, the two results as ``regulator`` and ``estimator``,
        and their factors (where the solves kept them) for :meth:`LQGCompensator.reduce`.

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
    regulator = lqr(sys, Q=Q, R=R, lam=lam, method=method, **kwargs)
    estimator = lqe(sys, Bw=Bw, qw=qw, rv=rv, QN=QN, RN=RN, method=method, **kwargs)
    return LQGCompensator.from_results(sys, regulator, estimator, feedthrough=feedthrough, noise=noise, seed=seed)
