"""The entry point of a simulation: :func:`simulate` checks its arguments, sets the run up and steps it."""

from __future__ import annotations

import numbers
import warnings
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from ...errors import ControlArgument, ControlDimension
from ...validation import checked_arguments, positive_integer
from ..schemes import run_step
from .accuracy import FIRST_STEP
from .controllers import MeasureAtNewTime, MeasureFirst
from .loop import step_through
from .perturbation import initial_perturbation
from .recorder import Recorder
from .result import SimulationResult
from .resume import Checkpoints, read_run, run_fingerprint
from .step_limits import CONVECTIVE_CFL, convective_step_limit
from .step_matrix import FlowOperators, initial_rates
from .steppers import STEPPERS, BDFStepper, FlowState

__all__ = ["simulate"]


@checked_arguments
def simulate(model, K=None, *, T: float = 40.0, dt: float | None = None, z0: np.ndarray | None = None,
             record_every: int | None = None, snapshot_times=(), checkpoint: str | Path | None = None,
             checkpoint_every: int = 500, progress: bool | None = None, backend: str = "auto",
             scheme: str = "semi-implicit", observe: Callable | None = None) -> SimulationResult:
    """Simulate the nonlinear flow from ``v(0) = w + z0`` with the feedback ``u = −K (v − w)``.

    Parameters
    ----------
    model : FlowModel
    K : ndarray (n_r, n_v) or compensator, optional
        State feedback on the free velocity DOFs (applied implicitly); or an output-feedback
        controller, which sees only the measured ``y = C (v − w)``: a compensator of
        :mod:`descriptorlqr.compensator` (stepped by BDF2 with the new measurement implicit in
        the flow's step, :mod:`~descriptorlqr.compensator.stepping`), or any object with
        ``reset()`` and ``step(y, u, dt) -> u``, which measures the current state and sets the
        control of the next step (:mod:`~descriptorlqr.flows.simulate.controllers`); ``None``
        runs the uncontrolled flow.
    T : float
        End time.
    dt : float, optional
        Step size; ``T`` must be a whole number of steps.  Default: :data:`DEFAULT_STEP` of the
        scheme, 0.02 semi-implicit and 0.01 IMEX, times the setup's ``time_scale`` (0.005 and
        0.0025 s for the DFG cylinder), shortened to end exactly at ``T``
        (:func:`~descriptorlqr.flows.schemes.run_step`).
    z0 : ndarray, optional
        Initial perturbation at the free DOFs (default :func:`initial_perturbation`).
    record_every : int, optional
        Record outputs every that many steps (default: every ``0.05`` of the flow's time unit,
        at least every step; 5 steps for ``dt = 0.01`` on the vortex street).
    snapshot_times : iterable of float
        Times at which the velocity field is stored (``result.snapshots``; ParaView files:
        :func:`~descriptorlqr.flows.export.write_time_series`).
    checkpoint : path, optional
        ``.npz`` file for resumable checkpoints; an existing checkpoint of the same run (number of
        unknowns, ``dt``, scheme, and the fingerprint of the model and ``K``) is resumed, another one
        refused by name.  Not with an output-feedback controller (its state is not saved).
    checkpoint_every : int
        Steps between checkpoints.
    progress : bool, optional
        Progress bar (simulated time, ``‖y‖``): ``None`` (default) when standard error is a
        terminal or in a Jupyter kernel, ``True`` always, ``False`` never; a line per tenth of
        the run goes to ``logging`` (INFO) either way (:mod:`descriptorlqr.progress`).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver of the time-stepping matrices.
    scheme : {'semi-implicit', 'imex'}
        ``'semi-implicit'`` (default): the convection of the perturbation linearised about its
        extrapolation and implicit, solved by GMRES preconditioned with the factorised Oseen
        step (``dt`` limited by accuracy); ``'imex'``: the quadratic term explicit, one
        factorisation and one solve per step (``dt`` bounded by :func:`convective_step_limit`,
        a warning above it).  See the module docstring.
    observe : callable, optional
        ``observe(t, v, p, dvdt) -> 1-D array``, called at every recorded time with the total
        velocity ``v = w + z`` on all velocity DOFs, the total pressure ``p = χ + p'`` on all
        pressure DOFs (``model.steady.chi`` plus the perturbation pressure of the step, so that
        ``M v' + S v / Re + N(v) − D p = 0``) and the scheme's time derivative ``dvdt`` (the BDF
        difference; at ``t = 0`` the consistent ``v'(0)`` and ``p(0)`` of the semi-discrete
        equations with constant boundary data, which are ``0`` and ``χ`` for ``z0 = 0``).  The
        values go to ``result.observed`` (e.g. drag and lift from the momentum residual on the
        obstacle).

    Returns
    -------
    SimulationResult
        Outputs, controls, energy and observed values over time, the snapshots, and the run's
        parameters (``meta``: ``scheme``; ``gmres_iterations``, ``gmres_max_iterations``,
        ``refactorisations`` and ``exact_steps`` of the semi-implicit scheme).

    Raises
    ------
    ValueError
        If ``T`` or ``dt`` is not positive and finite, ``T`` is not a whole number of steps
        ``dt``, ``K`` has the wrong shape, ``scheme`` is
        not one of :data:`SCHEMES`, or ``observe`` is not callable.
    ControlArgument
        If ``T`` or ``dt`` is not a number, or ``checkpoint`` was written by another run.
    SimulationError
        If the state becomes non-finite; the message gives the time.

    Warns
    -----
    RuntimeWarning
        If the flow's Courant number ``dt · max|v| / h_min`` at a recorded time exceeds
        :data:`RESOLVED_COURANT` (a run that stays finite but no longer resolves its convection,
        e.g. a control that ran away; ``meta['max_courant']`` holds the largest); if ``dt``
        does not resolve the dynamics of the perturbation, fewer than
        :data:`~descriptorlqr.flows.simulate.accuracy.RESOLVED_STEPS_PER_PERIOD` steps per period
        by BDF2's local error estimated from the states' third differences
        (:class:`~descriptorlqr.flows.simulate.accuracy.StepResolution`; ``meta['steps_per_period']``,
        ``meta['local_error']``); and for ``scheme='imex'`` above :func:`convective_step_limit`.

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> run = simulate(model, T=0.1, dt=0.01, snapshot_times=[0.1])
    >>> run.y.shape[1] == model.sys.C.shape[0], sorted(run.snapshots), run.meta["scheme"]
    (True, [0.1], 'semi-implicit')

    The hook records any function of the flow, here the pressure at one point:

    >>> run = simulate(model, T=0.1, dt=0.05, observe=lambda t, v, p, dvdt: p[:1])
    >>> run.observed.shape
    (3, 1)
    """
    # ValueError naming the argument for an unknown scheme, also when dt is given; the default step
    # is the scheme's in the flow's time unit, shortened to end at T
    step_given = dt is not None
    dt = run_step(scheme, T, model.setup.time_scale, dt)
    for name, value in (("T", T), ("dt", dt)):
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ControlArgument(f"{name} must be a number, got {value!r}")
    if not (dt > 0 and T > 0 and np.isfinite(dt) and np.isfinite(T)):
        raise ValueError(f"T and dt must be positive and finite, got T={T}, dt={dt}")
    nsteps = int(round(T / dt))
    if nsteps == 0 or abs(nsteps * dt - T) > 1e-9 * T:
        raise ValueError(f"T = {T:g} is {T / dt:.4g} steps of dt = {dt:g}, not a whole number: the run would end "
                         f"at {max(nsteps, 1) * dt:g}; give a T that is a multiple of dt"
                         + (", or leave dt unset (the default step is then shortened to end at T)" if step_given
                            else ""))
    checkpoint_every = positive_integer("checkpoint_every", checkpoint_every)
    if observe is not None and not callable(observe):
        raise ValueError(f"observe must be callable observe(t, v, p, dvdt), got {type(observe).__name__}")
    if scheme == "imex":
        limit = convective_step_limit(model)
        if dt > limit:
            warnings.warn(f"dt = {dt:g} exceeds the step that resolves the convection of the IMEX scheme on this "
                          f"mesh, about {limit:.3g} (Courant number {CONVECTIVE_CFL:g}): the scheme's damping changes "
                          "the flow; scheme='semi-implicit' has no such limit", RuntimeWarning, stacklevel=3)
    if record_every is None:
        record_every = max(1, int(round(0.05 * model.setup.time_scale / dt)))
    z0 = initial_perturbation(model) if z0 is None else _initial_state(z0, model.free.size)
    controller, K = _feedback(model, K, dt, z0)
    direct = getattr(controller, "direct", None)
    ops = FlowOperators.of(model, K if controller is None else direct, backend)
    first_ops = replace(ops, K=controller.direct_first) if direct is not None else ops
    stepper = STEPPERS[scheme](model, ops, dt, first_ops)
    if controller is not None and checkpoint is not None:
        raise ControlArgument("checkpoint= with an output-feedback controller: the controller's state is not saved, "
                              "so the run could not be resumed; run it without a checkpoint")
    fingerprint = "" if checkpoint is None else run_fingerprint(model, K, controller)  # hashed only for a file
    saved = read_run(checkpoint, ops.n, dt, scheme, fingerprint)
    if saved is None:
        recorder = Recorder(model, dt, record_every, nsteps, observe, snapshot_times)
        now, before = FlowState(0, z0, np.zeros(ops.n_inputs)), None
        _record_initial_state(model, ops, stepper, recorder, now)
    else:
        recorder = Recorder(model, dt, record_every, nsteps, observe, snapshot_times, saved.rows, saved.observations,
                            saved.resolution)
        for step, z in ((saved.now.step - 2, saved.older), (saved.before.step, saved.before.z),
                        (saved.now.step, saved.now.z)):
            if z.size and step >= FIRST_STEP:
                recorder.resolution.see(z)
        stepper.resume(saved.zref, saved.guesses)
        now, before = saved.now, saved.before
    checkpoints = Checkpoints(checkpoint, checkpoint_every, scheme, fingerprint)
    wall = step_through(model, stepper, recorder, checkpoints, controller, now, before, T, progress)
    meta = {"Re": model.Re, "level": model.level, "dt": dt, "T": T, "wall_seconds": wall,
            "K_norm": float(np.linalg.norm(K)) if K is not None else 0.0, "perturbation": "projected Gaussian bump",
            "controller": "state feedback" if K is not None else ("output feedback" if controller else "none"),
            "z0_norm": recorder.energy_norm(z0), "scheme": scheme, **stepper.meta(),
            "max_courant": recorder.courant.largest, "local_error": recorder.resolution.local_error(),
            "steps_per_period": recorder.resolution.steps_per_period()}
    for warning in (recorder.courant.warning(), recorder.resolution.warning(dt)):
        if warning is not None:
            warnings.warn(warning, RuntimeWarning, stacklevel=3)
    return recorder.result(meta)


def _feedback(model, K, dt: float, z0: np.ndarray):
    """``(controller, K)`` of the argument ``K``: a checked state feedback, or a controller (reset).

    A compensator of :mod:`descriptorlqr.compensator` measures at the new time, its direct part
    in the step matrices (``controller.direct``, ``direct_first``); another object with
    ``reset()`` and ``step(y, u, dt)`` measures before each step
    (:mod:`~descriptorlqr.flows.simulate.controllers`).
    """
    if all(hasattr(K, name) for name in ("predict", "observe", "direct_gain", "reset")):
        K.reset()
        return MeasureAtNewTime(K, model.sys.C, dt), None
    if hasattr(K, "step"):
        K.reset()
        return MeasureFirst(K, model.sys.C @ z0, model.sys.ninputs), None
    if K is not None:
        K = np.asarray(K, dtype=float)
        if K.shape != (model.sys.ninputs, model.free.size):
            raise ValueError(f"K must have shape {(model.sys.ninputs, model.free.size)}, got {K.shape}")
        if not np.all(np.isfinite(K)):
            raise ControlArgument("K has non-finite entries (NaN or inf)")
    return None, K


def _initial_state(z0, n: int) -> np.ndarray:
    """``z0`` as a real vector of the ``n`` free velocities, checked."""
    try:
        z0 = np.asarray(z0, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ControlArgument(f"z0 could not be converted to a real vector: {exc}") from None
    if z0.shape != (n,):
        raise ControlDimension(f"z0 must be a vector of the {n} free velocities (model.free), got shape {z0.shape}")
    if not np.all(np.isfinite(z0)):
        raise ControlArgument("z0 has non-finite entries (NaN or inf)")
    return z0


def _record_initial_state(model, ops: FlowOperators, stepper: BDFStepper, recorder: Recorder,
                          initial: FlowState) -> None:
    """Record the initial state and its snapshot; for ``observe``, with the consistent ``v'(0)`` and ``p'(0)``."""
    if recorder.observe is not None:
        dvdt0, p0 = initial_rates(model, ops, model.full_velocity(initial.z, initial.u), stepper.convection)
        recorder.record(FlowState(0, initial.z, initial.u, p0), dvdt0)
    else:
        recorder.record(initial, None)
    recorder.snapshot(initial, initial=True)
