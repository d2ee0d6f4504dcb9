"""Small gmsh-API steps shared by the built-in geometries: a channel around a body, named groups, sizes."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["line_probes", "channel_sides", "surface_with_hole", "name_groups", "distance_threshold", "box_size",
           "background_mesh_only"]


def line_probes(probes, x_range: tuple[float, float], y: float) -> np.ndarray:
    """Probe points: ``probes`` equispaced on the line ``y`` over ``x_range``, or given points.

    Parameters
    ----------
    probes : int or array_like
        A count, or an ``(n, 2)`` array of points.
    x_range : tuple of float
        ``x``-range of the equispaced probes.
    y : float
        Their height.

    Returns
    -------
    ndarray, (n, 2)
        The points.

    Raises
    ------
    ValueError
        If ``probes`` is neither a positive count nor an ``(n, 2)`` array.

    Examples
    --------
    >>> line_probes(3, (2.0, 4.0), 0.5)
    array([[2. , 0.5],
           [3. , 0.5],
           [4. , 0.5]])
    """
    if isinstance(probes, (int, np.integer)):
        if probes < 1:
            raise ValueError(f"probes must be at least 1, got {probes}")
        x = np.linspace(*x_range, int(probes))
        return np.column_stack([x, np.full_like(x, y)])
    points = np.asarray(probes, dtype=float)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"probes must be an int or an (n, 2) array, got shape {points.shape}")
    return points


def channel_sides(length: float, height: float) -> list[int]:
    """Draw the sides of the channel ``(0, length) × (0, height)``.

    Parameters
    ----------
    length, height : float
        The channel.

    Returns
    -------
    list of int
        gmsh line tags ``[bottom, outflow, top, inflow]``, counter-clockwise.

    Examples
    --------
    >>> bottom, outflow, top, inflow = channel_sides(2.2, 0.41)  # doctest: +SKIP
    """
    import gmsh

    geo = gmsh.model.geo
    corners = [geo.addPoint(0, 0, 0), geo.addPoint(length, 0, 0), geo.addPoint(length, height, 0),
               geo.addPoint(0, height, 0)]
    return [geo.addLine(corners[k], corners[(k + 1) % 4]) for k in range(4)]


def surface_with_hole(sides: Sequence[int], body: Sequence[int], probes) -> tuple[int, list[int]]:
    """The fluid surface inside ``sides`` around the closed curve ``body``, with embedded probe points.

    Parameters
    ----------
    sides : sequence of int
        gmsh curve tags of the outer boundary, in order.
    body : sequence of int
        gmsh curve tags of the obstacle's boundary, in order around it.
    probes : array_like, (n, 2)
        Points embedded in the surface (they become mesh vertices).

    Returns
    -------
    tuple
        The surface tag and the probe point tags (the geometry is synchronised).

    Examples
    --------
    >>> surface, probe_tags = surface_with_hole(sides, arcs, [(2.0, 0.5)])  # doctest: +SKIP
    """
    import gmsh

    geo = gmsh.model.geo
    surface = geo.addPlaneSurface([geo.addCurveLoop(list(sides)), geo.addCurveLoop(list(body))])
    probe_tags = [geo.addPoint(px, py, 0) for px, py in probes]
    geo.synchronize()
    gmsh.model.mesh.embed(0, probe_tags, 2, surface)
    return surface, probe_tags


def name_groups(groups) -> None:
    """Add physical groups ``(dim, tags, name)`` to the current gmsh model.

    Parameters
    ----------
    groups : iterable of tuple
        ``(dimension, entity tags, name)``.

    Returns
    -------
    None

    Examples
    --------
    >>> name_groups([(1, [4], "inflow"), (0, [9], "probes")])  # doctest: +SKIP
    """
    import gmsh

    for dim, tags, name in groups:
        gmsh.model.addPhysicalGroup(dim, list(tags), name=name)


def distance_threshold(curves: Sequence[int], size_min: float, size_max: float, dist_min: float, dist_max: float,
                       sampling: int) -> int:
    """A size field growing from ``size_min`` near ``curves`` to ``size_max`` beyond ``dist_max``.

    Parameters
    ----------
    curves : sequence of int
        gmsh curve tags.
    size_min, size_max : float
        Mesh sizes near and far.
    dist_min, dist_max : float
        Distances where the size starts and stops growing.
    sampling : int
        Points per curve of the distance computation.

    Returns
    -------
    int
        The field tag.

    Examples
    --------
    >>> near = distance_threshold(arcs, 0.01, 0.1, 0.02, 0.6, 200)  # doctest: +SKIP
    """
    import gmsh

    field = gmsh.model.mesh.field
    dist = field.add("Distance")
    field.setNumbers(dist, "CurvesList", list(curves))
    field.setNumber(dist, "Sampling", sampling)
    threshold = field.add("Threshold")
    for key, value in (("InField", dist), ("SizeMin", size_min), ("SizeMax", size_max), ("DistMin", dist_min),
                       ("DistMax", dist_max)):
        field.setNumber(threshold, key, value)
    return threshold


def box_size(box: tuple[float, float, float, float], size_in: float, size_out: float, thickness: float) -> int:
    """A size field ``size_in`` inside the box ``(x0, x1, y0, y1)``, ``size_out`` outside.

    Parameters
    ----------
    box : tuple of float
        ``(x0, x1, y0, y1)``.
    size_in, size_out : float
        Mesh sizes inside and outside.
    thickness : float
        Width of the transition layer.

    Returns
    -------
    int
        The field tag.

    Examples
    --------
    >>> wake = box_size((0.8, 2.5, 0.2, 0.8), 0.05, 0.2, 0.3)  # doctest: +SKIP
    """
    import gmsh

    field = gmsh.model.mesh.field
    tag = field.add("Box")
    x0, x1, y0, y1 = box
    for key, value in (("VIn", size_in), ("VOut", size_out), ("XMin", x0), ("XMax", x1), ("YMin", y0), ("YMax", y1),
                       ("Thickness", thickness)):
        field.setNumber(tag, key, value)
    return tag


def background_mesh_only(fields: Sequence[int]) -> None:
    """Mesh with the minimum of ``fields`` alone (not the points, curvature or boundary), Frontal-Delaunay.

    Parameters
    ----------
    fields : sequence of int
        Size-field tags.

    Returns
    -------
    None

    Examples
    --------
    >>> background_mesh_only([near, wake])  # doctest: +SKIP
    """
    import gmsh

    field = gmsh.model.mesh.field
    total = field.add("Min")
    field.setNumbers(total, "FieldsList", list(fields))
    field.setAsBackgroundMesh(total)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.Algorithm", 6)
