"""The DFG benchmark cylinder (Schäfer & Turek 1996) with two blowing jets, for feedback control.

The channel is ``(0, 2.2) × (0, 0.41)`` with a cylinder of diameter ``D = 0.1`` centred at
``(0.2, 0.2)`` (slightly below the centre line, so the steady flow has lift); the inflow is
parabolic with mean velocity ``U``, the outflow do-nothing.  The units are the benchmark's:
density 1, ``ν = 10⁻³``, ``Re = U D / ν`` (so ``U = Re / 100``: the case 2D-1 is Re 20 with
``U = 0.2``, the case 2D-2 Re 100 with ``U = 1``), time in seconds.

The controls are two jets on the top and bottom of the cylinder (centred at 90° and 270°, 10°
wide, blowing normally with a parabolic profile: the set-up of Rabault et al., J. Fluid Mech.
2019); the outputs are the vertical velocity at seven points on the line ``y = 0.2`` in the wake.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from functools import partial

import numpy as np

from ..errors import ControlArgument
from ..validation import checked_arguments
from .builder import FlowSetup, Parabolic, build_flow_model
from .drawing import (
    background_mesh_only,
    box_size,
    channel_sides,
    distance_threshold,
    line_probes,
    name_groups,
    surface_with_hole,
)
from .model import FlowModel

__all__ = ["CylinderGeometry", "CYLINDER_LEVELS", "DFG_REFERENCE", "cylinder", "cylinder_geometry", "cylinder_setup"]

#: Mesh sizes ``(h_far, h_wake, h_cylinder)`` of the refinement levels; each level divides them by √2.
CYLINDER_LEVELS: dict[int, tuple[float, float, float]] = {
    k: (0.06 * 2 ** (-k / 2), 0.03 * 2 ** (-k / 2), 0.008 * 2 ** (-k / 2)) for k in range(7)
}

#: The published reference intervals of the benchmark (Schäfer & Turek 1996, Table 4 and 5):
#: steady case 2D-1 (Re 20) and periodic case 2D-2 (Re 100).
DFG_REFERENCE: dict[str, dict[str, tuple[float, float]]] = {
    "2D-1": {"drag_coefficient": (5.57, 5.59), "lift_coefficient": (0.0104, 0.0110),
             "pressure_difference": (0.1172, 0.1176)},
    "2D-2": {"max_drag_coefficient": (3.22, 3.24), "max_lift_coefficient": (0.99, 1.01),
             "strouhal": (0.295, 0.305), "pressure_difference": (2.46, 2.50)},
}

#: Where the eigenvalue searches look: the shedding pair of the cylinder has imaginary part 8.4
#: at Re 50 and 17.2 at Re 100 (level 0; the middle shift is the plots' shift-and-invert centre).
CYLINDER_SHIFTS = (1.0, 1.0 + 10j, 2.0 + 18j, 2.0 + 28j)


#: The flow's time unit for the default steps: the shedding period at Re 100 is 0.33 s, 4.5 times
#: shorter than the vortex street's (1.5), so ``simulate`` steps 0.005 s (semi-implicit) by default.
TIME_SCALE = 0.25


@dataclass(frozen=True)
class CylinderGeometry:
    """Parameters of the DFG channel with a cylinder and two jets.

    Parameters
    ----------
    length, height : float
        The channel ``(0, length) × (0, height)``.
    center : tuple of float
        Centre of the cylinder.
    diameter : float
        Its diameter ``D``.
    jet_angles : tuple of float
        Centres in degrees of the two jets (from the rear point, counter-clockwise).
    jet_width : float
        Angular width of each jet in degrees.
    h_far, h_wake, h_cylinder : float
        Mesh sizes far away, in the wake box and on the cylinder.
    wake_box : tuple of float
        ``(x0, x1, y0, y1)`` of the refined wake.
    probes : int or array_like
        Number of wake probes equispaced on ``y = center[1]`` for ``x`` in ``probe_range``, or an
        ``(n, 2)`` array of points.
    probe_range : tuple of float
        ``x``-range of the default probes.

    Examples
    --------
    >>> CylinderGeometry().probe_points()[[0, -1]]
    array([[0.4, 0.2],
           [1. , 0.2]])
    """

    length: float = 2.2
    height: float = 0.41
    center: tuple[float, float] = (0.2, 0.2)
    diameter: float = 0.1
    jet_angles: tuple[float, float] = (90.0, 270.0)
    jet_width: float = 10.0
    h_far: float = CYLINDER_LEVELS[1][0]
    h_wake: float = CYLINDER_LEVELS[1][1]
    h_cylinder: float = CYLINDER_LEVELS[1][2]
    wake_box: tuple[float, float, float, float] = (0.1, 1.2, 0.08, 0.32)
    probes: int | tuple = 7
    probe_range: tuple[float, float] = (0.4, 1.0)

    def __post_init__(self) -> None:
        for name in ("length", "height", "diameter", "jet_width", "h_far", "h_wake", "h_cylinder"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive and finite, got {value!r}")
        cx, cy = self.center
        r = self.diameter / 2
        if not (r < cx < self.length - r and r < cy < self.height - r):
            raise ValueError("the cylinder must lie strictly inside the channel")
        a, b = sorted(self.jet_angles)
        w = self.jet_width
        if not (0 < a - w / 2 and a + w / 2 < b - w / 2 and b + w / 2 < 360 and 0 < w < 90):
            raise ValueError(f"jet_angles {self.jet_angles} with jet_width {w} must give two disjoint jets inside "
                             "(0, 360) degrees, each narrower than 90")

    def probe_points(self) -> np.ndarray:
        """Observation points as an ``(n, 2)`` array.

        Returns
        -------
        ndarray, (n, 2)
            The probes (mesh vertices of the geometry).

        Raises
        ------
        ValueError
            If ``probes`` is neither a positive count nor an ``(n, 2)`` array.

        Examples
        --------
        >>> CylinderGeometry(probes=3).probe_points()
        array([[0.4, 0.2],
               [0.7, 0.2],
               [1. , 0.2]])
        """
        return line_probes(self.probes, self.probe_range, self.center[1])

    def pressure_points(self) -> tuple[tuple[float, float], tuple[float, float]]:
        """The benchmark's front and back points of the cylinder, ``(x_c ∓ D/2, y_c)``.

        Returns
        -------
        tuple
            ``((0.15, 0.2), (0.25, 0.2))`` for the benchmark geometry.

        Examples
        --------
        >>> CylinderGeometry().pressure_points()
        ((0.15000000000000002, 0.2), (0.25, 0.2))
        """
        cx, cy = self.center
        r = self.diameter / 2
        return (cx - r, cy), (cx + r, cy)


def cylinder_geometry(level: int, **overrides) -> CylinderGeometry:
    """The geometry with the mesh sizes of a level, overridden by keyword arguments.

    Parameters
    ----------
    level : int
        A key of :data:`CYLINDER_LEVELS`.
    **overrides
        Fields of :class:`CylinderGeometry`.

    Returns
    -------
    CylinderGeometry
        The geometry.

    Raises
    ------
    ValueError
        If ``level`` is unknown or a value is invalid.
    ControlArgument
        If an override is not a field of ``CylinderGeometry``.

    Examples
    --------
    >>> cylinder_geometry(0).h_cylinder
    0.008
    """
    if level not in CYLINDER_LEVELS:
        raise ValueError(f"level must be one of {sorted(CYLINDER_LEVELS)}, got {level!r}")
    unknown = sorted(set(overrides) - {f.name for f in fields(CylinderGeometry)})
    if unknown:
        raise ControlArgument(f"unknown geometry parameter(s) {unknown}; CylinderGeometry has "
                              f"{[f.name for f in fields(CylinderGeometry)]}")
    h_far, h_wake, h_cyl = CYLINDER_LEVELS[level]
    return replace(CylinderGeometry(h_far=h_far, h_wake=h_wake, h_cylinder=h_cyl), **overrides)


def _draw_cylinder(geom: CylinderGeometry) -> None:
    import gmsh

    cx, cy = geom.center
    r = geom.diameter / 2
    sides = channel_sides(geom.length, geom.height)
    geo = gmsh.model.geo
    centre = geo.addPoint(cx, cy, 0)
    w = geom.jet_width / 2
    ends = sorted({0.0, 180.0, *(j + s * w for j in geom.jet_angles for s in (-1, 1))})
    pts = [geo.addPoint(cx + r * np.cos(np.radians(t)), cy + r * np.sin(np.radians(t)), 0) for t in ends]
    arcs = [geo.addCircleArc(pts[k], centre, pts[(k + 1) % len(pts)]) for k in range(len(pts))]
    jets = [arcs[ends.index(j - w)] for j in geom.jet_angles]
    surface, probes = surface_with_hole(sides, arcs, geom.probe_points())
    name_groups([(1, [sides[3]], "inflow"), (1, [sides[1]], "outflow"), (1, [sides[0], sides[2]], "walls"),
                 (1, arcs, "cylinder"), (1, [jets[0]], "jet1"), (1, [jets[1]], "jet2"),
                 (2, [surface], "fluid"), (0, probes, "probes")])
    near = distance_threshold(arcs, geom.h_cylinder, geom.h_far, 0.2 * r, 6 * r, 400)
    background_mesh_only([near, box_size(geom.wake_box, geom.h_wake, geom.h_far, 0.1)])


def cylinder_setup(geom: CylinderGeometry) -> FlowSetup:
    """The builder's set-up of the DFG cylinder with two jets.

    Parameters
    ----------
    geom : CylinderGeometry
        The channel, cylinder, jets, probes and mesh sizes.

    Returns
    -------
    FlowSetup
        Parabolic inflow of mean velocity ``Re / 100`` (peak 1.5 at Re 100), no-slip ``walls`` and
        ``cylinder``, controls ``jet1`` (top) and ``jet2`` (bottom) with parabolic normal profiles
        of peak 1, do-nothing ``outflow``, the forces on ``cylinder``, ``ν = 10⁻³``.

    Examples
    --------
    >>> cylinder_setup(CylinderGeometry()).scales(100.0)
    (0.001, 1.0)
    """
    return FlowSetup(partial(_draw_cylinder, geom), inflow={"inflow": Parabolic(1.5)}, walls=("walls", "cylinder"),
                     controls={"jet1": Parabolic(), "jet2": Parabolic()}, outflow=("outflow",), probes="probes",
                     obstacle=("cylinder",), reference_length=geom.diameter, reference_velocity=1.0, viscosity=1e-3,
                     pressure_points=geom.pressure_points(), time_scale=TIME_SCALE,
                     perturbation=((geom.center[0] + 1.5 * geom.diameter, geom.center[1]), geom.diameter / 2),
                     search_shifts=CYLINDER_SHIFTS, name="DFG cylinder")


@checked_arguments
def cylinder(level: int = 1, Re: float = 100.0, *, backend: str = "auto", memory_budget: int | None = None,
             steady_tol: float = 1e-10, progress: bool | None = None, **geometry) -> FlowModel:
    """Build the linearised DFG cylinder flow with two jets.

    Parameters
    ----------
    level : int
        Refinement level, a key of :data:`CYLINDER_LEVELS` (0 coarse ... 6 fine).
    Re : float
        Reynolds number ``U D / ν`` with the mean inflow ``U`` and ``ν = 10⁻³`` (20: case 2D-1,
        100: case 2D-2).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver for the steady solve and the saddle-point layer.
    memory_budget : int, optional
        Factor-cache budget in bytes for the system's saddle-point solver.
    steady_tol : float
        Tolerance of the steady Newton solve.
    progress : bool, optional
        Progress bar over the build phases: ``None`` (default) on levels ≥ 3 when standard error
        is a terminal or in a Jupyter kernel, ``True`` always, ``False`` never.
    **geometry
        Overrides of :class:`CylinderGeometry` fields (``jet_width``, ``probes``, mesh sizes, ...).

    Returns
    -------
    FlowModel
        The model; :meth:`~descriptorlqr.flows.model.FlowModel.forces` gives the drag and lift
        coefficients and :meth:`~descriptorlqr.flows.model.FlowModel.pressure_difference` the
        benchmark's ``Δp`` of its steady flow.

    Raises
    ------
    ValueError
        If ``level`` is unknown, ``Re`` is not positive, or a geometry value is invalid.
    ControlArgument
        If a geometry override is not a field of ``CylinderGeometry``.
    ConvergenceError
        If the steady Newton solve does not reach ``steady_tol``.
    SolverError
        If a sparse factorisation fails.

    Examples
    --------
    >>> model = cylinder(level=0, Re=20)
    >>> model.summary()
    'DFG cylinder level 0, Re=20: n_v=8038, n_p=1111, n_r=2, n_a=7'
    """
    geom = cylinder_geometry(level, **geometry)
    show = (None if level >= 3 else False) if progress is None else progress
    model = build_flow_model(cylinder_setup(geom), Re, level=level, backend=backend, memory_budget=memory_budget,
                             steady_tol=steady_tol, progress=show)
    model.geometry = geom
    return model
