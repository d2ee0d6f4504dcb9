"""Channel with an elliptic obstacle: gmsh geometry, refinement levels, boundary tags.

The domain is the channel ``(0, L) x (0, 1)`` with an ellipse centred at ``(1, 0.5)``,
``1/5`` wide and ``1/3`` high (section 4 of Bänsch, Benner, Saak, Weichelt 2015).
Two feedback boundaries are arcs on the rear of the ellipse, symmetric about ``y = 0.5``.
The geometry is drawn with gmsh's Python API, its boundaries named by physical groups
(:func:`channel_source`); :mod:`descriptorlqr.flows.builder` meshes it and builds the model.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, fields, replace
from functools import partial

import numpy as np

from ..errors import ControlArgument
from .drawing import (
    background_mesh_only,
    box_size,
    channel_sides,
    distance_threshold,
    line_probes,
    name_groups,
    surface_with_hole,
)
from .paper import PAPER_TABLE1

__all__ = ["ChannelGeometry", "LEVEL_SIZES", "PAPER_TABLE1", "geometry_for_level", "channel_source"]

#: Mesh sizes ``(h_far, h_wake, h_obstacle)`` per refinement level.  Level 0 is the coarse
#: wake-resolving teaching mesh; levels 1-6 are calibrated to the unknown counts of Table 1.
LEVEL_SIZES: dict[int, tuple[float, float, float]] = {
    0: (0.5, 0.15, 0.05),
}
_LEVEL1 = (0.16, 0.075, 0.022)
# Per-level correction so that the unknown counts track Table 1 (tests/test_geometry.py checks them).
_CORRECTION = {1: 1.11, 2: 1.075, 3: 1.05, 4: 1.04, 5: 1.03, 6: 1.025}
for _lvl, _c in _CORRECTION.items():
    _s = _c * (PAPER_TABLE1[1][1] / PAPER_TABLE1[_lvl][1]) ** 0.5
    LEVEL_SIZES[_lvl] = tuple(h * _s for h in _LEVEL1)


@dataclass(frozen=True)
class ChannelGeometry:
    """Parameters of the von Kármán channel geometry.

    Parameters
    ----------
    length : float
        Channel length ``L`` (the channel is ``(0, L) x (0, 1)``).
    center : tuple of float
        Centre of the elliptic obstacle.
    width, height : float
        Full width (x) and height (y) of the ellipse.
    feed_angles : tuple of float
        Angular extent ``(start, end)`` in degrees of the upper feedback arc, measured from the
        rear point of the ellipse; the lower arc is its mirror image.
    h_far, h_wake, h_obstacle : float
        Target mesh sizes in the far field, in the near-wake box and on the obstacle.
    wake_box : tuple of float
        ``(x0, x1, y0, y1)`` of the refined near-wake region.
    probes : int or array_like
        Number of observation points equispaced on ``y = 0.5`` for ``x`` in ``probe_range``,
        or an explicit ``(n, 2)`` array of points.  Probe points are mesh vertices.
    probe_range : tuple of float
        ``x``-range of the default probes (the 3rd and 4th fifths of a length-5 channel).
    """

    length: float = 5.0
    center: tuple[float, float] = (1.0, 0.5)
    width: float = 0.2
    height: float = 1.0 / 3.0
    feed_angles: tuple[float, float] = (30.0, 60.0)
    h_far: float = LEVEL_SIZES[1][0]
    h_wake: float = LEVEL_SIZES[1][1]
    h_obstacle: float = LEVEL_SIZES[1][2]
    wake_box: tuple[float, float, float, float] = (0.8, 2.5, 0.2, 0.8)
    probes: int | tuple = 7
    probe_range: tuple[float, float] = (2.0, 4.0)
    extra: dict = field(default_factory=dict, compare=False)

    def __post_init__(self) -> None:
        a0, a1 = self.feed_angles
        if not 0.0 < a0 < a1 < 90.0:
            raise ValueError(f"feed_angles must satisfy 0 < start < end < 90 degrees, got {self.feed_angles}")
        for name in ("length", "width", "height", "h_far", "h_wake", "h_obstacle"):
            if not np.isfinite(getattr(self, name)) or getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive and finite, got {getattr(self, name)}")
        cx, cy = self.center
        if not (self.width / 2 < cx < self.length - self.width / 2 and self.height / 2 < cy < 1 - self.height / 2):
            raise ValueError("the obstacle must lie strictly inside the channel")

    @property
    def semi_axes(self) -> tuple[float, float]:
        """Semi-axes ``(a, b)`` of the ellipse in x and y."""
        return self.width / 2.0, self.height / 2.0

    def probe_points(self) -> np.ndarray:
        """Observation points as an ``(n, 2)`` array."""
        return line_probes(self.probes, self.probe_range, self.center[1])

    def obstacle_angle(self, x: np.ndarray) -> np.ndarray:
        """Angle in degrees of points ``x`` (shape ``(2, n)``) in the ellipse's parametrisation."""
        a, b = self.semi_axes
        return np.degrees(np.arctan2((x[1] - self.center[1]) / b, (x[0] - self.center[0]) / a))

    def on_obstacle(self, x: np.ndarray, tol: float = 1e-3) -> np.ndarray:
        """Boolean mask of points on (the polygonal approximation of) the ellipse."""
        a, b = self.semi_axes
        r = ((x[0] - self.center[0]) / a) ** 2 + ((x[1] - self.center[1]) / b) ** 2
        return r < 1.0 + tol

    def feed_parameter(self, x: np.ndarray, i: int) -> np.ndarray:
        """Arc parameter ``s`` in ``[0, 1]`` of points on feedback arc ``i`` (``nan`` elsewhere)."""
        a0, a1 = self.feed_angles
        ang = self.obstacle_angle(x) * (1 if i == 0 else -1)
        s = (ang - a0) / (a1 - a0)
        inside = self.on_obstacle(x, tol=0.05) & (s >= -1e-9) & (s <= 1 + 1e-9)
        return np.where(inside, np.clip(s, 0.0, 1.0), np.nan)

    def feed_profile(self, x: np.ndarray, i: int) -> np.ndarray:
        """Parabolic normal blowing profile ``q_i`` at points ``x``; shape ``(2, n)``.

        ``q_i = 4 s (1 - s) n`` with the unit normal ``n`` pointing out of the obstacle into
        the fluid and ``s`` the arc parameter; zero off the arc and at its ends.
        """
        s = self.feed_parameter(x, i)
        mag = np.where(np.isnan(s), 0.0, 4.0 * np.nan_to_num(s) * (1.0 - np.nan_to_num(s)))
        a, b = self.semi_axes
        nx = (x[0] - self.center[0]) / a**2
        ny = (x[1] - self.center[1]) / b**2
        nrm = np.hypot(nx, ny)
        nrm[nrm == 0] = 1.0
        return np.vstack([mag * nx / nrm, mag * ny / nrm])


def geometry_for_level(level: int, **overrides) -> ChannelGeometry:
    """Geometry with the mesh sizes of a refinement level, overridden by keyword arguments."""
    if level not in LEVEL_SIZES:
        raise ValueError(f"level must be one of {sorted(LEVEL_SIZES)}, got {level!r}")
    h_far, h_wake, h_obs = LEVEL_SIZES[level]
    base = ChannelGeometry(h_far=h_far, h_wake=h_wake, h_obstacle=h_obs)
    unknown = sorted(set(overrides) - {f.name for f in fields(ChannelGeometry)})
    if unknown:
        raise ControlArgument(f"unknown geometry parameter(s) {unknown}; ChannelGeometry has "
                              f"{[f.name for f in fields(ChannelGeometry)]}")
    return replace(base, **overrides)


def channel_source(geom: ChannelGeometry) -> Callable[[], None]:
    """The gmsh geometry of the channel as a function for :func:`~descriptorlqr.flows.mesh.mesh_from_gmsh`.

    Parameters
    ----------
    geom : ChannelGeometry
        The channel, obstacle, feedback arcs, probes and mesh sizes.

    Returns
    -------
    callable
        Draws the geometry into the current gmsh model: physical groups ``inflow`` (x = 0),
        ``outflow`` (x = L), ``walls`` (y = 0, 1), ``obstacle`` (the whole ellipse), ``feed1``
        (upper rear arc), ``feed2`` (lower rear arc), the surface ``fluid`` and the points
        ``probes``; with the mesh-size fields of the level.

    Examples
    --------
    >>> from descriptorlqr.flows.mesh import mesh_from_gmsh
    >>> gm = mesh_from_gmsh(channel_source(geometry_for_level(0)))
    >>> sorted(gm.mesh.boundaries)
    ['feed1', 'feed2', 'inflow', 'obstacle', 'outflow', 'walls']
    """
    return partial(_draw_channel, geom)


def _draw_channel(geom: ChannelGeometry) -> None:
    import gmsh

    cx, cy = geom.center
    a, b = geom.semi_axes
    a0, a1 = geom.feed_angles
    gmsh.model.add("von_karman")
    geo = gmsh.model.geo
    sides = channel_sides(geom.length, 1.0)
    centre = geo.addPoint(cx, cy, 0)
    major = geo.addPoint(cx, cy + b, 0)  # the major axis is vertical (b > a)
    angles = [0.0, a0, a1, 90.0, 180.0, 270.0, 360.0 - a1, 360.0 - a0]
    pts = [geo.addPoint(cx + a * np.cos(np.radians(t)), cy + b * np.sin(np.radians(t)), 0) for t in angles]
    arcs = [geo.addEllipseArc(pts[k], centre, major, pts[(k + 1) % len(pts)]) for k in range(len(pts))]
    surface, probes = surface_with_hole(sides, arcs, geom.probe_points())
    name_groups([(1, [sides[3]], "inflow"), (1, [sides[1]], "outflow"), (1, [sides[0], sides[2]], "walls"),
                 (1, arcs, "obstacle"), (1, [arcs[1]], "feed1"), (1, [arcs[6]], "feed2"),
                 (2, [surface], "fluid"), (0, probes, "probes")])
    near = distance_threshold(arcs, geom.h_obstacle, geom.h_far, 0.02, 0.6, 200)
    feed = distance_threshold([arcs[1], arcs[6]], 0.6 * geom.h_obstacle, geom.h_far, 0.01, 0.3, 100)
    background_mesh_only([near, feed, box_size(geom.wake_box, geom.h_wake, geom.h_far, 0.3)])
