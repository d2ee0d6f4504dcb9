"""Flow fields for ParaView: VTU files and XDMF time series through meshio.

The Taylor–Hood fields are written on their own P2 mesh: each triangle becomes a VTK quadratic
triangle (``triangle6``: its three vertices, then the midpoints of the edges 01, 12, 20), whose
six nodes are exactly the velocity degrees of freedom, so the velocity is written without
interpolation and ParaView draws it quadratically; every cell is counter-clockwise.  The P1
pressure is given at the vertices and, linear along each edge, at the midpoints as the mean of
the edge's ends.  Velocities are 3-vectors with a zero third component (what ParaView's Glyph and
Stream Tracer filters expect).

- :func:`write_fields` — one ``.vtu`` with any velocity and pressure fields (the steady state,
  eigenvectors as real and imaginary parts, the Figure-13 snapshots of several runs);
- :func:`write_time_series` — a ``.xdmf`` (with its ``.h5``) of a simulation's snapshots, which
  ParaView opens as one time-dependent data set;
- :func:`write_model` — the steady state and the unstable eigenvectors of a model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import ControlArgument, ControlDimension
from ..validation import checked_arguments

__all__ = ["p2_mesh", "point_fields", "write_fields", "write_time_series", "write_model"]


def p2_mesh(model) -> tuple[np.ndarray, np.ndarray]:
    """Points (vertices, then edge midpoints; ``(n, 3)``) and ``triangle6`` cells of the model's mesh.

    Parameters
    ----------
    model : FlowModel
        The flow whose Taylor–Hood mesh is written.

    Returns
    -------
    points : ndarray, shape (n, 3)
        The P2 nodes, ``z = 0``; one per pair of velocity DOFs.
    cells : ndarray of int, shape (n_triangles, 6)
        Counter-clockwise quadratic triangles in VTK's node order.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> points, cells = p2_mesh(model)
    >>> bool(2 * points.shape[0] == model.fe.velocity.N), cells.shape[1]  # a point per pair of velocity DOFs
    (True, 6)
    """
    mesh = model.fe.velocity.mesh
    midpoints = mesh.p[:, mesh.facets].mean(axis=1)
    points = np.zeros((mesh.p.shape[1] + mesh.facets.shape[1], 3))
    points[:, :2] = np.hstack([mesh.p, midpoints]).T
    # skfem's t2f rows are the edges (0,1), (1,2), (0,2): VTK's order for the midpoints of triangle6
    cells = np.vstack([mesh.t, mesh.p.shape[1] + mesh.t2f]).T.astype(np.int64)
    # counter-clockwise everywhere (consistent normals in ParaView): a clockwise cell, read backwards
    e1, e2 = (points[cells[:, k], :2] - points[cells[:, 0], :2] for k in (1, 2))
    clockwise = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0
    cells[clockwise] = cells[clockwise][:, [0, 2, 1, 5, 4, 3]]
    return points, cells


def _velocity_points(model, v: np.ndarray) -> np.ndarray:
    """A velocity on all DOFs (or a perturbation on the free ones) at the P2 mesh points, ``(n, 3)``."""
    vb = model.fe.velocity
    v = np.asarray(v)
    if v.shape == (model.free.size,):
        v = model.full_velocity(v) if not np.iscomplexobj(v) else \
            model.full_velocity(v.real) + 1j * model.full_velocity(v.imag)
    if v.shape != (vb.N,):
        raise ControlDimension(f"a velocity field has {vb.N} entries (all DOFs) or {model.free.size} (free DOFs), "
                               f"got shape {v.shape}")
    out = np.zeros((vb.nodal_dofs.shape[1] + vb.facet_dofs.shape[1], 3), dtype=v.dtype)
    for c in range(2):
        out[:, c] = np.concatenate([v[vb.nodal_dofs[c]], v[vb.facet_dofs[c]]])
    return out


def _pressure_points(model, p: np.ndarray) -> np.ndarray:
    pb, mesh = model.fe.pressure, model.fe.velocity.mesh
    p = np.asarray(p)
    if p.shape != (pb.N,):
        raise ControlDimension(f"a pressure field has {pb.N} entries, got shape {p.shape}")
    at_vertices = p[pb.nodal_dofs[0]]
    return np.concatenate([at_vertices, at_vertices[mesh.facets].mean(axis=0)])


def point_fields(model, velocities: dict | None = None, pressures: dict | None = None) -> dict[str, np.ndarray]:
    """Point data for meshio: each velocity as a 3-vector and its magnitude, each pressure as a scalar.

    A complex field (an eigenvector) gives ``name_real`` and ``name_imag``.

    Parameters
    ----------
    model : FlowModel
        The flow whose mesh the fields live on.
    velocities : dict, optional
        Name → velocity on all velocity DOFs, or a perturbation on the free DOFs.
    pressures : dict, optional
        Name → P1 pressure on all pressure DOFs.

    Returns
    -------
    dict
        Name → values at the points of :func:`p2_mesh` (``(n, 3)`` velocities, ``(n,)`` scalars).

    Raises
    ------
    ControlDimension
        If a field has the wrong length.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> sorted(point_fields(model, {"w": model.w_full}, {"p": model.steady.chi}))
    ['p', 'w', 'w_magnitude']
    """
    data = {}
    for name, v in (velocities or {}).items():
        at = _velocity_points(model, v)
        parts = {f"{name}_real": at.real, f"{name}_imag": at.imag} if np.iscomplexobj(at) else {name: at}
        for part, values in parts.items():
            data[part] = values
            data[f"{part}_magnitude"] = np.hypot(values[:, 0], values[:, 1])
    for name, p in (pressures or {}).items():
        data[name] = _pressure_points(model, p)
    return data


@checked_arguments
def write_fields(path: str | Path, model, velocities: dict | None = None, pressures: dict | None = None) -> Path:
    """Write velocity and pressure fields of ``model`` to one ``.vtu`` file for ParaView.

    Parameters
    ----------
    path : str or Path
        The file (``.vtu``; folders are created).
    model : FlowModel
        The model whose mesh the fields live on.
    velocities : dict, optional
        Name → velocity on all velocity DOFs (``model.w_full``) or a perturbation on the free
        DOFs (``sys`` states, e.g. an eigenvector; complex ones are written as real and
        imaginary parts).
    pressures : dict, optional
        Name → P1 pressure on all pressure DOFs (``model.steady.chi``).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ControlArgument
        If ``path`` is not a ``.vtu`` file.
    ControlDimension
        If a field has the wrong length.

    Examples
    --------
    >>> import tempfile, meshio, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> path = write_fields(tempfile.mkdtemp() + "/steady.vtu", model, {"w": model.w_full})
    >>> sorted(meshio.read(path).point_data)
    ['w', 'w_magnitude']
    """
    import meshio

    path = Path(path)
    if path.suffix != ".vtu":
        raise ControlArgument(f"path must name a .vtu file, got {str(path)!r}")
    points, cells = p2_mesh(model)
    data = point_fields(model, velocities, pressures)
    path.parent.mkdir(parents=True, exist_ok=True)
    meshio.write(path, meshio.Mesh(points, [("triangle6", cells)], point_data=data))
    return path


def _series_writer(path: Path):
    """meshio's XDMF time-series writer with its ``.h5`` beside the ``.xdmf`` file.

    meshio 5.3 creates the ``.h5`` in the working directory (``Path(filename).stem``) while the
    ``.xdmf`` refers to it relative to its own folder; this writer opens it where it is looked for.
    """
    import h5py
    import meshio

    class Writer(meshio.xdmf.TimeSeriesWriter):
        def __enter__(self):
            self.h5_filename = str(path.with_suffix(".h5"))
            self.h5_file = h5py.File(self.h5_filename, "w")
            return self

    return Writer(path)


@checked_arguments
def write_time_series(path: str | Path, model, result, *, name: str = "velocity") -> Path:
    """Write a simulation's snapshots to an XDMF time series (``.xdmf`` + ``.h5``) for ParaView.

    Parameters
    ----------
    path : str or Path
        The ``.xdmf`` file; the heavy data go to the ``.h5`` file beside it.
    model : FlowModel
        The simulated model.
    result : SimulationResult
        A run of :func:`~descriptorlqr.flows.simulate.simulate` with ``snapshot_times``; each
        snapshot is the velocity ``v`` on all DOFs.  The perturbation ``v − w`` is written too.
    name : str
        Name of the velocity field.

    Returns
    -------
    Path
        The ``.xdmf`` file.

    Raises
    ------
    ControlArgument
        If ``path`` is not an ``.xdmf`` file or the result has no snapshots.

    Examples
    --------
    >>> import tempfile, meshio, descriptorlqr as dl
    >>> from descriptorlqr.flows.simulate import simulate
    >>> model = dl.von_karman(level=0, Re=60)
    >>> run = simulate(model, T=0.04, dt=0.01, snapshot_times=[0.02, 0.04])
    >>> path = write_time_series(tempfile.mkdtemp() + "/run.xdmf", model, run)
    >>> with meshio.xdmf.TimeSeriesReader(path) as series:
    ...     points, cells = series.read_points_cells()
    ...     [series.read_data(k)[0] for k in range(series.num_steps)]
    [0.02, 0.04]
    """
    path = Path(path)
    if path.suffix != ".xdmf":
        raise ControlArgument(f"path must name an .xdmf file, got {str(path)!r}")
    if not result.snapshots:
        raise ControlArgument("the simulation stored no snapshots: run it with snapshot_times")
    points, cells = p2_mesh(model)
    path.parent.mkdir(parents=True, exist_ok=True)
    with _series_writer(path) as writer:
        writer.write_points_cells(points, [("triangle6", cells)])
        for t in sorted(result.snapshots):
            v = result.snapshots[t]
            writer.write_data(t, point_data=point_fields(model, {name: v, "perturbation": v - model.w_full}))
    return path


@checked_arguments
def write_model(folder: str | Path, model, *, unstable: int = 2) -> list[Path]:
    """The steady state (velocity, pressure) and the rightmost eigenvectors of ``model``, as ``.vtu`` files.

    Parameters
    ----------
    folder : str or Path
        Where ``steady.vtu`` and ``eigenvectors.vtu`` go.
    model : FlowModel
        The model.
    unstable : int
        Eigenvectors of this many rightmost finite eigenvalues (near the shedding pair).

    Returns
    -------
    list of Path
        The files written.

    Raises
    ------
    ControlArgument
        If ``unstable`` is not a positive integer.

    Examples
    --------
    >>> import tempfile, descriptorlqr as dl
    >>> [p.name for p in write_model(tempfile.mkdtemp(), dl.von_karman(level=0, Re=60))]
    ['steady.vtu', 'eigenvectors.vtu']
    """
    if isinstance(unstable, bool) or not isinstance(unstable, int | np.integer) or unstable < 1:
        raise ControlArgument(f"unstable must be a positive integer, got {unstable!r}")
    folder = Path(folder)
    steady = write_fields(folder / "steady.vtu", model, {"w": model.w_full}, {"pressure": model.steady.chi})
    lam, V = model.sys.eigs(k=max(unstable, 2), sigma=model.eig_shift, vectors=True)
    order = np.argsort(-lam.real)[:unstable]
    modes = {f"mode{i}_{lam[j].real:+.4f}{lam[j].imag:+.4f}j": V[:, j] for i, j in enumerate(order)}
    return [steady, write_fields(folder / "eigenvectors.vtu", model, modes)]
