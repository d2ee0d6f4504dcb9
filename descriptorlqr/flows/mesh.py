"""A 2D gmsh mesh with physical groups, handed to scikit-fem in memory.

The source is a ``.geo`` file (meshed here), a ``.msh`` file (read as it is) or a Python function
that builds the geometry with the gmsh API into the current gmsh model (meshed here unless the
function did).  Physical groups of dimension 1 become the named boundaries of the
:class:`skfem.MeshTri` (``mesh.boundaries``), physical groups of dimension 0 become named point
sets (``probes`` for example).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from skfem import MeshTri

from ..errors import ControlArgument
from .geo_script import check_geo_script

__all__ = ["GmshMesh", "mesh_from_gmsh"]

#: gmsh element types: 3-node and 6-node triangles, 2-node and 3-node lines.
_TRIANGLES, _LINES = (2, 9), (1, 8)


@dataclass
class GmshMesh:
    """A triangle mesh with the physical groups of its gmsh source.

    Parameters
    ----------
    mesh : skfem.MeshTri
        Vertices and triangles; ``mesh.boundaries`` maps each 1D physical group to its facets.
    points : dict
        Name of each 0D physical group → ``(k, 2)`` array of its point coordinates.

    Examples
    --------
    >>> from skfem import MeshTri
    >>> GmshMesh(MeshTri(), {"probes": np.zeros((1, 2))}).points["probes"].shape
    (1, 2)
    """

    mesh: MeshTri
    points: dict = field(default_factory=dict)


def mesh_from_gmsh(source: str | Path | Callable[[], None], *, trusted: bool = False) -> GmshMesh:
    """Mesh a gmsh geometry and return it with its physical groups.

    Parameters
    ----------
    source : str, path or callable
        A ``.geo`` file (meshed in 2D here), a ``.msh`` file (its mesh is used as stored), or a
        function without arguments that builds the geometry into the current gmsh model with the
        gmsh Python API (physical groups included; it may set mesh sizes and generate the mesh
        itself, else it is meshed here).
    trusted : bool
        Whether a ``.geo`` file may act outside its geometry.  By default a file that would run a
        command, write or delete files or end the process while gmsh reads it (``SystemCall``,
        ``Printf(...) > "file"``, ...; :func:`~descriptorlqr.flows.geo_script.check_geo_script`)
        is refused before gmsh sees it.

    Returns
    -------
    GmshMesh
        The mesh, with one named boundary per 1D physical group and one point set per 0D one.

    Raises
    ------
    ControlArgument
        If ``source`` is neither a ``.geo``/``.msh`` file nor a callable, the file does not
        exist, is a ``.geo`` file that would act outside its geometry (unless ``trusted``), cannot
        be read or meshed by gmsh (its message, with the file's name: a syntax error, a truncated
        ``.msh``), the mesh has no triangles (or has elements that are not triangles), or there is
        no named 1D physical group.
    Exception
        What a ``source`` function raises, re-raised.

    Notes
    -----
    When gmsh is not initialised by the caller, it is initialised here without reading the
    user's gmsh configuration files (``~/.gmshrc``, ``~/.gmsh-options``: their mesh options would
    change the mesh) and with its FLTK preferences in a private temporary folder (gmsh rewrites
    ``~/.fltk/fltk.org/fltk.prefs`` when initialised).

    Examples
    --------
    A unit square whose four sides are two named boundaries:

    >>> import gmsh
    >>> def square():
    ...     occ = gmsh.model.occ
    ...     occ.addRectangle(0, 0, 0, 1, 1)
    ...     occ.synchronize()
    ...     gmsh.model.addPhysicalGroup(1, [1, 3], name="bottom_top")
    ...     gmsh.model.addPhysicalGroup(1, [2, 4], name="sides")
    ...     gmsh.model.addPhysicalGroup(2, [1], name="fluid")
    ...     gmsh.option.setNumber("Mesh.MeshSizeMax", 0.25)
    >>> gm = mesh_from_gmsh(square)
    >>> sorted(gm.mesh.boundaries), gm.mesh.boundaries["sides"].size
    (['bottom_top', 'sides'], 16)
    """
    if not callable(source):
        path = Path(source)
        if path.suffix not in (".geo", ".msh"):
            raise ControlArgument(f"source must be a .geo or .msh file or a callable, got {source!r}")
        if not path.is_file():
            raise ControlArgument(f"source: no such file {str(path)!r}")
        if path.suffix == ".geo" and not trusted:
            check_geo_script(path)
    import gmsh

    own = not gmsh.isInitialized()
    if own:
        _initialize_isolated(gmsh)
    try:
        gmsh.option.setNumber("General.Terminal", 0)
        if callable(source):
            gmsh.model.add("descriptorlqr")
            source()
            gmsh.model.geo.synchronize()
            gmsh.model.occ.synchronize()
            _mesh_if_needed(gmsh)
        else:
            try:
                gmsh.open(str(path))
                _mesh_if_needed(gmsh)
            except Exception as exc:
                raise ControlArgument(f"source {str(path)!r}: gmsh cannot read or mesh it: {exc}") from None
        out = _read_current_model(gmsh)
        gmsh.model.remove()
    finally:
        if own:
            gmsh.finalize()
    return out


def _initialize_isolated(gmsh) -> None:
    """Initialise gmsh without the user's configuration files and away from their FLTK preferences."""
    home = os.environ.get("HOME")
    with tempfile.TemporaryDirectory(prefix="descriptorlqr-gmsh-") as private:
        os.environ["HOME"] = private
        try:
            gmsh.initialize(readConfigFiles=False, interruptible=False)
        finally:
            if home is None:
                del os.environ["HOME"]
            else:
                os.environ["HOME"] = home


def _mesh_if_needed(gmsh) -> None:
    if not _has_triangles(gmsh):
        gmsh.model.mesh.generate(2)


def _has_triangles(gmsh) -> bool:
    types, _, _ = gmsh.model.mesh.getElements(2)
    return any(int(t) in _TRIANGLES for t in types)


def _read_current_model(gmsh) -> GmshMesh:
    tags, coords, _ = gmsh.model.mesh.getNodes()
    types, _, nodes = gmsh.model.mesh.getElements(2)
    other = sorted({int(t) for t in types} - set(_TRIANGLES))
    if other:
        raise ControlArgument(f"source: the mesh has 2D elements of gmsh type(s) {other}; only triangles are supported")
    tri = [np.asarray(n, dtype=np.int64).reshape(-1, 3 if int(t) == 2 else 6)[:, :3]
           for t, n in zip(types, nodes, strict=True)]
    if not tri:
        raise ControlArgument("source: the mesh has no triangles (is there a plane surface?)")
    tri = np.vstack(tri)
    lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    lookup[tags.astype(np.int64)] = np.arange(tags.size)
    used = np.unique(tri)
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    index[used] = np.arange(used.size)
    p = coords.reshape(-1, 3)[lookup[used], :2].T
    mesh = MeshTri(np.ascontiguousarray(p), np.ascontiguousarray(index[tri].T))

    boundaries, points = {}, {}
    for dim, group in gmsh.model.getPhysicalGroups():
        name = gmsh.model.getPhysicalName(dim, group) or f"group{group}"
        entities = gmsh.model.getEntitiesForPhysicalGroup(dim, group)
        if dim == 1:
            boundaries[name] = _group_facets(gmsh, mesh, entities, index)
        elif dim == 0:
            node_tags = np.concatenate([gmsh.model.mesh.getNodes(0, int(e))[0] for e in entities]).astype(np.int64)
            points[name] = coords.reshape(-1, 3)[lookup[node_tags], :2]
    if not boundaries:
        raise ControlArgument("source: the geometry has no named 1D physical group (inflow, walls, ...)")
    return GmshMesh(mesh.with_boundaries(boundaries), points)


def _group_facets(gmsh, mesh: MeshTri, entities, index: np.ndarray) -> np.ndarray:
    """Facet indices of ``mesh`` along the line elements of the given curves."""
    pairs = []
    for entity in entities:
        types, _, nodes = gmsh.model.mesh.getElements(1, int(entity))
        for t, n in zip(types, nodes, strict=True):
            if int(t) in _LINES:
                pairs.append(np.asarray(n, dtype=np.int64).reshape(-1, 2 if int(t) == 1 else 3)[:, :2])
    if not pairs:
        return np.zeros(0, dtype=np.int64)
    pairs = np.sort(index[np.vstack(pairs)], axis=1)
    n = mesh.p.shape[1]
    keys = np.sort(mesh.facets, axis=0)
    facet_keys = keys[0].astype(np.int64) * n + keys[1]
    order = np.argsort(facet_keys)
    wanted = pairs[:, 0] * n + pairs[:, 1]
    pos = np.searchsorted(facet_keys, wanted, sorter=order)
    pos = np.minimum(pos, order.size - 1)
    found = facet_keys[order[pos]] == wanted
    if not found.all():
        raise ControlArgument(f"source: {int((~found).sum())} line elements of a physical group are not edges "
                              "of the triangles (a curve not embedded in the surface?)")
    return np.sort(order[pos])
