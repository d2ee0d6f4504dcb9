"""What a run keeps: outputs, controls and energy every ``record_every`` steps, observations, snapshots."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from .accuracy import StepResolution
from .result import SimulationResult
from .step_limits import CourantMonitor
from .steppers import FlowState

__all__ = ["Recorder"]


class Recorder:
    """The recorded trajectory of a run, made into its :class:`SimulationResult` at the end.

    A recorded time keeps the row ``[t, C z, u, ½ zᵀ M z]``, what ``observe`` returns and the
    flow's Courant number (:class:`CourantMonitor`); a snapshot keeps the total velocity at the
    step nearest each of ``snapshot_times``.

    Parameters
    ----------
    model : FlowModel
        The flow.
    dt : float
        The step.
    record_every : int
        Steps between recorded times (the last step is always recorded).
    nsteps : int
        The run's last step.
    observe : callable or None
        The ``observe(t, v, p, dvdt)`` hook of :func:`~descriptorlqr.flows.simulate.simulate`.
    snapshot_times : iterable of float
        When to keep the velocity field.
    rows, observations : list, optional
        What a checkpointed run had recorded before it was resumed.
    resolution : tuple, optional
        The ``(error_sum, size_sum, samples)`` of its :class:`StepResolution` when it was checkpointed.
    """

    def __init__(self, model, dt: float, record_every: int, nsteps: int, observe: Callable | None,
                 snapshot_times: Iterable[float], rows: list | None = None, observations: list | None = None,
                 resolution: tuple = (0.0, 0.0, 0)):
        self.model, self.dt, self.record_every, self.nsteps, self.observe = model, dt, record_every, nsteps, observe
        self.C = model.sys.C
        self.Mf = model.fe.M.tocsr()[model.free][:, model.free]
        self.rows = [] if rows is None else rows
        self.observations = [] if observations is None else observations
        self.snapshot_times = sorted(float(s) for s in snapshot_times)
        self.snapshots: dict = {}
        self.courant = CourantMonitor.of(model, dt)
        self.resolution = StepResolution(self.energy_norm, resolution[0], resolution[1], int(resolution[2]))

    def due(self, step: int) -> bool:
        """Whether ``step`` is a recorded one."""
        return step % self.record_every == 0 or step == self.nsteps

    def energy_norm(self, z: np.ndarray) -> float:
        """``‖z‖_M`` of a perturbation at the free DOFs."""
        return float(np.sqrt(z @ (self.Mf @ z)))

    def record(self, state: FlowState, dvdt: np.ndarray | None) -> None:
        """Keep the outputs of ``state``; with ``observe``, what it returns for ``state`` and the rate ``dvdt``.

        Raises
        ------
        ValueError
            If ``observe`` returns more than a 1-D array.
        """
        t, z = state.step * self.dt, state.z
        self.rows.append(np.concatenate([[t], self.C @ z, state.u, [0.5 * z @ (self.Mf @ z)]]))
        v = self.model.w_full + self.model.full_velocity(z, state.u)
        self.courant.see(t, v)
        if self.observe is not None:
            values = np.atleast_1d(np.asarray(self.observe(t, v, self.model.steady.chi + state.p, dvdt), dtype=float))
            if values.ndim != 1:
                raise ValueError(f"observe must return a 1-D array, got shape {values.shape}")
            self.observations.append(values)

    def snapshot(self, state: FlowState, initial: bool = False) -> None:
        """Keep the velocity of ``state`` for the snapshot times within half a step of it.

        The initial state is matched with the earliest snapshot time alone, within exactly half a step.
        """
        t = state.step * self.dt
        times, tol = (self.snapshot_times[:1], 0.5 * self.dt) if initial else (self.snapshot_times,
                                                                                0.5 * self.dt + 1e-12)
        for ts in times:
            if abs(t - ts) <= tol and ts not in self.snapshots:
                self.snapshots[ts] = self.model.w_full + self.model.full_velocity(state.z, state.u)

    def result(self, meta: dict) -> SimulationResult:
        """The recorded trajectory with ``meta``."""
        rec = np.array(self.rows)
        na, nr = self.C.shape[0], self.model.feed.shape[1]
        observed = np.array(self.observations) if self.observe is not None else np.zeros((len(rec), 0))
        return SimulationResult(rec[:, 0], rec[:, 1:1 + na], rec[:, 1 + na:1 + na + nr], rec[:, -1], self.snapshots,
                                meta, observed)
