"""``lqr`` and ``care``: argument checks, the choice of method, and the certified result.

Every method ends in :func:`~descriptorlqr.equations.certify.finish_lqr`: the residual is
recomputed from the returned factor and the original operators, it decides convergence, and the
closed loop is checked to have no eigenvalue in the closed right half-plane.
"""

from __future__ import annotations

import numbers

import numpy as np

from ..errors import ControlArgument, ConvergenceError
from ..linalg.threads import openblas_single_thread
from ..validation import checked_arguments, feedback_matrix, positive
from .dense import dense_riccati
from .newton import newton_adi
from .radi import radi_lqr
from .results import LQRResult
from .weights import Weights, weights

__all__ = ["lqr", "care", "METHODS", "DENSE_LQR_MAX_STATES", "choose_method"]

METHODS = ("auto", "newton-adi", "radi", "dense")
#: ``method='auto'`` solves systems with at most this many states densely (``control.care`` on
#: the projected model, ``O(n³)``) and larger ones by RADI.  Measured on the benchmark machine
#: (``benchmarks/dense_crossover.py``, see ``docs/benchmarks.md``): see there for the crossover.
DENSE_LQR_MAX_STATES = 250
#: Options that only one method takes (besides the common arguments of :func:`lqr`).
METHOD_OPTIONS = {
    "newton-adi": {"kchange_tol", "adi_tol", "line_search", "adi_maxiter", "adi_kchange_tol", "num_shifts",
                   "checkpoint"},
    "radi": {"num_shifts", "checkpoint"},
    "dense": set(),
}
#: Shift strategies each method knows (an array of shifts works for both iterative methods).
SHIFT_STRATEGIES = {"newton-adi": ("auto", "penzl", "projection"),
                    "radi": ("auto", "cached-hamiltonian", "penzl", "hamiltonian"), "dense": ("auto", "penzl")}
#: What ``shifts='auto'`` means for each method.
DEFAULT_SHIFTS = {"newton-adi": "penzl", "radi": "cached-hamiltonian", "dense": "auto"}
#: Steps at most when ``maxiter`` is not given: Newton steps, RADI steps.
DEFAULT_MAXITER = {"newton-adi": 30, "radi": 3000}


def choose_method(sys, method: str, K0=None) -> str:
    """The method ``lqr`` runs: ``method`` itself, or for ``'auto'`` newton-adi with a ``K0``,
    dense up to :data:`DENSE_LQR_MAX_STATES` states and RADI beyond."""
    if method not in METHODS:
        raise ControlArgument(f"method must be one of {METHODS}, got {method!r}")
    if method != "auto":
        return method
    if K0 is not None:
        return "newton-adi"
    return "dense" if sys.nstates <= DENSE_LQR_MAX_STATES else "radi"


def _shifts(method: str, shifts):
    if isinstance(shifts, str):
        if shifts not in SHIFT_STRATEGIES[method]:
            raise ControlArgument(f"shifts={shifts!r} is not a strategy of method={method!r} (it knows "
                                  f"{SHIFT_STRATEGIES[method]} or an array of shifts)")
        return DEFAULT_SHIFTS[method] if shifts == "auto" else shifts
    if method == "dense":
        raise ControlArgument("method='dense' uses no shifts: leave shifts at its default")
    try:
        p = np.asarray(shifts, dtype=complex).ravel()
    except (TypeError, ValueError):
        raise ControlArgument(f"shifts must be a strategy name or complex numbers, got {shifts!r}") from None
    if p.size == 0 or not np.all(np.isfinite(p)) or np.any(p.real >= 0):
        raise ControlArgument(f"shifts must be finite and in the open left half-plane, got {p}")
    return p


@checked_arguments
def lqr(sys, Q=None, R=None, *, lam: float | None = None, N=None, K0: np.ndarray | None = None,
        method: str = "auto", tol: float = 1e-10, maxiter: int | None = None, shifts="auto",
        backend: str | None = None, verbose: bool = False, progress: bool | None = None, on_failure: str = "raise",
        factor: bool | str = "auto", search_shifts=(), **options) -> LQRResult:
    """Riccati feedback ``u = −K z`` of the descriptor system, in the style of ``control.lqr``.

    The cost is ``½∫ yᵀ Q y + uᵀ R u dt``, by default the paper's ``½∫ λ‖y‖² + ‖u‖² dt``.
    The returned tuple also has ``.history``
    (:class:`~descriptorlqr.equations.results.LQRHistory`): the method, the iteration's and the
    certified residual, the closed-loop check, timings.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    Q : float or ndarray, optional
        Output weight: an SPD ``n_a × n_a`` matrix (``yᵀ Q y``), or a factor ``F`` of a state
        weight (``n_v × k``, ``k < n_v``: ``zᵀ F Fᵀ z``), or a number ``q`` (``q I`` on the
        outputs, the same as ``lam=q``).  Either form keeps the equation's right-hand side low
        rank (:mod:`descriptorlqr.equations.weights`).  Default ``λ I``.
    R : ndarray, optional
        SPD ``n_r × n_r`` input weight (default ``I``).
    lam : float, optional
        Output weight ``λ > 0`` of the paper's cost (default 1; not together with ``Q``).
    N : None
        A cross term is not supported (a clear error says why).
    K0 : ndarray, optional
        Initial stabilising feedback for Newton–ADI (default: computed from the Bernoulli
        equation when the open loop is unstable, see the history's ``K0_source``).
    method : {'auto', 'newton-adi', 'radi', 'dense'}
        ``'auto'`` (default): ``'dense'`` up to :data:`DENSE_LQR_MAX_STATES` states, ``'radi'``
        beyond (the fastest in every measured row of the paper's grid), ``'newton-adi'`` when
        ``K0`` is given.  ``'newton-adi'`` is Algorithm 2 of the paper (inexact by default),
        ``'dense'`` is ``control.care`` on the projected model.  The history records the choice.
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
        ``sys`` itself is not changed).
    verbose : bool
        Print a line per Newton step (every 50 RADI steps) instead of the progress bar; the dense
        method prints none.  The lines go to ``logging`` (logger ``descriptorlqr``, INFO) either way.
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
        ``'auto'`` (default) is ``True``, except that RADI drops a factor that outgrows 40 % of
        the memory available at its start and goes on as with ``False``
        (``history.factor_dropped``; with a ``checkpoint`` it keeps none).  Otherwise (``True``,
        or Newton–ADI) such a run stops with a :class:`ConvergenceError` that names ``factor=False``.
    search_shifts : sequence of complex
        Where else to look for unstable eigenvalues (large systems; see
        :func:`~descriptorlqr.spectrum.unstable_eigenpairs`) and closed-loop ones.  Not taken
        by ``method='dense'``, which computes every eigenvalue (under ``'auto'`` they are not needed).
    **options
        Options of one method: Newton–ADI takes ``adi_tol``, ``kchange_tol``, ``line_search``,
        ``adi_maxiter``, ``adi_kchange_tol``, ``num_shifts``, ``checkpoint``
        (:func:`~descriptorlqr.equations.newton.newton_adi`); RADI takes ``num_shifts`` and
        ``checkpoint`` (:func:`~descriptorlqr.equations.radi.radi_lqr`).

    Returns
    -------
    K : ndarray, (n_r, n_v)
        ``Bᵀ X M`` of the certified solution.
    S : LowRankFactor or None
        ``X ≈ S.Z S.Zᵀ``.
    E : ndarray
        Closed-loop finite eigenvalues sorted by decreasing real part: all of them for systems of
        at most :data:`~descriptorlqr.spectrum.DENSE_EIG_MAX_STATES` states, else the
        :data:`~descriptorlqr.spectrum.CLOSED_LOOP_COUNT` rightmost found.

    Raises
    ------
    ControlArgument, ControlDimension
        For invalid arguments (named in the message).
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

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(30, unstable=[0.4, 0.1 + 2j], seed=1)
    >>> K, S, E = res = lqr(sys, lam=2.0)
    >>> res.history.method, bool(E.real.max() < 0), res.history.certified_residual < 1e-10
    ('dense', True, True)
    """
    weight = weights(sys, Q, R, lam, N)
    tol = positive("tol", tol, below_one=True)
    if on_failure not in ("raise", "warn"):
        raise ControlArgument(f"on_failure must be 'raise' or 'warn', got {on_failure!r}")
    if not (isinstance(factor, bool | np.bool_) or (isinstance(factor, str) and factor == "auto")):
        raise ControlArgument(f"factor must be 'auto', True or False, got {factor!r}")
    factor = factor if isinstance(factor, str) else bool(factor)
    if progress is not None and not isinstance(progress, bool | np.bool_):
        raise ControlArgument(f"progress must be None, True or False, got {progress!r}")
    K0 = None if K0 is None else feedback_matrix(sys, K0)
    name = choose_method(sys, method, K0)
    if K0 is not None and name != "newton-adi":
        raise ControlArgument(f"method={name!r} computes its own start: pass K0 with method='newton-adi'")
    unknown = set(options) - set().union(*METHOD_OPTIONS.values())
    if unknown:
        known = sorted(set().union(*METHOD_OPTIONS.values()))
        raise ControlArgument(f"lqr(): unknown option(s) {sorted(unknown)}; besides its arguments (sys, Q, R, lam, N, "
                              "K0, method, tol, maxiter, shifts, backend, verbose, progress, on_failure, factor, "
                              f"search_shifts) it takes the method options {known}")
    foreign = set(options) - METHOD_OPTIONS[name]
    if foreign:
        chosen = f" (method='auto' chose {name!r} for this system)" if method == "auto" else ""
        raise ControlArgument(f"option(s) {sorted(foreign)} are not used by method={name!r}{chosen}")
    shifts = _shifts(name, shifts)
    if maxiter is not None and (isinstance(maxiter, bool) or not isinstance(maxiter, numbers.Integral) or maxiter < 1):
        raise ControlArgument(f"maxiter must be an integer >= 1, got {maxiter!r}")
    try:
        search_shifts = tuple(complex(s) for s in np.atleast_1d(search_shifts))
    except (TypeError, ValueError):
        raise ControlArgument(f"search_shifts must be complex numbers, got {search_shifts!r}") from None
    if not all(np.isfinite(s) for s in search_shifts):
        raise ControlArgument(f"search_shifts must be finite, got {search_shifts}")
    if name == "dense":
        if maxiter is not None:
            raise ControlArgument("method='dense' takes no maxiter")
        if search_shifts and method == "dense":
            raise ControlArgument("method='dense' computes every eigenvalue: it takes no search_shifts")
    if backend is not None:
        sys = sys.with_backend(backend)  # a new operator: the caller's system keeps its own
    problem = weight.system(sys)  # the same operator, outputs and inputs carrying Q and R
    try:
        with openblas_single_thread():
            if name == "dense":
                res = dense_riccati(problem, weight.lam, tol=tol, on_failure=on_failure)
                res = res if factor else LQRResult(res.K, None, res.E, res.history)
            else:
                common = dict(tol=tol, maxiter=maxiter or DEFAULT_MAXITER[name], shifts=shifts, verbose=verbose,
                              progress=progress, on_failure=on_failure, search_shifts=search_shifts,
                              factor=factor if name == "radi" else factor is not False)  # only RADI drops one
                if name == "radi":
                    res = radi_lqr(problem, weight.lam, **common, **options)
                else:
                    K0 = None if K0 is None else weight.scaled_feedback(K0)
                    res = newton_adi(problem, weight.lam, K0=K0, **common, **options)
    except ConvergenceError as exc:
        if exc.result is not None:
            exc.result = _unscaled(exc.result, weight)
        raise
    return _unscaled(res, weight)


def _unscaled(res: LQRResult, weight: Weights) -> LQRResult:
    """The result for the original inputs, with the weights in the history."""
    res.history.weights = weight.describe()
    if weight.input_factor is None:
        return res
    return LQRResult(weight.feedback(res.K), res.S, res.E, res.history)


@checked_arguments
def care(sys, Q=None, R=None, **kwargs):
    """Solve the projected GARE; returns ``(S, E, K)`` like ``control.care``'s ``(X, L, G)``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    Q : float or ndarray, optional
        Output or state weight, as in :func:`lqr`.
    R : ndarray, optional
        Input weight, as in :func:`lqr`.
    **kwargs
        The other arguments of :func:`lqr` (``lam``, ``method``, ``tol``, ...).

    Returns
    -------
    S : LowRankFactor or None
        ``X ≈ S.Z S.Zᵀ``.
    E : ndarray
        Closed-loop finite eigenvalues, sorted by decreasing real part.
    K : ndarray, (n_r, n_v)
        The feedback ``Bᵀ X M``.

    Raises
    ------
    ControlArgument, ControlDimension
        For invalid arguments (named in the message).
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
    K, S, E = lqr(sys, Q, R, **kwargs)
    return S, E, K
