"""Linear time-invariant verbs of a descriptor system, from its sparse solves: poles, responses, feedback.

Every resolvent of the projected model is one solve of the operator
(:class:`~descriptorlqr.operators.Operator`): ``x = operator.solve(q, B, transpose=False)`` is the
velocity in ``ker Gᵀ`` with ``(A + qM) x − B ∈ range G``, so ``C (sM − A)⁻¹ B`` of the
projected model is ``−C x`` at ``q = −s``, and a Crank–Nicolson step of the descriptor system
is one such solve at the fixed shift ``q = −2/h`` (one factorisation for the whole run).  No
projector is formed; only :func:`poles` of a small system works on the dense projected model,
as the eigen-analysis of :mod:`~descriptorlqr.spectrum` does.

The functions take the system as their first argument; :class:`~descriptorlqr.system.DescriptorSystem`
has them as methods (``sys.poles()``, ``sys.evalfr(s)``, ...).  python-control is imported inside
the functions that return its types.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from .errors import ControlArgument, ControlDimension, ShiftError, SolverError
from .operators import SINGULAR_GROWTH
from .spectrum import rightmost_eigs
from .validation import as_dense, checked_arguments, flag, positive_integer

__all__ = ["poles", "evalfr", "frequency_response", "dcgain", "FeedbackTerms", "feedback_terms",
           "forced_response", "step_response", "initial_response", "UNIFORM_RTOL", "KERNEL_RTOL", "SYSNAME"]

#: A time grid is uniform when every step differs from the first by at most this (relative).
UNIFORM_RTOL = 1e-9
#: The system's name in python-control's results (titles of their plots).
SYSNAME = "descriptor system"
#: An initial velocity is in ``ker Gᵀ`` when its Leray projection moves it by at most this (relative, M-norm).
KERNEL_RTOL = 1e-10


# -- poles --------------------------------------------------------------------------------------
@checked_arguments
def poles(sys, k: int | None = None) -> np.ndarray:
    """The ``k`` rightmost finite poles (eigenvalues of the pencil on ``ker Gᵀ``), by decreasing real part.

    Conjugate pairs are whole (both members, ``k + 1`` values where the ``k``-th place would
    cut one) and real poles are real (imaginary part exactly 0).  Systems with at most
    :data:`~descriptorlqr.spectrum.DENSE_EIG_MAX_STATES` states: every eigenvalue of the dense
    projected model.  Larger ones: the searches of
    :func:`~descriptorlqr.spectrum.rightmost_eigs` (near the origin, ``sys.search_shifts`` and
    the rightmost part of the spectrum); the rightmost of those found.

    Parameters
    ----------
    sys : DescriptorSystem
        The system (a closed loop of :meth:`~descriptorlqr.system.DescriptorSystem.feedback` too).
    k : int, optional
        How many; default all for a system analysed densely, else
        :data:`~descriptorlqr.spectrum.CLOSED_LOOP_COUNT`.

    Returns
    -------
    ndarray of complex
        The poles.

    Raises
    ------
    ControlArgument
        If ``k`` is not a positive integer.
    ConvergenceError
        If a search of a large system does not converge.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(30, unstable=[0.4, 0.1 + 2j], seed=1)
    >>> np.round(sys.poles(k=2), 6)
    array([0.4+0.j, 0.1+2.j, 0.1-2.j])
    """
    if k is not None:
        k = positive_integer("k", k)
    return rightmost_eigs(sys, k)


# -- frequency responses ---------------------------------------------------------------------------
def _point(name: str, s) -> complex:
    """``s`` as a finite complex number, or ``ControlArgument`` naming it."""
    if isinstance(s, bool) or not (isinstance(s, numbers.Number) or (isinstance(s, np.ndarray) and s.ndim == 0)):
        raise ControlArgument(f"{name} must be one complex number, got {s!r}")
    s = complex(s)
    if not np.isfinite(s):
        raise ControlArgument(f"{name} must be finite, got {s}")
    return s


def _frequencies(omega) -> np.ndarray:
    try:
        w = np.asarray(omega)
        if w.dtype.kind not in "iuf" or w.dtype == bool:
            raise ValueError
    except (TypeError, ValueError):
        raise ControlArgument(f"omega must be real frequencies (rad/s), got {omega!r}") from None
    w = np.atleast_1d(w.astype(float))
    if w.ndim != 1 or w.size == 0:
        raise ControlDimension(f"omega must be a non-empty 1-D array of frequencies, got shape {np.shape(omega)}")
    if not np.all(np.isfinite(w)):
        raise ControlArgument("omega has non-finite entries (NaN or inf)")
    return w


def _responses(sys, points, what: str) -> np.ndarray:
    """``C (sM − A)⁻¹ B + D`` at each ``s`` of ``points``: ``(n_a, n_r, len(points))``, one solve at ``q = −s`` each.

    A solve that fails or whose solution grows by more than
    :data:`~descriptorlqr.operators.SINGULAR_GROWTH` over the projected force (at the scale ``τ``
    of ``A`` against ``M``, as :func:`~descriptorlqr.operators.real_pole` tests) is at a pole:
    ``SolverError`` saying ``what`` is infinite.
    """
    op = sys.operator
    B = sys.B
    # ‖B‖ in the projected M⁻¹ norm per column, at least √eps of the plain one (a column nearly in range G)
    force = np.maximum(np.sqrt(np.abs(np.sum(B * op.solve_mass(B), axis=0))),
                       np.sqrt(np.finfo(float).eps) * np.sqrt(np.abs(np.sum(B * op.solve_plain_mass(B), axis=0))))
    tau = abs(float(np.real(op.anchor_shift(np.float64)))) or 1.0
    out = np.empty((sys.noutputs, sys.ninputs, len(points)), dtype=complex)
    for i, s in enumerate(points):
        q = -s
        q = q.real if q.imag == 0 else q
        rhs = B if isinstance(q, float) else B.astype(complex)
        try:
            x = op.solve(q, rhs, transpose=False)
        except ShiftError:
            raise SolverError(f"{what} at s = {s} needs a solve with the open loop's matrix, which is singular there "
                              "(a pole of the open loop that the feedback moved): evaluate it next to s") from None
        except SolverError as exc:
            raise SolverError(f"{what} is infinite: s = {s} is a pole (sM − A is singular on ker Gᵀ): {exc}") from None
        size = np.sqrt(np.abs(np.sum(np.conj(x) * op.apply_M(x), axis=0)))
        bound = SINGULAR_GROWTH * np.maximum(force, np.finfo(float).tiny)  # a zero B: every response is D
        if not np.all(np.isfinite(size)) or np.any(size * tau > bound):
            raise SolverError(f"{what} is infinite: s = {s} is a pole (sM − A is singular on ker Gᵀ in double "
                              "precision, as at s = 0 for an integrator)")
        out[:, :, i] = sys.D - sys.C @ x
        if isinstance(q, complex):  # a shift −jω serves no other computation: its factorisation goes
            op.release(q, transpose=False)
    return out


@checked_arguments
def evalfr(sys, s) -> np.ndarray:
    """The transfer function ``C (sM − A)⁻¹ B + D`` of the projected model at one complex ``s``.

    One solve of the operator at ``q = −s`` (``B`` as its right-hand side); ``s`` must not be a pole.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    s : complex
        The point of the complex plane.

    Returns
    -------
    ndarray of complex, (n_a, n_r)
        The transfer matrix at ``s``.

    Raises
    ------
    ControlArgument
        If ``s`` is not one finite number.
    SolverError
        If ``s`` is a pole (the response is infinite there).

    Examples
    --------
    >>> import control
    >>> from descriptorlqr.synthetic import random_index2
    >>> sys = random_index2(30, 5, seed=0)
    >>> ref = control.evalfr(sys.to_statespace(), 2j)
    >>> bool(np.abs(sys.evalfr(2j) - ref).max() < 1e-10)
    True
    """
    return _responses(sys, [_point("s", s)], "the frequency response")[:, :, 0]


@checked_arguments
def frequency_response(sys, omega):
    """The frequency response ``C (jωM − A)⁻¹ B + D`` at the frequencies ``omega``, as python-control data.

    One complex solve per frequency (its factorisation is released afterwards).  The result's
    ``.plot()`` (or ``control.bode_plot``) draws the Bode plot.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    omega : array_like of float
        Frequencies in rad/s.

    Returns
    -------
    control.FrequencyResponseData
        The response, ``(n_a, n_r, len(omega))`` complex values at ``omega``.

    Raises
    ------
    ControlArgument
        If ``omega`` is not real or has non-finite entries.
    ControlDimension
        If ``omega`` is empty or not one-dimensional.
    SolverError
        If some ``jω`` is a pole.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> frd = random_ode(20, seed=0).frequency_response(np.logspace(-1, 1, 5))
    >>> frd.frdata.shape
    (3, 2, 5)
    """
    import control

    w = _frequencies(omega)
    return control.FrequencyResponseData(_responses(sys, 1j * w, "the frequency response"), w, name=SYSNAME)


@checked_arguments
def dcgain(sys) -> np.ndarray:
    """The static gain ``D − C A⁻¹ B`` of the projected model (the transfer matrix at ``s = 0``).

    Parameters
    ----------
    sys : DescriptorSystem
        The system.

    Returns
    -------
    ndarray, (n_a, n_r)
        The gain.

    Raises
    ------
    SolverError
        If ``A`` is singular on ``ker Gᵀ`` (a pole at 0, as of an integrator): the gain is infinite.

    Examples
    --------
    >>> import control
    >>> from descriptorlqr.synthetic import random_index2
    >>> sys = random_index2(30, 5, seed=0)
    >>> bool(np.allclose(sys.dcgain(), control.dcgain(sys.to_statespace()), rtol=1e-10, atol=1e-12))
    True
    """
    return _responses(sys, [0j], "the DC gain")[:, :, 0].real


# -- feedback ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class FeedbackTerms:
    """The closed loop of a static feedback: ``A − U Vᵀ`` and its inputs, outputs and feedthrough.

    Parameters
    ----------
    U, V : ndarray, (n_v, n_r)
        The low-rank part: the closed loop's system matrix is ``A − U Vᵀ``.
    B, C, D : ndarray
        The closed loop's input, output and feedthrough matrices.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(6, seed=0)
    >>> terms = feedback_terms(sys, np.ones((2, 3)), output=True)    # u = v − K y
    >>> bool(np.allclose(terms.U @ terms.V.T, sys.B @ np.ones((2, 3)) @ sys.C))
    True
    """

    U: np.ndarray
    V: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def feedback_terms(sys, K, sign: int = -1, *, output: bool = False) -> FeedbackTerms:
    """The closed loop of ``u = v + sign·K z`` (``output``: ``u = v + sign·K y``) as a low-rank part and new matrices.

    State feedback (``K`` of shape ``(n_r, n_v)``): ``A + sign·B K``, outputs
    ``y = (C + sign·D K) z + D v``.  Output feedback (``(n_r, n_a)``) with ``y = C z + D u``: with
    ``E = (I − sign·K D)⁻¹``, ``A + sign·B E K C``, inputs ``B E``, outputs
    ``(C + sign·D E K C) z + D E v``.  What :meth:`~descriptorlqr.system.DescriptorSystem.feedback`
    makes its closed loop from.

    Parameters
    ----------
    sys : DescriptorSystem
        The open loop.
    K : array_like
        The gain, ``(n_r, n_v)`` (``(n_r, n_a)`` with ``output``).
    sign : {-1, 1}
        Negative or positive feedback.
    output : bool
        Whether ``K`` feeds back the measured output ``y`` instead of the velocity ``z``.

    Returns
    -------
    FeedbackTerms
        ``U, V`` (``A − U Vᵀ``) and the closed loop's ``B, C, D``.

    Raises
    ------
    ControlArgument
        If ``sign`` is not ±1, ``output`` not a bool, ``K`` complex or not finite, or
        ``I − sign·K D`` singular (an algebraic loop without solution).
    ControlDimension
        If ``K`` does not have the shape the feedback needs.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(6, seed=0)
    >>> terms = feedback_terms(sys, np.ones((2, 6)))
    >>> terms.U.shape, bool(np.array_equal(terms.V, np.ones((6, 2))))
    ((6, 2), True)
    """
    if isinstance(sign, bool) or sign not in (-1, 1):
        raise ControlArgument(f"sign must be -1 (negative feedback) or 1 (positive feedback), got {sign!r}")
    output = flag("output", output)
    n_r = sys.ninputs
    if np.ndim(K) == 1 and n_r == 1:
        K = np.reshape(K, (1, -1))
    K = as_dense("K", K, n_r, rows=True)
    width, what = (sys.noutputs, "n_a") if output else (sys.n_v, "n_v")
    if K.shape != (n_r, width):
        hint = ""
        other = sys.n_v if output else sys.noutputs
        if K.shape == (n_r, other):
            hint = f": a gain of shape {K.shape} is {'state' if output else 'output'} feedback, " \
                   f"output={not output}"
        raise ControlDimension(f"K must have shape (n_r, {what}) = {(n_r, width)} for "
                               f"{'output' if output else 'state'} feedback, got {K.shape}{hint}")
    B, C, D = sys.B, sys.C, sys.D
    if not output:
        return FeedbackTerms(B, -sign * K.T, B, C + sign * (D @ K), D)
    loop = np.eye(n_r) - sign * (K @ D)
    if np.linalg.cond(loop) > 1e12:
        raise ControlArgument(f"I - sign·K D is singular (condition {np.linalg.cond(loop):.1e}): the loop "
                              "u = v + sign·K (C z + D u) has no unique input")
    E = np.linalg.inv(loop)
    gain = E @ (K @ C)  # u = E v + sign·gain z
    return FeedbackTerms(B, -sign * gain.T, B @ E, C + sign * (D @ gain), D @ E)


# -- time responses --------------------------------------------------------------------------------
def _time_grid(T) -> tuple[np.ndarray, float]:
    """``T`` as an increasing uniform grid and its step, or ``ControlArgument``/``ControlDimension`` naming it."""
    try:
        t = np.asarray(T, dtype=float)
    except (TypeError, ValueError):
        raise ControlArgument(f"T must be real time points, got {T!r}") from None
    if t.ndim != 1 or t.size < 2:
        raise ControlDimension(f"T must be a 1-D array of at least two time points, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ControlArgument("T has non-finite entries (NaN or inf)")
    steps = np.diff(t)
    h = float(steps[0])
    if h <= 0 or np.any(steps <= 0):
        raise ControlArgument("T must be strictly increasing")
    if np.max(np.abs(steps - h)) > UNIFORM_RTOL * h:
        raise ControlArgument(f"T must be a uniform grid (the Crank–Nicolson step keeps one factorisation): its "
                              f"steps range over [{steps.min():.6g}, {steps.max():.6g}]")
    return t, h


def _input_signal(sys, U, n_t: int) -> np.ndarray:
    """``U`` as ``(n_r, n_t)``: a number for every input and time, a 1-D signal of one input, or the array."""
    n_r = sys.ninputs
    try:
        u = np.asarray(0.0 if U is None else U)
        if u.dtype.kind not in "iuf" or u.dtype == bool:
            raise ValueError
        u = u.astype(float)
    except (TypeError, ValueError):
        raise ControlArgument(f"U must be real input values, got {type(U).__name__}") from None
    if u.ndim == 0:
        u = np.full((n_r, n_t), float(u))
    elif u.ndim == 1 and n_r == 1:
        u = u[None, :]
    if u.shape != (n_r, n_t):
        raise ControlDimension(f"U must have shape (n_r, len(T)) = {(n_r, n_t)}"
                               + (" (or a 1-D signal for one input)" if n_r == 1 else "") + f", got {np.shape(U)}")
    if not np.all(np.isfinite(u)):
        raise ControlArgument("U has non-finite entries (NaN or inf)")
    return u


def _initial_velocity(sys, X0, project: bool) -> np.ndarray:
    """``X0`` as a velocity in ``ker Gᵀ`` (zero for ``None``); projected with ``project``, else checked."""
    project = flag("project", project)
    if X0 is None:
        return np.zeros(sys.n_v)
    try:
        x = np.asarray(X0)
        if x.dtype.kind not in "iuf" or x.dtype == bool:
            raise ValueError
        x = x.astype(float)
    except (TypeError, ValueError):
        raise ControlArgument(f"X0 must be a real velocity, got {type(X0).__name__}") from None
    if x.shape not in ((sys.n_v,), (sys.n_v, 1)):
        raise ControlDimension(f"X0 must be a velocity of n_v = {sys.n_v} entries, got shape {x.shape}")
    x = x.reshape(sys.n_v)
    if not np.all(np.isfinite(x)):
        raise ControlArgument("X0 has non-finite entries (NaN or inf)")
    projected = sys.operator.project_velocity(x)
    if project:
        return projected
    norm = np.sqrt(abs(x @ sys.operator.apply_M(x)))
    d = x - projected
    off = np.sqrt(abs(d @ sys.operator.apply_M(d)))
    if off > KERNEL_RTOL * norm:
        raise ControlArgument(f"X0 must satisfy Gᵀ X0 = 0 (a discretely divergence-free velocity): {off / norm:.1e} of "
                              "it (M-norm) lies off ker Gᵀ; pass project=True to start from its projection Πᵀ X0")
    return x


def _crank_nicolson(sys, h: float, Z0: np.ndarray, U: np.ndarray, keep_states: bool):
    """Crank–Nicolson on the saddle-point form for the columns of ``Z0`` (``(n_v, m)``) under ``U`` (``(n_r, m, n_t)``).

    ``(A − (2/h)M) z₁ + G p = −((2/h)M + A) z₀ − B (u₀ + u₁)``, ``Gᵀ z₁ = 0``: one solve at
    ``q = −2/h`` per step, the trapezoidal rule of the projected ODE exactly.  Returns the outputs
    ``(n_a, m, n_t)`` and the velocities ``(n_v, m, n_t)`` (``None`` without ``keep_states``).
    """
    op, B, C, D = sys.operator, sys.B, sys.C, sys.D
    n_t = U.shape[2]
    q = -2.0 / h
    Y = np.empty((sys.noutputs, Z0.shape[1], n_t))
    Z = np.empty((sys.n_v, Z0.shape[1], n_t)) if keep_states else None
    z = Z0
    for i in range(n_t):
        if i:
            z = op.solve(q, -(2.0 / h) * op.apply_M(z) - op.apply_A(z) - B @ (U[:, :, i - 1] + U[:, :, i]),
                         transpose=False)
        Y[:, :, i] = C @ z + D @ U[:, :, i]
        if keep_states:
            Z[:, :, i] = z
    return Y, Z


def _result(sys, t, Y, Z, inputs, *, return_x: bool, **labels):
    import control

    return control.TimeResponseData(t, Y, Z, inputs, issiso=sys.ninputs == 1 and sys.noutputs == 1,
                                    return_x=return_x, sysname=SYSNAME,
                                    output_labels=[f"y[{i}]" for i in range(sys.noutputs)],
                                    input_labels=None if inputs is None else [f"u[{j}]" for j in range(sys.ninputs)],
                                    state_labels=None if Z is None else [f"z[{i}]" for i in range(sys.n_v)],
                                    **labels)


@checked_arguments
def forced_response(sys, T, U=0.0, X0=None, *, project: bool = False, return_x: bool = False):
    """Output ``y = C z + D u`` of the descriptor system under the input ``U`` on the uniform grid ``T``.

    Crank–Nicolson on the saddle-point form (second order in the step ``h``; A-stable, so stiff
    systems take any step), one sparse solve per step at ``q = −2/h`` with one factorisation for
    the whole run.  It equals the trapezoidal rule on the projected ODE; python-control's
    :func:`control.forced_response` integrates the dense projected model exactly for an input
    linear between the samples, which this matches to ``O(h²)``.

    Parameters
    ----------
    sys : DescriptorSystem
        The system (a closed loop of :meth:`~descriptorlqr.system.DescriptorSystem.feedback` too).
    T : array_like
        Uniform, increasing time points (at least two).
    U : float or array_like, optional
        Input at the time points: ``(n_r, len(T))``, a 1-D signal for one input, or one number
        for every input at every time (default 0).
    X0 : array_like, (n_v,), optional
        Initial velocity, in ``ker Gᵀ`` (default 0).
    project : bool
        Start from the Leray projection ``Πᵀ X0`` instead of refusing an ``X0`` off ``ker Gᵀ``.
    return_x : bool
        Keep the velocities (``(n_v, len(T))``, the result's ``states``; off by default, as they
        are large for a flow).

    Returns
    -------
    control.TimeResponseData
        ``time``, ``outputs`` ``(n_a, len(T))``, ``inputs``, and ``states`` with ``return_x``.

    Raises
    ------
    ControlArgument
        If ``T`` is not increasing and uniform, an entry is complex or not finite, ``X0`` lies
        off ``ker Gᵀ`` (without ``project``), or a flag is not a bool.
    ControlDimension
        If ``T``, ``U`` or ``X0`` has the wrong shape.
    SolverError
        If the step matrix cannot be factorised.

    Examples
    --------
    >>> import control
    >>> from descriptorlqr.synthetic import random_index2
    >>> sys = random_index2(30, 5, inputs=1, outputs=1, seed=0)
    >>> T = np.linspace(0, 2, 401)
    >>> y = sys.forced_response(T, np.sin(T)).outputs
    >>> ref = control.forced_response(sys.to_statespace(), T, np.sin(T)).outputs
    >>> bool(np.abs(y - ref).max() < 1e-4)
    True
    """
    t, h = _time_grid(T)
    u = _input_signal(sys, U, t.size)
    z0 = _initial_velocity(sys, X0, project)
    return_x = flag("return_x", return_x)
    Y, Z = _crank_nicolson(sys, h, z0[:, None], u[:, None, :], return_x)
    return _result(sys, t, Y[:, 0], None if Z is None else Z[:, 0], u, return_x=return_x)


@checked_arguments
def step_response(sys, T, X0=None, *, project: bool = False, return_x: bool = False):
    """Outputs under a unit step of each input (one run with a column per input), from ``X0``.

    The scheme of :func:`forced_response` with all inputs' runs in one block solve per step.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    T : array_like
        Uniform, increasing time points (at least two).
    X0 : array_like, (n_v,), optional
        Initial velocity of every run, in ``ker Gᵀ`` (default 0).
    project : bool
        Start from ``Πᵀ X0`` instead of refusing an ``X0`` off ``ker Gᵀ``.
    return_x : bool
        Keep the velocities (``(n_v, n_r, len(T))``).

    Returns
    -------
    control.TimeResponseData
        ``outputs`` ``(n_a, n_r, len(T))``: trace ``j`` is the step of input ``j``.

    Raises
    ------
    ControlArgument
        If ``T`` is not increasing and uniform, or ``X0`` is invalid or off ``ker Gᵀ``.
    ControlDimension
        If ``T`` or ``X0`` has the wrong shape.
    SolverError
        If the step matrix cannot be factorised.

    Examples
    --------
    >>> import control
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, seed=0)
    >>> T = np.linspace(0, 5, 501)
    >>> y = sys.step_response(T).outputs
    >>> y.shape, bool(np.abs(y - control.step_response(sys.to_statespace(), T).outputs).max() < 1e-3)
    ((3, 2, 501), True)
    """
    t, h = _time_grid(T)
    z0 = _initial_velocity(sys, X0, project)
    return_x = flag("return_x", return_x)
    n_r = sys.ninputs
    U = np.repeat(np.eye(n_r)[:, :, None], t.size, axis=2)  # trace j: input j at 1
    Y, Z = _crank_nicolson(sys, h, np.repeat(z0[:, None], n_r, axis=1), U, return_x)
    return _result(sys, t, Y, Z, U, return_x=return_x, multi_trace=True, trace_types=["step"] * n_r,
                   trace_labels=[f"From u[{j}]" for j in range(n_r)], plot_inputs=False)


@checked_arguments
def initial_response(sys, T, X0, *, project: bool = False, return_x: bool = False):
    """Outputs of the free motion (``u = 0``) from the initial velocity ``X0``.

    The scheme of :func:`forced_response`.

    Parameters
    ----------
    sys : DescriptorSystem
        The system.
    T : array_like
        Uniform, increasing time points (at least two).
    X0 : array_like, (n_v,)
        Initial velocity, in ``ker Gᵀ``.
    project : bool
        Start from ``Πᵀ X0`` instead of refusing an ``X0`` off ``ker Gᵀ``.
    return_x : bool
        Keep the velocities (``(n_v, len(T))``).

    Returns
    -------
    control.TimeResponseData
        ``outputs`` ``(n_a, len(T))``.

    Raises
    ------
    ControlArgument
        If ``T`` is not increasing and uniform, or ``X0`` is invalid or off ``ker Gᵀ``.
    ControlDimension
        If ``T`` or ``X0`` has the wrong shape.
    SolverError
        If the step matrix cannot be factorised.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_index2
    >>> sys = random_index2(30, 5, seed=0)
    >>> x0 = sys.project_velocity(np.ones(30))
    >>> sys.initial_response(np.linspace(0, 1, 11), x0).outputs.shape
    (3, 11)
    """
    if X0 is None:
        raise ControlArgument("X0 is required: the free motion starts from it")
    t, h = _time_grid(T)
    z0 = _initial_velocity(sys, X0, project)
    return_x = flag("return_x", return_x)
    Y, Z = _crank_nicolson(sys, h, z0[:, None], np.zeros((sys.ninputs, 1, t.size)), return_x)
    return _result(sys, t, Y[:, 0], None if Z is None else Z[:, 0], None, return_x=return_x, plot_inputs=False)
