"""The paper's flow: the von Kármán vortex street behind an ellipse in a channel (section 4).

One user of the generic builder (:mod:`descriptorlqr.flows.builder`): the geometry is drawn by
:func:`~descriptorlqr.flows.geometry.channel_source`, the inflow is ``(4 (1 − y) y, 0)``, the two
feedback arcs on the rear of the ellipse blow normally with a profile parabolic in the ellipse's
angle, and the outputs are the vertical velocity at seven points on the centre line.
"""

from __future__ import annotations

import numpy as np

from ..validation import checked_arguments
from .builder import FlowSetup, build_flow_model
from .geometry import PAPER_TABLE1, ChannelGeometry, channel_source, geometry_for_level
from .model import FlowModel

__all__ = ["von_karman", "von_karman_setup", "inflow_profile", "SEARCH_SHIFTS"]

#: Where the large-scale searches look for the unstable eigenvalues of the vortex street: its
#: shedding modes have imaginary parts 2-6 at Re 50-500 (``sys.search_shifts`` of the model; the
#: middle one is the shift-and-invert centre of the eigenvalue plots, ``model.eig_shift``).
SEARCH_SHIFTS = (0.5, 0.5 + 3j, 0.5 + 6j)


def inflow_profile(x: np.ndarray) -> np.ndarray:
    """Parabolic inflow ``(4 (1 − y) y, 0)`` at points ``x`` of shape ``(2, n)``.

    Parameters
    ----------
    x : ndarray, (2, n)
        Points.

    Returns
    -------
    ndarray, (2, n)
        The inflow velocity.

    Examples
    --------
    >>> inflow_profile(np.array([[0.0, 0.0], [0.5, 1.0]]))
    array([[1., 0.],
           [0., 0.]])
    """
    return np.vstack([4.0 * (1.0 - x[1]) * x[1], np.zeros_like(x[1])])


def von_karman_setup(geom: ChannelGeometry) -> FlowSetup:
    """The builder's set-up of the vortex street for a channel geometry.

    Parameters
    ----------
    geom : ChannelGeometry
        The channel, obstacle, feedback arcs, probes and mesh sizes.

    Returns
    -------
    FlowSetup
        Inflow ``inflow``, no-slip ``walls`` and ``obstacle``, controls ``feed1`` and ``feed2``,
        outflow ``outflow``, probes at ``geom.probe_points()``; ``Re = 1/ν`` (unit channel width
        and peak inflow).

    Examples
    --------
    >>> von_karman_setup(geometry_for_level(0)).name
    'von Karman'
    """
    return FlowSetup(channel_source(geom), inflow={"inflow": inflow_profile}, walls=("walls", "obstacle"),
                     controls={"feed1": lambda x: geom.feed_profile(x, 0), "feed2": lambda x: geom.feed_profile(x, 1)},
                     outflow=("outflow",), probes=geom.probe_points(), obstacle=("obstacle",),
                     search_shifts=SEARCH_SHIFTS, name="von Karman", published_sizes=PAPER_TABLE1)


@checked_arguments
def von_karman(level: int = 1, Re: float = 300.0, *, backend: str = "auto", memory_budget: int | None = None,
               steady_tol: float = 1e-10, progress: bool | None = None, **geometry) -> FlowModel:
    """Build the linearised von Kármán vortex street model.

    Parameters
    ----------
    level : int
        Refinement level: 0 (coarse teaching mesh) or 1-6 (Table 1 of the paper).
    Re : float
        Reynolds number (reference velocity 1, channel width 1).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver for the steady solve and the saddle-point layer.
    memory_budget : int, optional
        Factor-cache budget in bytes for the system's saddle-point solver.
    steady_tol : float
        Tolerance of the steady Newton solve.
    progress : bool, optional
        Progress bar over the phases (mesh, assembly, steady Newton per continuation step,
        linearisation): ``None`` (default) on levels ≥ 2 when standard error is a terminal or in a
        Jupyter kernel, ``True`` always, ``False`` never; the phases go to ``logging`` (INFO)
        either way (:mod:`descriptorlqr.progress`).
    **geometry
        Overrides of :class:`~descriptorlqr.flows.geometry.ChannelGeometry` fields (e.g.
        ``length``, ``feed_angles``, ``h_far``, ``h_wake``, ``h_obstacle``, ``probes``).

    Returns
    -------
    FlowModel
        See :mod:`descriptorlqr.flows.model` for the relation between ``sys``'s state and ``v − w``.

    Raises
    ------
    ValueError
        If ``level`` is not a known level, ``Re`` is not positive, a geometry value is invalid,
        a probe is not a mesh vertex or lies on a Dirichlet boundary, or ``backend`` is unknown.
    ControlArgument
        If a geometry override is not a field of ``ChannelGeometry``, or ``memory_budget`` is
        not positive.
    ConvergenceError
        If the steady Newton solve does not reach ``steady_tol``.
    SolverError
        If a sparse factorisation fails.

    Examples
    --------
    The level-0 teaching mesh builds in about 2 s:

    >>> model = von_karman(level=0, Re=100)
    >>> model.summary()
    'von Karman level 0, Re=100: n_v=1066, n_p=173, n_r=2, n_a=7'
    """
    geom = geometry_for_level(level, **geometry)
    show = (None if level >= 2 else False) if progress is None else progress  # levels 0-1 take seconds
    model = build_flow_model(von_karman_setup(geom), Re, level=level, backend=backend, memory_budget=memory_budget,
                             steady_tol=steady_tol, progress=show)
    model.geometry = geom
    return model
