"""A gmsh mesh with physical groups, handed to scikit-fem in memory: triangles in 2D, tetrahedra in 3D.

The source is a ``.geo`` file (meshed here), a ``.msh`` file (read as it is) or a Python function
that builds the geometry with the gmsh API into the current gmsh model (meshed here unless the
function did).  A model with volumes is a 3D mesh (:class:`skfem.MeshTet`), else a 2D one
(:class:`skfem.MeshTri`).  Physical groups of one dimension less than the mesh (curves in 2D,
surfaces in 3D) become its named boundaries (``mesh.boundaries``), physical groups of dimension 0
named point sets (``probes`` for example).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from skfem import MeshTet, MeshTri

from ..errors import ControlArgument
from .geo_script import check_geo_script

__all__ = ["GmshMesh", "mesh_from_gmsh"]

#: gmsh element types: 3-node and 6-node triangles, 2-node and 3-node lines, 4-node and 10-node tetrahedra.
_TRIANGLES, _LINES, _TETRAHEDRA = (2, 9), (1, 8), (4, 11)
#: Per mesh dimension: the cell types, their corners, the facet types and their corners, the mesh class.
_KINDS = {2: (_TRIANGLES, 3, _LINES, 2, MeshTri), 3: (_TETRAHEDRA, 4, _TRIANGLES, 3, MeshTet)}


@dataclass
class GmshMesh:
    """A triangle or tetrahedron mesh with the physical groups of its gmsh source.

    Parameters
    ----------
    mesh : skfem.MeshTri or skfem.MeshTet
        Vertices and cells; ``mesh.boundaries`` maps each physical group of the facets' dimension
        (curves in 2D, surfaces in 3D) to its facets.
    points : dict
        Name of each 0D physical group → ``(k, d)`` array of its point coordinates.

    Examples
    --------
    >>> from skfem import MeshTet, MeshTri
    >>> GmshMesh(MeshTri(), {"probes": np.zeros((1, 2))}).points["probes"].shape
    (1, 2)
    """

    mesh: MeshTri | MeshTet
    points: dict = field(default_factory=dict)


def mesh_from_gmsh(source: str | Path | Callable[[], None], *, trusted: bool = False) -> GmshMesh:
    """Mesh a gmsh geometry and return it with its physical groups.

    Parameters
    ----------
    source : str, path or callable
        A ``.geo`` file (meshed here: in 3D if it has volumes, else in 2D), a ``.msh`` file (its
        mesh is used as stored), or a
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
        The mesh (triangles, or tetrahedra where the model has volumes), with one named boundary
        per physical group of the facets' dimension (1 in 2D, 2 in 3D) and one point set per 0D one.

    Raises
    ------
    ControlArgument
        If ``source`` is neither a ``.geo``/``.msh`` file nor a callable, the file does not
        exist, is a ``.geo`` file that would act outside its geometry (unless ``trusted``), cannot
        be read or meshed by gmsh (its message, with the file's name: a syntax error, a truncated
        ``.msh``), the mesh has no triangles (tetrahedra) or has cells of another type, or there is
        no named physical group of the facets' dimension.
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

    A box: a volume, so tetrahedra, and surfaces as its boundaries:

    >>> def box():
    ...     gmsh.model.occ.addBox(0, 0, 0, 2, 1, 1)
    ...     gmsh.model.occ.synchronize()
    ...     gmsh.model.addPhysicalGroup(2, [1], name="inflow")
    ...     gmsh.model.addPhysicalGroup(2, [2, 3, 4, 5, 6], name="rest")
    ...     gmsh.model.addPhysicalGroup(3, [1], name="fluid")
    ...     gmsh.option.setNumber("Mesh.MeshSizeMax", 0.5)
    >>> gm = mesh_from_gmsh(box)
    >>> gm.mesh.dim(), gm.mesh.t.shape[0], sorted(gm.mesh.boundaries)   # tetrahedra: 4 corners
    (3, 4, ['inflow', 'rest'])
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
    dim = 3 if gmsh.model.getEntities(3) else 2
    if not _has_elements(gmsh, dim):
        gmsh.model.mesh.generate(dim)


def _has_elements(gmsh, dim: int) -> bool:
    types, _, _ = gmsh.model.mesh.getElements(dim)
    return any(int(t) in _KINDS[dim][0] for t in types)


def _read_current_model(gmsh) -> GmshMesh:
    dim = 3 if _has_elements(gmsh, 3) else 2
    cell_types, corners, facet_types, facet_corners, kind = _KINDS[dim]
    shape = "tetrahedra" if dim == 3 else "triangles"
    tags, coords, _ = gmsh.model.mesh.getNodes()
    types, _, nodes = gmsh.model.mesh.getElements(dim)
    other = sorted({int(t) for t in types} - set(cell_types))
    if other:
        raise ControlArgument(f"source: the mesh has {dim}D elements of gmsh type(s) {other}; only {shape} are "
                              "supported")
    cells = [np.asarray(n, dtype=np.int64).reshape(-1, _nodes_of(int(t)))[:, :corners]
             for t, n in zip(types, nodes, strict=True)]
    if not cells:
        raise ControlArgument(f"source: the mesh has no {shape} (is there a plane surface?)" if dim == 2 else
                              f"source: the mesh has no {shape}")
    cells = np.vstack(cells)
    lookup = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    lookup[tags.astype(np.int64)] = np.arange(tags.size)
    used = np.unique(cells)
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    index[used] = np.arange(used.size)
    p = coords.reshape(-1, 3)[lookup[used], :dim].T
    mesh = kind(np.ascontiguousarray(p), np.ascontiguousarray(index[cells].T))

    boundaries, points = {}, {}
    for group_dim, group in gmsh.model.getPhysicalGroups():
        name = gmsh.model.getPhysicalName(group_dim, group) or f"group{group}"
        entities = gmsh.model.getEntitiesForPhysicalGroup(group_dim, group)
        if group_dim == dim - 1:
            boundaries[name] = _group_facets(gmsh, mesh, entities, index, facet_types, facet_corners)
        elif group_dim == 0:
            node_tags = np.concatenate([gmsh.model.mesh.getNodes(0, int(e))[0] for e in entities]).astype(np.int64)
            points[name] = coords.reshape(-1, 3)[lookup[node_tags], :dim]
    if not boundaries:
        raise ControlArgument(f"source: the geometry has no named {dim - 1}D physical group (inflow, walls, ...)")
    return GmshMesh(mesh.with_boundaries(boundaries), points)


def _nodes_of(gmsh_type: int) -> int:
    """Nodes per element of a gmsh element type of :data:`_KINDS`."""
    return {1: 2, 8: 3, 2: 3, 9: 6, 4: 4, 11: 10}[gmsh_type]


def _group_facets(gmsh, mesh, entities, index: np.ndarray, facet_types, corners: int) -> np.ndarray:
    """Facet indices of ``mesh`` along the boundary elements (lines in 2D, triangles in 3D) of the given entities."""
    found_elements = []
    for entity in entities:
        types, _, nodes = gmsh.model.mesh.getElements(mesh.dim() - 1, int(entity))
        for t, n in zip(types, nodes, strict=True):
            if int(t) in facet_types:
                found_elements.append(np.asarray(n, dtype=np.int64).reshape(-1, _nodes_of(int(t)))[:, :corners])
    if not found_elements:
        return np.zeros(0, dtype=np.int64)
    wanted = np.sort(index[np.vstack(found_elements)], axis=1)
    table = np.sort(mesh.facets, axis=0).T.astype(np.int64)
    _, inverse = np.unique(np.vstack([table, wanted]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    facet_of = np.full(inverse.max() + 1, -1, dtype=np.int64)
    facet_of[inverse[: table.shape[0]]] = np.arange(table.shape[0])
    pos = facet_of[inverse[table.shape[0]:]]
    if (pos < 0).any():
        what = "edges of the triangles (a curve not embedded in the surface?)" if mesh.dim() == 2 else \
            "faces of the tetrahedra (a surface not part of the volume's boundary?)"
        raise ControlArgument(f"source: {int((pos < 0).sum())} boundary elements of a physical group are not {what}")
    return np.sort(pos)
