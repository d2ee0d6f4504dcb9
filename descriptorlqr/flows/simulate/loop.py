"""The stepping loop of a simulation: per step the controller, the scheme, the blow-up check, recording, checkpoints."""

from __future__ import annotations

import logging
import time

import numpy as np

from ...progress import Progress
from .accuracy import FIRST_STEP
from .recorder import Recorder
from .result import SimulationError
from .resume import Checkpoints
from .steppers import BDFStepper, FlowState

__all__ = ["step_through"]

log = logging.getLogger(__package__)


def step_through(model, stepper: BDFStepper, recorder: Recorder, checkpoints: Checkpoints, controller,
                 now: FlowState, before: FlowState | None, T: float, progress: bool | None) -> float:
    """Advance the run from ``now`` to its last step (``recorder.nsteps``); the wall time it took.

    Parameters
    ----------
    model : FlowModel
        The flow.
    stepper : BDFStepper
        The scheme.
    recorder : Recorder
        What the run keeps, with the step ``dt`` and the last step.
    checkpoints : Checkpoints
        Where the run writes its checkpoints.
    controller : object or None
        An output-feedback controller of :mod:`~descriptorlqr.flows.simulate.controllers`:
        ``predict(dt)`` gives the next step's control from the past (the step matrix adds a
        direct part, if any), ``observe(y, u)`` takes the new measurement.
    now, before : FlowState
        The current and the previous state (``before=None`` at the initial state: BDF1 first).
    T : float
        The end time (for the progress lines).
    progress : bool or None
        Progress bar (:class:`~descriptorlqr.progress.Progress`).

    Returns
    -------
    float
        Seconds spent in the loop.

    Raises
    ------
    SimulationError
        If the state becomes non-finite.
    """
    dt, nsteps, C = recorder.dt, recorder.nsteps, model.sys.C
    t0 = time.perf_counter()
    with Progress(f"simulate level {model.level}, Re {model.Re:g}", nsteps, logger=log, show=progress) as report:
        report.update(now.step)
        for step in range(now.step + 1, nsteps + 1):
            control = None if controller is None else np.asarray(controller.predict(dt), dtype=float)
            new = stepper.first_step(now, control) if before is None else stepper.step(now, before, control)
            if controller is not None:
                controller.observe(C @ new.z, new.u)
            if not np.all(np.isfinite(new.z)):
                raise SimulationError(f"the state became non-finite at t = {step * dt:.4g} (step {step}); "
                                      "reduce dt or the feedback gain")
            if step >= FIRST_STEP:
                recorder.resolution.see(new.z)
            if recorder.due(step):
                recorder.record(new, stepper.rate(new, now, before) if recorder.observe is not None else None)
            before, now = now, new
            recorder.snapshot(now)
            tnow = step * dt
            report.update(step, t=f"{tnow:.2f}", y=f"{np.linalg.norm(C @ now.z):.2e}")
            if step % max(1, nsteps // 10) == 0:
                report.line(f"simulate: t = {tnow:.2f} of {T:g}, |y| = {np.linalg.norm(C @ now.z):.3e}, "
                            f"{time.perf_counter() - t0:.1f} s")
            if checkpoints.due(step):
                checkpoints.save(now, before, recorder, stepper)
    return time.perf_counter() - t0
