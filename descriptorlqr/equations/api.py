"""``lqr`` and ``care``: argument checks, the choice of method, and the certified result.

Every method ends in :func:`~descriptorlqr.equations.certify.finish_lqr`: the residual is
recomputed from the returned factor and the original operators, it decides convergence, and the
closed loop is checked to have no eigenvalue in the closed right half-plane.
"""

from __future__ import annotations

import numpy as np

from ..choices import BACKENDS, DENSE_SOLVERS, METHODS
from ..errors import ControlArgument, ConvergenceError
from ..linalg.threads import openblas_single_thread
from ..spectrum import refuse_search_options
from ..validation import checked_arguments, feedback_matrix
from .dense import dense_riccati
from .newton import newton_adi
from .options import DenseOptions, RunOptions, method_options
from .radi import radi_lqr
from .results import LQRResult
from .weights import LOW_RANK_SHARE, Weights, weights

__all__ = ["lqr", "care", "DENSE_LQR_MAX_STATES", "DENSE_MAX_STATES", "choose_method"]

#: ``method='auto'`` solves systems with at most this many states densely (``control.care`` on
#: the projected model, ``O(n³)``) and larger ones by RADI: the crossover measured by
#: ``benchmarks/dense_crossover.py`` (``docs/benchmarks.md``).
DENSE_LQR_MAX_STATES = 250
#: ``method='auto'`` solves a weight of high rank densely up to this many states (the projected
#: model's limit): the large-scale methods need a low-rank one.
DENSE_MAX_STATES = 3000


def choose_method(sys, method: str, K0=None, weight_rank: int | None = None) -> str:
    """The method ``lqr`` runs: ``method`` itself, or for ``'auto'`` newton-adi with a ``K0``,
    dense up to :data:`DENSE_LQR_MAX_STATES` states (or, for a weight of rank above
    :data:`~descriptorlqr.equations.weights.LOW_RANK_SHARE` of the states, up to
    :data:`DENSE_MAX_STATES`) and RADI beyond.  python-control's names ``'slycot'`` and
    ``'scipy'`` are the dense method, and its default ``None`` is ``'auto'``."""
    method = "auto" if method is None else method
    if not isinstance(method, str) or method not in METHODS + DENSE_SOLVERS:
        raise ControlArgument(f"method must be one of {METHODS + DENSE_SOLVERS}, got {method!r}")
    if method in DENSE_SOLVERS:
        return "dense"
    if method != "auto":
        return method
    if K0 is not None:
        return "newton-adi"
    if sys.nstates <= DENSE_LQR_MAX_STATES:
        return "dense"
    high_rank = weight_rank is not None and weight_rank > LOW_RANK_SHARE * sys.nstates
    return "dense" if high_rank and sys.nstates <= DENSE_MAX_STATES else "radi"


@checked_arguments
def lqr(sys, Q=None, R=None, N=None, *, lam: float | None = None, Qy=None, Q_factor=None, integral_action=None,
        K0: np.ndarray | None = None, method: str | None = "auto", tol: float = 1e-10, maxiter: int | None = None,
        shifts="auto", num_shifts: int | None = None, kchange_tol: float | None = None,
        line_search: bool | None = None, adi_tol: float | str | None = None, adi_maxiter: int | None = None,
        adi_kchange_tol: float | None = None, checkpoint=None, backend: str | None = None, verbose: bool = False,
        progress: bool | None = None, on_failure: str = "raise", factor: bool | str = "auto",
        search_shifts=()) -> LQRResult:
    """Riccati feedback ``u = −K z`` of the descriptor system, in the style of ``control.lqr``.

    The cost is ``∫ zᵀ Q z + uᵀ R u + 2 zᵀ N u dt``, by default the paper's ``∫ λ‖y‖² + ‖u‖² dt``
    with ``λ = 1``.  The returned tuple also has ``.history``
    (:class:`~descriptorlqr.equations.results.LQRHistory`): the method, the iteration's and the
    certified residual, the closed-loop check, timings.

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The system; or python-control's matrices ``A, B`` in its place (an ODE ``ẋ = Ax + Bu``,
        ``lqr(A, B, Q, R[, N])``; :mod:`descriptorlqr.interop`).
    Q : float or array_like or sparse, optional
        State weight ``zᵀ Q z`` as in ``control.lqr``: symmetric positive semidefinite ``n_v × n_v``
        (singular allowed), a number ``q`` meaning ``q I``.  The large-scale methods work with its
        factor ``Q = F Fᵀ``, computed from its non-zero block (:mod:`~descriptorlqr.equations.weights`):
        a low-rank or sparse ``Q`` suits them; ``method='auto'`` solves one of high rank densely.
    R : float or array_like, optional
        SPD ``n_r × n_r`` input weight (default ``I``; a number ``r`` is ``r I``).
    N : array_like, optional
        Cross weight ``2 zᵀ N u`` (``n_v × n_r``), with ``Q − N R⁻¹ Nᵀ`` positive semidefinite: it
        moves into the dynamics as the feedback ``A − B R⁻¹ Nᵀ`` (a low-rank update of the operator).
    lam : float, optional
        The paper's output weight ``λ > 0`` (``Qy = λ I``; default 1).
    Qy : array_like, optional
        Output weight ``yᵀ Qy y`` (SPD ``n_a × n_a``).
    Q_factor : array_like, optional
        A factor ``F`` (``n_v × k``) of the state weight ``Q = F Fᵀ``: the large-scale form.
    integral_action : array_like, optional
        As in ``control.lqr``: a ``k × n_v`` matrix ``C_i`` whose integrals ``ξ' = C_i z`` are added to
        the state (``Q`` then weighs ``(z, ξ)``, ``(n_v + k)`` square, and ``K`` has ``n_v + k``
        columns).  The mass matrix and the constraint extend by the identity and zeros.
    K0 : ndarray, optional
        Initial stabilising feedback for Newton–ADI (default: computed from the Bernoulli
        equation when the open loop is unstable, see the history's ``K0_source``).
    method : {'auto', 'newton-adi', 'radi', 'dense', 'slycot', 'scipy', None}
        ``'auto'`` (default; python-control's ``None`` is the same): ``'dense'`` up to
        :data:`DENSE_LQR_MAX_STATES` states, ``'radi'`` beyond (faster than Newton–ADI on the
        paper's grid, ``docs/benchmarks.md``),
        ``'newton-adi'`` when ``K0`` is given.  ``'newton-adi'`` is Algorithm 2 of the paper
        (inexact by default),
        ``'dense'`` is ``control.care`` on the projected model; python-control's ``'slycot'`` and
        ``'scipy'`` are the dense method started by that solver.  The history records the choice.
    tol : float
        Relative Riccati residual tolerance in (0, 1), met by the certified residual.
    maxiter : int, optional
        Newton steps (default 30) or RADI steps (default 3000) at most.
    shifts : str or array_like
        ``'auto'`` (default: ``'cached-hamiltonian'`` for RADI, ``'penzl'`` for Newton–ADI),
        ``'penzl'`` (both iterative methods: Penzl shifts, cycled), ``'projection'`` (Newton–ADI),
        ``'hamiltonian'`` (RADI: renewed from the projected Hamiltonian after each pass, each a new
        factorisation), ``'cached-hamiltonian'`` (RADI: those shifts, each replaced by the
        nearest shift already factorised, starting from Penzl's; new factorisations only where
        one costs less than :data:`~descriptorlqr.equations.cached_shifts.REFACTOR_PAYS` solves), or
        given shifts in the open left half-plane.
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}, optional
        Solve with this sparse direct solver (a copy of the system with a fresh operator;
        ``sys`` itself is not changed).  Not for a system with an operator of the user's.
    verbose : bool
        Print a line per Newton step (every 50 RADI steps; one for the dense method) instead of
        the progress bar.  The lines go to ``logging`` (logger ``descriptorlqr``, INFO) either way.
    progress : bool, optional
        Progress bar of the iterative methods (residual digits gained): ``None`` (default) when
        standard error is a terminal or in a Jupyter kernel, ``True`` always, ``False`` never
        (:mod:`descriptorlqr.progress`).
    on_failure : {'raise', 'warn'}
        A result whose certificate misses ``tol`` raises :class:`ConvergenceError` (with the
        history and the result) or is returned with a ``RuntimeWarning``.
    factor : {'auto', True, False}
        Return the factor ``S`` (``False``: ``S`` is ``None``; the iterative methods then keep no
        factor and their certificate is an estimate, the dense one certifies its small factor).
        ``'auto'`` (default) is ``True``, except that RADI drops the factor once it and the
        certificate's arrays would outgrow 25 % of the memory available at its start
        (:data:`~descriptorlqr.equations.iteration.AUTO_FACTOR_SHARE`) and goes on as with ``False``
        (``history.factor_dropped``; with a ``checkpoint`` it keeps none).  Otherwise (``True``,
        or Newton–ADI) a factor past 40 % of that memory
        (:data:`~descriptorlqr.equations.iteration.FACTOR_MEMORY_SHARE`) stops the run with a
        :class:`ConvergenceError` that names ``factor=False``.
    num_shifts : int, optional
        Shifts a strategy computes at most (default 20; fewer where the factorisation cache
        cannot hold them).  Not with given shifts.
    kchange_tol : float, optional
        Newton–ADI: also stop when ``‖K_m − K_{m−1}‖_F / ‖K_m‖_F`` is below this (the paper's
        rule); the result counts as converged only if its certified residual meets ``tol`` too.
    line_search : bool, optional
        Newton–ADI: exact line search on each Newton step (default: on for the forcing rules of
        ``adi_tol``, off for a fixed one).
    adi_tol : float or {'quadratic', 'superlinear', 'linear', 'exact'}, optional
        Newton–ADI: the inner ADI's tolerance, a number in (0, 1), ``'exact'`` (``tol / 10``, the
        paper's Algorithm 2) or an inexact-Newton forcing rule (default ``'quadratic'``, with line
        search); see :func:`~descriptorlqr.equations.newton.newton_adi`.
    adi_maxiter : int, optional
        Newton–ADI: ADI steps per Newton step at most (default 2000).
    adi_kchange_tol : float, optional
        Newton–ADI: also stop each ADI when the relative change of its accumulated ``K`` is below
        this (the paper's ``tol_ADI``).
    checkpoint : path, optional
        The iterative methods: an ``.npz`` file written as the run goes (Newton–ADI after every
        step, RADI every minute and when it stops unconverged; RADI needs ``factor=False``) and
        resumed when it exists and fits this system and weight (``K0_source = 'checkpoint'``).
    search_shifts : sequence of complex
        Where else to look for unstable eigenvalues (see
        :func:`~descriptorlqr.spectrum.unstable_eigenpairs`) and closed-loop ones: systems of more
        than :data:`~descriptorlqr.spectrum.DENSE_EIG_MAX_STATES` states only (smaller ones are
        analysed densely, every eigenvalue found, and refuse them), and not the dense method.

    Returns
    -------
    K : ndarray, (n_r, n_v)
        ``R⁻¹(Bᵀ X M + Nᵀ)`` of the certified solution.
    S : LowRankFactor or ndarray or None
        ``X ≈ S.Z S.Zᵀ``; python-control's dense ``X`` when the system came as matrices or a
        ``StateSpace``.
    E : ndarray
        Closed-loop finite eigenvalues sorted by decreasing real part: all of them for systems of
        at most :data:`~descriptorlqr.spectrum.DENSE_EIG_MAX_STATES` states, else the
        :data:`~descriptorlqr.spectrum.CLOSED_LOOP_COUNT` rightmost found.

    Raises
    ------
    ControlArgument, ControlDimension
        For invalid arguments (named in the message); subclasses of python-control's.
    ConvergenceError
        If the certified residual misses ``tol`` (``on_failure='raise'``), or the Bernoulli
        start or an eigenvalue search fails.
    StabilityError
        If the system is not stabilisable, ``K0`` does not stabilise, or the result does not.
    SolverError
        If a saddle-point matrix cannot be factorised, or (:class:`ShiftError`) a feedback solve
        stays inaccurate at every shift it is moved to.
    ValueError
        If no ADI shifts can be chosen (the pencil has no stable Ritz values).

    Notes
    -----
    The keywords become :mod:`~descriptorlqr.equations.options` objects once; a keyword that the
    method which runs would not use (an option of Newton–ADI for RADI, ``maxiter`` for the dense
    method, ``num_shifts`` with given shifts, ...) is refused by name, saying when
    ``method='auto'`` chose the method.  Discrete-time systems are refused (python-control's
    ``dlqr`` solves them).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(30, unstable=[0.4, 0.1 + 2j], seed=1)
    >>> K, S, E = res = lqr(sys, lam=2.0)
    >>> res.history.method, bool(E.real.max() < 0), res.history.certified_residual < 1e-10
    ('dense', True, True)
    """
    sys = sys if integral_action is None else sys.with_integrators(integral_action)
    return _lqr(sys, weights(sys, Q, R, lam, N, Qy=Qy, Q_factor=Q_factor), K0=K0, method=method, tol=tol,
                maxiter=maxiter, shifts=shifts, num_shifts=num_shifts, kchange_tol=kchange_tol,
                line_search=line_search, adi_tol=adi_tol, adi_maxiter=adi_maxiter, adi_kchange_tol=adi_kchange_tol,
                checkpoint=checkpoint, backend=backend, verbose=verbose, progress=progress, on_failure=on_failure,
                factor=factor, search_shifts=search_shifts)


def _lqr(sys, weight: Weights, *, K0, method, tol, maxiter, shifts, num_shifts, kchange_tol, line_search, adi_tol,
         adi_maxiter, adi_kchange_tol, checkpoint, backend, verbose, progress, on_failure, factor,
         search_shifts) -> LQRResult:
    """:func:`lqr` once the system and its weights are known."""
    run_options = RunOptions(tol=tol, factor=factor, checkpoint=checkpoint, progress=progress, verbose=verbose,
                             on_failure=on_failure, search_shifts=search_shifts)
    K0 = None if K0 is None else feedback_matrix(sys, K0)
    auto = method in ("auto", None)
    name = choose_method(sys, method, K0, weight.rank(sys))
    if K0 is not None and name != "newton-adi":
        raise ControlArgument(f"method={name!r} computes its own start: pass K0 with method='newton-adi'")
    options = method_options(name, chosen_by_auto=auto, shifts=shifts, maxiter=maxiter,
                             num_shifts=num_shifts, kchange_tol=kchange_tol, line_search=line_search, adi_tol=adi_tol,
                             adi_maxiter=adi_maxiter, adi_kchange_tol=adi_kchange_tol)
    if method in DENSE_SOLVERS:
        options = DenseOptions(solver=method)
    if name != "dense":
        refuse_search_options(sys, search_shifts=run_options.search_shifts)
        if weight.is_zero(sys):
            chosen = " (chosen by method='auto' for this size)" if auto else ""
            raise ControlArgument(f"the state weight is zero: {name}{chosen} measures its residual relative to the "
                                  "weight and cannot. The LQR feedback is then the smallest stabilising one, the "
                                  "Bernoulli feedback of dl.stabilize(sys) (K = 0 for a stable system); "
                                  "method='dense' solves it for a small system")
    else:
        for keyword in ("checkpoint", "search_shifts"):
            if getattr(run_options, keyword):
                chosen = " (method='auto' chose 'dense' for this system)" if auto else ""
                raise ControlArgument(f"the dense method computes every eigenvalue in one step: it takes no "
                                      f"{keyword}{chosen}")
    if backend is not None:
        if not sys.operator_is_builtin:
            raise ControlArgument("backend chooses the solver of the built-in operators: this system has an operator "
                                  "of its own (sys.with_backend(name) makes a copy with a built-in one)")
        if backend not in BACKENDS:
            raise ControlArgument(f"backend must be one of {BACKENDS}, got {backend!r}")
        sys = sys.with_backend(backend)  # a new operator: the caller's system keeps its own
    problem = weight.system(sys)  # the same operator, outputs and inputs carrying Q and R
    try:
        with openblas_single_thread():
            if name == "dense":
                res = dense_riccati(problem, weight.lam, run_options, options)
            elif name == "radi":
                res = radi_lqr(problem, weight.lam, options, run_options)
            else:
                res = newton_adi(problem, weight.lam, options, run_options,
                                 K0=None if K0 is None else weight.scaled_feedback(K0))
    except ConvergenceError as exc:
        if exc.result is not None:
            exc.result = _unscaled(exc.result, weight, sys)
        raise
    return _unscaled(res, weight, sys)


def _unscaled(res: LQRResult, weight: Weights, sys) -> LQRResult:
    """The result for the original inputs, with the weights and the fingerprints of what was solved in the history."""
    res.history.weights = weight.describe()
    res.history.fingerprints = {"system": sys.fingerprint(), "weights": weight.fingerprint()}
    if not weight.changes_feedback:
        return res
    return LQRResult(weight.feedback(res.K), res.S, res.E, res.history)


@checked_arguments
def care(sys, Q=None, R=None, S=None, *, stabilizing: bool = True, **kwargs):
    """Solve the projected GARE, like ``control.care``: returns ``(S, E, K)`` in the place of its ``(X, L, G)``.

    ``S`` is the low-rank factor of ``X``; python-control's matrix form ``care(A, B, Q[, R, S, E])``
    (:mod:`descriptorlqr.interop`) returns the dense ``X`` of
    ``AᵀXE + EᵀXA − (EᵀXB + S)R⁻¹(BᵀXE + Sᵀ) + Q = 0`` instead.

    Parameters
    ----------
    sys : DescriptorSystem or control.StateSpace
        The system; or the matrices ``A, B`` in its place, and then ``E`` (symmetric positive
        definite: the mass matrix) after ``S``.
    Q : float or ndarray, optional
        State weight, as in :func:`lqr` (``Qy``, ``Q_factor`` and ``lam`` are taken as keywords).
    R : ndarray, optional
        Input weight, as in :func:`lqr`.
    S : ndarray, optional
        python-control's cross term (:func:`lqr`'s ``N``).
    stabilizing : bool
        Only ``True``: the stabilising solution.
    **kwargs
        The other arguments of :func:`lqr` (``lam``, ``method``, ``tol``, ...).

    Returns
    -------
    S : LowRankFactor or ndarray
        ``X ≈ S.Z S.Zᵀ``, or python-control's dense ``X``.
    E : ndarray
        Closed-loop finite eigenvalues, sorted by decreasing real part.
    K : ndarray, (n_r, n_v)
        The feedback ``R⁻¹(Bᵀ X M + Sᵀ)``.

    Raises
    ------
    ControlArgument, ControlDimension
        For invalid arguments (named in the message), ``stabilizing=False`` among them.
    ConvergenceError
        If the certified residual misses ``tol``.
    StabilityError
        If the system is not stabilisable or the result does not stabilise.
    SolverError
        If a saddle-point matrix cannot be factorised.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> S, E, K = care(random_ode(20, unstable=[0.5], seed=0), lam=1.0)
    >>> K.shape, bool(E.real.max() < 0)
    ((2, 20), True)
    """
    if stabilizing is not True:
        raise ControlArgument("stabilizing must be True: descriptorlqr computes the stabilising solution only")
    K, X, L = lqr(sys, Q, R, S, **kwargs)
    return X, L, K
