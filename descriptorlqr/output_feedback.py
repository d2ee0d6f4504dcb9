"""Output feedback on a flow model: the LQG design, its reduced compensators, their loops and their robustness.

What ``descriptorlqr demo --output-feedback`` reports, as functions a script can call:
:func:`design_lqg` (the observer, the full-order compensator with both Riccati factors, reduced
ones chosen by error bounds and refused where their loop with the full plant is unstable) and
:func:`loop_runs` (for each plant and controller the linear loop's rightmost eigenvalue and the
nonlinear run).  The plants may be the design model or others — nearby Reynolds numbers, the
next finer mesh (:func:`nearby_plants`) — which is the robustness a user reads: a compensator
acts through the probes and the jets only, so it applies to any mesh of the same flow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .closed_loop import decay_rate
from .compensator import LQGCompensator
from .compensator.loop import loop_spectrum
from .equations.filter import lqe
from .errors import ControlArgument, StabilityError
from .flows.simulate import SimulationError, initial_perturbation, simulate
from .spectrum import closed_loop_spectrum, rightmost_eigs

__all__ = ["LoopRun", "design_lqg", "nearby_plants", "linear_eigenvalues", "loop_runs"]

#: Relative changes of the Reynolds number of :func:`nearby_plants`.
RE_CHANGES = (-0.1, 0.1)


@dataclass
class LoopRun:
    """One controller on one plant: its linear loop and its nonlinear run.

    Parameters
    ----------
    plant, controller : str
        Labels.
    rightmost : complex
        The rightmost finite eigenvalue of the linear loop (of a pair, the one with positive
        imaginary part; NaN where not computed).
    y_peak, y_final_over_peak, decay_rate : float
        Of the nonlinear run's ``‖y(t)‖`` (NaN where it was not run).
    note : str
        Why a quantity is missing, or that the run blew up.
    eigenvalues : ndarray or None
        The linear loop's eigenvalues found (all, or the rightmost searched).
    result : SimulationResult or None
        The nonlinear run.

    Examples
    --------
    >>> row = LoopRun("design", "LQG", -0.25 + 0j, 1e-3, 1e-6, 0.25)
    >>> row.as_dict()["rightmost"]
    [-0.25, 0.0]
    """

    plant: str
    controller: str
    rightmost: complex
    y_peak: float
    y_final_over_peak: float
    decay_rate: float
    note: str = ""
    eigenvalues: np.ndarray | None = None
    result: object = None

    def as_dict(self) -> dict:
        """JSON-ready values (the eigenvalue as ``[re, im]``; not the eigenvalues and the run).

        Returns
        -------
        dict
            ``plant``, ``controller``, ``rightmost``, ``y_peak``, ``y_final_over_peak``,
            ``decay_rate``, ``note``.

        Examples
        --------
        >>> sorted(LoopRun("design", "K", -1 + 0j, 1.0, 0.5, 0.1).as_dict())[:3]
        ['controller', 'decay_rate', 'note']
        """
        return {"plant": self.plant, "controller": self.controller,
                "rightmost": [float(np.real(self.rightmost)), float(np.imag(self.rightmost))],
                "y_peak": self.y_peak, "y_final_over_peak": self.y_final_over_peak, "decay_rate": self.decay_rate,
                "note": self.note}


def design_lqg(model, regulator, *, rv: float = 1e-2, noise: float = 0.0, error_bounds=(1e-1, 1e-2, 1e-3),
               orders=()) -> tuple[LQGCompensator, dict]:
    """The LQG compensator of ``regulator``'s ``K`` and an observer, and its reduced compensators.

    The observer gain comes from :func:`~descriptorlqr.lqe` (RADI, ``qw = 1``, ``Bw = B``,
    measurement noise ``rv``), with its factor; the full-order compensator keeps both factors
    and reduces to the order of each error bound and each given order
    (:meth:`~descriptorlqr.compensator.LQGCompensator.reduce`), a compensator whose loop with the
    full plant is unstable being refused.

    Parameters
    ----------
    model : FlowModel
        The plant of the design.
    regulator : LQRResult
        The state feedback's result, with its factor ``S``.
    rv : float
        Measurement-noise intensity of the observer design.
    noise : float
        Standard deviation of the measurement noise in the compensators' steps.
    error_bounds : sequence of float
        Error bounds ``ε_r`` whose orders are reduced to.
    orders : sequence of int
        Further orders.

    Returns
    -------
    full : LQGCompensator
        Its ``estimator`` is the observer's result.
    reduced : dict
        ``{order: ReducedCompensator or StabilityError}`` (the refusal, whose ``result`` is the
        compensator), by increasing order.

    Raises
    ------
    ConvergenceError
        If the observer's Riccati solve misses its tolerance.
    ControlArgument
        If ``regulator`` has no factor.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)  # doctest: +SKIP
    >>> full, reduced = design_lqg(model, model.sys.lqr(lam=1.0))  # doctest: +SKIP
    """
    if regulator.S is None:
        raise ControlArgument("design_lqg needs the regulator's factor: solve lqr with factor=True")
    estimator = lqe(model.sys, rv=rv, method="radi", factor=True)
    full = LQGCompensator.from_results(model.sys, regulator, estimator, feedthrough=model.feedthrough, noise=noise)
    wanted = sorted({full.balancing.order_for(b) for b in error_bounds} | {int(r) for r in orders})
    reduced = {}
    for r in wanted:
        try:
            reduced[r] = full.reduce(r)
        except StabilityError as refusal:
            reduced[r] = refusal
    return full, reduced


def nearby_plants(build, level: int, Re: float, *, finer: bool = True) -> dict:
    """Plants around the design ``(level, Re)``: Re ± 10 % on its mesh, and the next finer level.

    Parameters
    ----------
    build : callable
        ``build(level=, Re=)`` returning a FlowModel (e.g. ``functools.partial(catalog.build, 'cylinder')``).
    level : int
        The design level.
    Re : float
        The design Reynolds number.
    finer : bool
        Include the next finer level at ``Re``.

    Returns
    -------
    dict
        ``{label: FlowModel}`` (``'Re 90, level 0'``, ...).

    Examples
    --------
    >>> labels = nearby_plants(lambda level, Re: (level, Re), 0, 100.0)
    >>> list(labels)
    ['Re 90, level 0', 'Re 110, level 0', 'Re 100, level 1']
    """
    plants = {}
    for change in RE_CHANGES:
        re = Re * (1.0 + change)
        plants[f"Re {re:g}, level {level}"] = build(level=level, Re=re)
    if finer:
        plants[f"Re {Re:g}, level {level + 1}"] = build(level=level + 1, Re=Re)
    return plants


def linear_eigenvalues(plant, controller) -> np.ndarray:
    """Finite eigenvalues of the linear loop of ``plant`` (a FlowModel) and ``controller``, rightmost first.

    ``None``: the open loop's (:func:`~descriptorlqr.spectrum.rightmost_eigs`); a state feedback
    ``K``: those of ``A − BK``; a compensator: those of
    :func:`~descriptorlqr.compensator.loop.loop_spectrum` — all of them for small loops, the
    rightmost searched for large ones.

    Parameters
    ----------
    plant : FlowModel
        The plant.
    controller : None, ndarray or compensator
        The controller.

    Returns
    -------
    ndarray
        The eigenvalues, by decreasing real part.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> class Plant:  # a FlowModel stand-in: its system is all that is used
    ...     sys = random_ode(12, unstable=[0.3], seed=0)
    >>> complex(np.round(linear_eigenvalues(Plant(), None)[0], 8))
    (0.3+0j)
    """
    sys = plant.sys
    if controller is None:
        lam = rightmost_eigs(sys)
    elif isinstance(controller, np.ndarray):
        lam = closed_loop_spectrum(sys, controller).eigenvalues
    elif getattr(controller, "loop_plant", None) is sys:  # reduce_lqg searched this loop already
        lam = controller.loop.eigenvalues
    else:
        lam = loop_spectrum(sys, controller).eigenvalues
    return lam[np.lexsort((-lam.imag, -lam.real))]


def loop_runs(plants: dict, controllers: dict, *, T: float, dt: float | None = None, amplitude: float = 1e-2,
              scheme: str = "semi-implicit", linear: bool = True, progress=print) -> list[LoopRun]:
    """Each controller on each plant: the linear loop's rightmost eigenvalue and the nonlinear run.

    A state feedback (an array) is applied only to plants of its own size (a finer mesh has other
    velocities); a compensator to every plant (it acts through the probes and the jets).

    Parameters
    ----------
    plants : dict
        ``{label: FlowModel}``.
    controllers : dict
        ``{label: None | K | compensator}``.
    T : float
        End time of the runs.
    dt : float, optional
        Step (the scheme's default otherwise).
    amplitude : float
        Amplitude of each plant's initial perturbation.
    scheme : str
        Time stepping.
    linear : bool
        Compute the linear loops' rightmost eigenvalues.
    progress : callable or None
        Called with a line per run.

    Returns
    -------
    list of LoopRun
        Plant by plant, controller by controller.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)  # doctest: +SKIP
    >>> rows = loop_runs({"design": model}, {"no feedback": None}, T=1.0)  # doctest: +SKIP
    """
    rows = []
    for plant_label, plant in plants.items():
        z0 = initial_perturbation(plant, amplitude=amplitude)
        for label, controller in controllers.items():
            if isinstance(controller, np.ndarray) and controller.shape[1] != plant.free.size:
                rows.append(LoopRun(plant_label, label, complex(np.nan), np.nan, np.nan, np.nan,
                                    "a state feedback of another mesh"))
                continue
            lam = linear_eigenvalues(plant, controller) if linear else None
            rightmost = complex(lam[0]) if lam is not None and lam.size else complex(np.nan)
            note, run = "", None
            try:
                run = simulate(plant, controller, T=T, dt=dt, z0=z0, scheme=scheme)
                ny = np.linalg.norm(run.y, axis=1)
                peak, final, rate = float(ny.max()), float(run.decay()["y_final_over_peak"]), decay_rate(run)
            except SimulationError as exc:
                peak = final = rate = np.nan
                note = f"blew up: {exc}"
            rows.append(LoopRun(plant_label, label, rightmost, peak, final, rate, note, lam, run))
            if progress is not None:
                progress(f"  {plant_label:18s} {label:28s} rightmost {rightmost.real:+.4f} {rightmost.imag:+.4f}j, "
                         f"final/peak ‖y‖ {final:.2e} {note}")
    return rows
