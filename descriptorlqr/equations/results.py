"""Result types of the Riccati solvers: ``(K, S, E)`` with the evidence of the run."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["LQRHistory", "LQRResult"]


@dataclass
class LQRHistory:
    """Evidence of an LQR (or LQE) run, whatever the method.

    The solvers fill it in; each field is kept as the attribute of its name.

    Parameters
    ----------
    method : str
        ``'newton-adi'``, ``'radi'`` or ``'dense'`` (the one ``method='auto'`` chose, too).
    steps : list of dict
        Per Newton step (one entry for RADI and dense): ``residual`` (relative, ‖R(X)‖₂/‖λCᵀC‖₂,
        from the iteration's recurrence), ``kchange`` (‖K_m − K_{m−1}‖_F/‖K_m‖_F),
        ``adi_steps``, ``adi_residual``, ``rank``, ``seconds``; Newton steps also ``adi_tol``,
        ``step_length`` (of the line search) and ``fallback`` (the step was recomputed with the
        exact ADI tolerance, or the run had returned to its last safe iterate; see
        :class:`~descriptorlqr.equations.newton.NewtonKleinman`).
    certified_residual : float
        The residual recomputed from the returned factor and the original operators (see
        :mod:`descriptorlqr.equations.certify`); it decides ``converged``.  With ``factor=False``
        it is the documented estimate of :class:`~descriptorlqr.equations.certify.ResidualSketch`.
    certificate : dict
        ``residual``, ``floor`` (the residual that rounding ``X`` to double precision may cause,
        on the same scale), ``tolerance`` (the ``tol`` asked for), ``target`` (what was
        certified against: ``max(tolerance, floor)``, see :func:`~descriptorlqr.equations.certify.finish_lqr`),
        ``backward_error`` (Higham's normwise backward error, scale-free), ``method``
        (``'factored'`` or ``'sketch'``), ``rank``, ``seconds``, and ``k_consistency``
        (``‖K − BᵀXM‖/‖K‖`` between the iteration's ``K`` and that of the certified ``X``).
    conditioning : dict
        How far ``X`` and ``K`` can be from the exact ones although the residual is small:
        ``x_error`` and ``k_error`` (relative forward-error estimates), ``inverse_norm``
        (estimate of ``‖Ω⁻¹‖`` of the closed-loop Lyapunov operator), ``gap`` (distance of the
        closed-loop spectrum found from the imaginary axis) and ``method``; see
        :mod:`~descriptorlqr.equations.conditioning`.  Empty for the sketch certificate.
    closed_loop : dict
        ``method`` (``'dense'``: all eigenvalues; ``'search'``), ``max_real`` (largest real
        part found), ``count`` (eigenvalues found), ``seconds``.
    K0_source : str
        ``'zero'`` (stable open loop), ``'bernoulli'`` (computed automatically),
        ``'bernoulli-shifted'`` (the shifted equation of
        :data:`~descriptorlqr.equations.bernoulli.MARGINAL_SHIFT`, for eigenvalues on the
        imaginary axis), ``'user'``, ``'checkpoint'`` or ``'none'`` (dense method).
    open_loop_unstable : ndarray
        Unstable finite eigenvalues found when ``K0`` was computed automatically.
    shifts : ndarray
        ADI shifts used (after keeping them away from ``−λ`` for those eigenvalues).
    timings : dict
        Seconds per phase (``initial_feedback``, ``shifts``, ``newton`` or ``radi`` or
        ``dense``, ``certificate``, ``closed_loop``).
    profile : dict
        Per phase of ``timings``: wall seconds, solve calls, solved columns, solve seconds,
        factorisations, factorisation seconds and the rest (``other_seconds``); see
        :mod:`descriptorlqr.equations.profile`.
    solver : dict
        Factor-cache statistics of the saddle-point layer.
    converged : bool
        The iteration met its stopping rule **and** the certificate meets the tolerance.
    shift_memory : dict
        Bytes of one real factorisation, the cache budget, the number of shifts chosen to fit it
        and ``fit``, how many shifts the budget holds (the cap of ``'cached-hamiltonian'``).
    factor_dropped : dict
        Empty, or (RADI with ``factor='auto'``) the ``step`` at which the factor outgrew the
        memory guard and the ``bytes`` it held then: the run went on without it, ``S`` is
        ``None`` and the certificate is the sketch estimate.
    weights : dict
        The form of ``Q`` (``'lam'``, ``'output'``, ``'state factor'``), ``lam`` as solved, and
        ``R`` (``'identity'`` or ``'matrix'``); see :mod:`descriptorlqr.equations.weights`.
    backend : str
        The operator's sparse direct solver (or the name a user's operator gives itself).
    fingerprints : dict
        ``system``: :meth:`~descriptorlqr.DescriptorSystem.fingerprint` of the system solved
        (before its weights), ``weights``: a SHA-256 of the weights' content; result files carry
        them, and :func:`~descriptorlqr.io.load_result` refuses a file of another system.

    Attributes
    ----------
    residuals : list of float
        Relative Riccati residual after each step, from the iteration.
    final_residual : float
        The iteration's last relative residual (NaN without steps).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> h = random_ode(20, unstable=[0.5], seed=0).lqr(lam=1.0, method="radi").history
    >>> h.method, h.converged, h.certified_residual < 1e-10, h.K0_source
    ('radi', True, True, 'bernoulli')
    """

    method: str = ""
    steps: list = field(default_factory=list)
    certified_residual: float = float("nan")
    certificate: dict = field(default_factory=dict)
    conditioning: dict = field(default_factory=dict)
    closed_loop: dict = field(default_factory=dict)
    K0_source: str = "zero"
    open_loop_unstable: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    shifts: np.ndarray = field(default_factory=lambda: np.zeros(0, complex))
    timings: dict = field(default_factory=dict)
    profile: dict = field(default_factory=dict)
    solver: dict = field(default_factory=dict)
    converged: bool = False
    shift_memory: dict = field(default_factory=dict)
    factor_dropped: dict = field(default_factory=dict)
    weights: dict = field(default_factory=dict)
    backend: str = ""
    fingerprints: dict = field(default_factory=dict)

    @property
    def residuals(self) -> list[float]:
        """Relative Riccati residual after each step, from the iteration."""
        return [s["residual"] for s in self.steps]

    @property
    def final_residual(self) -> float:
        """The iteration's last relative residual (see :attr:`certified_residual` for the recomputed one)."""
        return self.steps[-1]["residual"] if self.steps else float("nan")

    def table(self) -> str:
        """The convergence table as text, with the certificate below it.

        Returns
        -------
        str
            One line per step (residual, change of ``K``, ADI steps, rank, seconds), then the
            certified residual and the method.

        Examples
        --------
        >>> from descriptorlqr.synthetic import random_ode
        >>> h = random_ode(20, unstable=[0.5], seed=0).lqr(lam=1.0, method="dense").history
        >>> print(h.table().splitlines()[0])
         step   rel. residual   rel. K change   ADI steps   rank   time [s]
        """
        lines = [" step   rel. residual   rel. K change   ADI steps   rank   time [s]"]
        for i, s in enumerate(self.steps, 1):
            lines.append(f"{i:5d}   {s['residual']:13.3e}   {s['kchange']:13.3e}   {s['adi_steps']:9d}   "
                         f"{s['rank']:4d}   {s['seconds']:8.2f}")
        if self.certificate:
            lines.append(f"certified residual {self.certified_residual:.3e} ({self.certificate['method']}, "
                         f"rounding floor {self.certificate['floor']:.1e}); method {self.method}")
        if self.conditioning:
            lines.append(f"forward error estimate: X {self.conditioning['x_error']:.1e}, "
                         f"K {self.conditioning['k_error']:.1e} ({self.conditioning['method']})")
        return "\n".join(lines)


class LQRResult(tuple):
    """``(K, S, E)`` like ``control.lqr``, with ``.K``, ``.S``, ``.E`` and ``.history``.

    ``E`` holds all finite closed-loop eigenvalues for small systems and the
    :data:`~descriptorlqr.spectrum.CLOSED_LOOP_COUNT` rightmost found for large ones, sorted by
    decreasing real part.  :func:`~descriptorlqr.lqe` returns one too, with ``(L, P, E)``.

    Parameters
    ----------
    K : ndarray, (n_r, n_v)
        The feedback (the observer gain ``(n_v, n_a)`` for :func:`~descriptorlqr.lqe`).
    S : LowRankFactor or None
        ``X ≈ S.Z S.Zᵀ``, or ``None`` when the factor was not kept (``factor=False``).
    E : ndarray
        Closed-loop finite eigenvalues.
    history : LQRHistory
        The evidence of the run.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> res = random_ode(20, unstable=[0.5], seed=0).lqr(lam=1.0)
    >>> K, S, E = res
    >>> K is res.K, res.history.method
    (True, 'dense')
    """

    def __new__(cls, K, S, E, history):
        obj = super().__new__(cls, (K, S, E))
        obj.K, obj.S, obj.E, obj.history = K, S, E, history
        return obj

    def __repr__(self) -> str:
        h = self.history
        factor = "None" if self.S is None else f"rank {self.S.rank}"
        rightmost = f", max Re(E) {self.E.real.max():.3g}" if np.size(self.E) else ""
        return (f"LQRResult(K {self.K.shape}, S {factor}, E {np.size(self.E)} eigenvalues{rightmost}; "
                f"method {h.method!r}, converged {h.converged}, certified residual {h.certified_residual:.2e})")
