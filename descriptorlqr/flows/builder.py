"""Any 2D gmsh geometry with named boundaries → the linearised flow model.

A :class:`FlowSetup` says what the physical groups of a gmsh geometry mean: which boundaries
carry the inflow (and its profile), which are no-slip walls, which carry the boundary controls
(and their profiles), which are do-nothing outflow, where the probes are.  :func:`build_flow_model`
meshes the geometry (:mod:`descriptorlqr.flows.mesh`), computes the steady state by Newton's
method with Reynolds-number continuation, linearises, builds ``B`` by the stationary lifting of
the control profiles, ``C`` at the probes and the feedthrough ``D`` (the state relation is
explained in :mod:`descriptorlqr.flows.model`).  :func:`~descriptorlqr.flows.von_karman.von_karman`
and :func:`~descriptorlqr.flows.cylinder.cylinder` are two users of it; a user's own geometry needs
only a ``.geo`` file (or a gmsh-API function) and a setup.

Units: lengths are those of the mesh, ``Re = U L / ν`` with the setup's reference length ``L``
and reference velocity ``U``.  Either the profiles are fixed and ``ν = U L / Re`` (``viscosity``
unset: the paper's scaling), or ``ν`` is fixed and the profiles are scaled by ``Re ν / (U L)``
(the DFG benchmark's physical units).
"""

from __future__ import annotations

import logging
import numbers
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import ControlArgument
from ..progress import Progress
from ..system import DescriptorSystem
from .mesh import GmshMesh, mesh_from_gmsh
from .model import FlowModel
from .steady import continuation_path, solve_steady
from .taylor_hood import TaylorHood

__all__ = ["FlowSetup", "Parabolic", "build_flow_model"]

log = logging.getLogger(__name__)

#: A boundary profile: a function of points ``x`` (shape ``(d, n)``, ``d`` the mesh's dimension)
#: returning velocities ``(d, n)``, or (in 2D) a :class:`Parabolic` profile, which the builder
#: evaluates from the boundary's own shape.
Profile = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class Parabolic:
    """Parabolic profile ``peak · 4 s (1 − s)`` pointing into the fluid, along a boundary group (2D).

    ``s ∈ [0, 1]`` is the arc length along the group's curve (one connected chain of boundary
    facets) divided by its length, and the direction is the unit normal into the fluid: a
    parabolic inflow on a straight inlet, a blowing jet on an arc of an obstacle.

    Parameters
    ----------
    peak : float
        The velocity at the middle of the boundary.

    Examples
    --------
    >>> Parabolic(1.5)
    Parabolic(peak=1.5)
    """

    peak: float = 1.0

    def values(self, s: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """Velocities ``(2, n)`` at arc parameters ``s`` with inward unit normals ``normal`` ``(2, n)``.

        Parameters
        ----------
        s : ndarray, (n,)
            Arc parameters in ``[0, 1]``.
        normal : ndarray, (2, n)
            Unit normals into the fluid.

        Returns
        -------
        ndarray, (2, n)
            ``peak · 4 s (1 − s) · normal``.

        Examples
        --------
        >>> Parabolic(2.0).values(np.array([0.0, 0.5, 1.0]), np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]))
        array([[0., 2., 0.],
               [0., 0., 0.]])
        """
        return self.peak * 4.0 * s * (1.0 - s) * normal


@dataclass(frozen=True)
class FlowSetup:
    """What the physical groups of a gmsh geometry mean, and the scales of the flow.

    Parameters
    ----------
    source : str, path or callable
        The geometry: a ``.geo`` or ``.msh`` file, or a function that draws it with the gmsh API
        (:func:`~descriptorlqr.flows.mesh.mesh_from_gmsh`).
    trusted_source : bool
        Whether a ``.geo`` source may act outside its geometry (run commands, write files); by
        default such a file is refused before gmsh reads it.
    inflow : mapping
        Boundary group → inflow :data:`Profile` (a function of the points or :class:`Parabolic`).
    walls : sequence of str
        No-slip boundary groups (channel walls and obstacles).
    controls : mapping
        Boundary group → control profile, in the order of the inputs ``u``; the Dirichlet data
        of the group is ``u_i`` times the profile.  A group may also be part of a wall.
    outflow : sequence of str
        Do-nothing boundary groups.  Every boundary facet must belong to an inflow, wall, control
        or outflow group.
    probes : str or array_like
        A 0D physical group or an ``(n, d)`` array of mesh vertices where the output measures the
        velocity component ``probe_component``.
    probe_component : {0, 1, 2}
        Measured velocity component (1: vertical in 2D; 2 only in 3D).
    obstacle : sequence of str
        Boundary groups of the body whose force :meth:`FlowModel.forces` reports.
    reference_length, reference_velocity : float
        ``L`` and ``U`` of ``Re = U L / ν`` (``U`` is that of the profiles as given).
    viscosity : float, optional
        A fixed ``ν``: the profiles are then scaled by ``Re ν / (U L)``; unset, ``ν = U L / Re``.
    pressure_points : tuple, optional
        Two points ``(a, b)`` (mesh vertices) for :meth:`FlowModel.pressure_difference`.
    time_scale : float
        The flow's time unit for the default time steps of
        :func:`~descriptorlqr.flows.simulate.simulate` (1 for the vortex street; smaller for a
        faster shedding).
    perturbation : tuple
        ``((x, y), radius)`` of the default initial perturbation (a bump of vertical velocity in
        the wake, :func:`~descriptorlqr.flows.simulate.initial_perturbation`).
    search_shifts : tuple of complex
        Where the large-scale eigenvalue searches look for unstable eigenvalues
        (``DescriptorSystem.search_shifts``); the second is the shift-and-invert centre of the
        eigenvalue plots when there are more than one.
    name : str
        Name in summaries and reports.
    published_sizes : mapping
        Level → ``(n_v, n_p)`` of a reference publication, shown by :meth:`FlowModel.sizes`.

    Examples
    --------
    The paper's channel, drawn by :func:`~descriptorlqr.flows.geometry.channel_source`:

    >>> from descriptorlqr.flows.geometry import channel_source, geometry_for_level
    >>> setup = FlowSetup(channel_source(geometry_for_level(0)), inflow={"inflow": Parabolic(1.0)},
    ...                   walls=("walls", "obstacle"), controls={"feed1": Parabolic(), "feed2": Parabolic()},
    ...                   outflow=("outflow",), probes="probes", obstacle=("obstacle",))
    >>> setup.controls["feed1"]
    Parabolic(peak=1.0)
    """

    source: str | Path | Callable[[], None]
    inflow: Mapping[str, Profile | Parabolic]
    walls: Sequence[str]
    controls: Mapping[str, Profile | Parabolic]
    outflow: Sequence[str] = ()
    probes: str | np.ndarray = "probes"
    probe_component: int = 1
    obstacle: Sequence[str] = ()
    reference_length: float = 1.0
    reference_velocity: float = 1.0
    viscosity: float | None = None
    pressure_points: tuple | None = None
    time_scale: float = 1.0
    perturbation: tuple = ((1.5, 0.5), 0.1)
    search_shifts: tuple = (0.5, 0.5 + 3j, 0.5 + 6j)
    name: str = "flow"
    published_sizes: Mapping = field(default_factory=dict)
    trusted_source: bool = False

    def __post_init__(self) -> None:
        for name in ("reference_length", "reference_velocity", "time_scale"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ControlArgument(f"{name} must be positive and finite, got {value!r}")
        if self.viscosity is not None and not (np.isfinite(self.viscosity) and self.viscosity > 0):
            raise ControlArgument(f"viscosity must be positive and finite or None, got {self.viscosity!r}")
        if self.probe_component not in (0, 1, 2):
            raise ControlArgument(f"probe_component must be 0, 1 or 2, got {self.probe_component!r}")
        if not self.controls:
            raise ControlArgument("controls must name at least one boundary group")
        for role in ("inflow", "controls"):
            for group, profile in getattr(self, role).items():
                if not (callable(profile) or isinstance(profile, Parabolic)):
                    raise ControlArgument(f"{role}[{group!r}] must be a function of the points or a Parabolic "
                                          f"profile, got {type(profile).__name__}")

    def scales(self, Re: float) -> tuple[float, float]:
        """Viscosity and profile scale at a Reynolds number.

        Parameters
        ----------
        Re : float
            Reynolds number ``U L / ν``.

        Returns
        -------
        tuple of float
            ``(ν, s)``: the profiles are multiplied by ``s``.

        Examples
        --------
        >>> FlowSetup("x.geo", {}, (), {"c": Parabolic()}, reference_length=0.1, viscosity=1e-3).scales(50)
        (0.001, 0.5)
        """
        U, L = self.reference_velocity, self.reference_length
        if self.viscosity is None:
            return U * L / Re, 1.0
        return self.viscosity, Re * self.viscosity / (U * L)


def build_flow_model(setup: FlowSetup, Re: float, *, level: int | None = None, backend: str = "auto",
                     memory_budget: int | None = None, steady_tol: float = 1e-10,
                     progress: bool | None = False) -> FlowModel:
    """Mesh a geometry, solve for its steady flow and build the linearised descriptor system.

    Parameters
    ----------
    setup : FlowSetup
        The geometry and the meaning of its physical groups.
    Re : float
        Reynolds number ``U L / ν`` of the setup's scales.
    level : int, optional
        Refinement level, kept in the model for summaries.
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver for the steady solve and the saddle-point layer.
    memory_budget : int, optional
        Factor-cache budget in bytes for the system's saddle-point solver.
    steady_tol : float
        Tolerance of the steady Newton solve.
    progress : bool, optional
        Progress bar over the phases (mesh, assembly, steady Newton, linearisation); the phases go
        to ``logging`` (INFO) either way.

    Returns
    -------
    FlowModel
        ``sys`` with ``M, A = −(ν S + K + R), G, B, C, D`` on the free velocity DOFs, and the data
        of the closed-loop simulation.

    Raises
    ------
    ControlArgument
        If a group of the setup is not a physical group of the geometry, a boundary facet belongs to
        no group of the setup, or a control group is empty.
    ValueError
        If ``Re`` is not positive and finite, or a probe is not a mesh vertex or lies on a
        Dirichlet boundary.
    ConvergenceError
        If the steady Newton solve does not reach ``steady_tol``.
    SolverError
        If a sparse factorisation fails.

    Examples
    --------
    >>> from descriptorlqr.flows.geometry import channel_source, geometry_for_level
    >>> setup = FlowSetup(channel_source(geometry_for_level(0)), inflow={"inflow": Parabolic(1.0)},
    ...                   walls=("walls", "obstacle"), controls={"feed1": Parabolic(), "feed2": Parabolic()},
    ...                   outflow=("outflow",), probes="probes", obstacle=("obstacle",), name="channel")
    >>> build_flow_model(setup, 100.0).summary()
    'channel, Re=100: n_v=1066, n_p=173, n_r=2, n_a=7'
    """
    if isinstance(Re, bool) or not isinstance(Re, numbers.Real):
        raise ControlArgument(f"Re must be a number, got {Re!r}")
    if not (np.isfinite(Re) and Re > 0):
        raise ValueError(f"Re must be positive and finite, got {Re!r}")
    name = f"{setup.name} level {level}" if level is not None else setup.name
    with Progress(f"{name}, Re {Re:g}", 4, logger=log, show=progress, unit="phase") as report:
        timings = {}
        t0 = time.perf_counter()
        report.phase("mesh")
        gm = mesh_from_gmsh(setup.source, trusted=setup.trusted_source)
        _check_groups(setup, gm)
        timings["mesh"] = time.perf_counter() - t0
        report.update(1)
        report.phase(f"assembly, {gm.mesh.t.shape[1]} {'tetrahedra' if gm.mesh.dim() == 3 else 'triangles'}")
        t0 = time.perf_counter()
        fe = TaylorHood.assemble(gm.mesh)
        timings["assembly"] = time.perf_counter() - t0
        vb = fe.velocity
        dirichlet_groups = [*setup.inflow, *setup.walls, *setup.controls]
        dirichlet = np.unique(vb.get_dofs(dirichlet_groups).all()).astype(np.int64)
        free = np.setdiff1d(np.arange(vb.N), dirichlet)
        inflow_values = np.zeros(vb.N)
        for group, profile in setup.inflow.items():
            _set_profile(fe, group, profile, inflow_values)
        no_slip = np.unique(vb.get_dofs([*setup.walls, *setup.controls]).all())
        inflow_values[no_slip] = 0.0
        feed = np.zeros((vb.N, len(setup.controls)))
        for i, (group, profile) in enumerate(setup.controls.items()):
            _set_profile(fe, group, profile, feed[:, i])
        report.update(2)

        def on_newton_step(re, it, res):
            report.phase(f"steady state, Re {re:g}, Newton {it}: {res:.1e}")
            report.update(2 + path.index(re) / len(path))

        path = continuation_path(Re)
        t0 = time.perf_counter()
        steady = solve_steady(fe, dirichlet, inflow_values, Re, tol=steady_tol, backend=backend, path=path,
                              on_step=on_newton_step, scales=setup.scales)
        timings["steady"] = time.perf_counter() - t0
        report.update(3)
        report.phase("linearisation, B and C")
        t0 = time.perf_counter()
        viscosity, scale = setup.scales(Re)
        K, R = fe.convection_matrices(steady.w)
        A_all = sp.csr_matrix(-(viscosity * fe.S + K + R))
        A = A_all[free][:, free]
        probes = gm.points[setup.probes] if isinstance(setup.probes, str) else np.asarray(setup.probes, dtype=float)
        C = _probe_matrix(fe, free, probes, setup.probe_component)
        sys = DescriptorSystem(fe.M[free][:, free], A, fe.D[free], np.zeros((free.size, feed.shape[1])), C,
                               backend=backend, memory_budget=memory_budget, check_rank=False,
                               search_shifts=tuple(setup.search_shifts))
        # stationary lifting: A V + A_fb q + G p = 0, Gᵀ V + G_bᵀ q = 0
        lifting = _stationary_solve(sys, -(A_all[free] @ feed), -(fe.D.T @ feed), backend)
        V_div = sys.project_velocity(lifting)
        sys.B = -sys.project_dual(A @ V_div)
        feedthrough = C @ (lifting - V_div)
        sys.D = feedthrough
        timings["linearisation"] = time.perf_counter() - t0
        report.update(4)
        model = FlowModel(sys=sys, name=setup.name, level=level, Re=float(Re), viscosity=viscosity,
                          velocity_scale=scale * setup.reference_velocity, setup=setup, fe=fe, free=free,
                          dirichlet=dirichlet, steady=steady, feed=feed, lifting=lifting, feedthrough=feedthrough,
                          probes=probes, A_free_rows=A_all[free].tocsr(), timings=timings)
    report.line(model.summary())
    return model


def _check_groups(setup: FlowSetup, gm: GmshMesh) -> None:
    """Every group of the setup exists, and every boundary facet belongs to one of them."""
    have = gm.mesh.boundaries
    for role in ("inflow", "walls", "controls", "outflow", "obstacle"):
        for group in getattr(setup, role):
            if group not in have:
                raise ControlArgument(f"{role}: {group!r} is not a {gm.mesh.dim() - 1}D physical group of the "
                                      f"geometry; it has {sorted(have)}")
            if have[group].size == 0:
                raise ControlArgument(f"{role}: the physical group {group!r} has no mesh "
                                      f"{'face' if gm.mesh.dim() == 3 else 'edge'}")
    if isinstance(setup.probes, str) and setup.probes not in gm.points:
        raise ControlArgument(f"probes: {setup.probes!r} is not a 0D physical group of the geometry; it has "
                              f"{sorted(gm.points)}")
    roles = ("inflow", "walls", "controls", "outflow")
    named = np.concatenate([have[g] for role in roles for g in getattr(setup, role)])
    loose = np.setdiff1d(gm.mesh.boundary_facets(), named)
    if loose.size:
        mid = gm.mesh.p[:, gm.mesh.facets[:, loose[0]]].mean(axis=1)
        where = ", ".join(f"{c:.4g}" for c in mid)
        raise ControlArgument(f"{loose.size} boundary {'faces' if gm.mesh.dim() == 3 else 'edges'} belong to no "
                              f"inflow, wall, control or outflow group of the setup (the first at ({where})); name "
                              "them in the setup")
    if setup.probe_component >= gm.mesh.dim():
        raise ControlArgument(f"probe_component {setup.probe_component} is not a velocity component of a "
                              f"{gm.mesh.dim()}D flow")


def _set_profile(fe: TaylorHood, group: str, profile, out: np.ndarray) -> None:
    """Write ``profile`` on the velocity DOFs of ``group`` into ``out`` (all velocity DOFs)."""
    vb = fe.velocity
    dofs = vb.get_dofs(group)
    locs = vb.doflocs
    comps = fe.components
    nodes = np.unique(dofs.all())
    d = fe.dim
    if isinstance(profile, Parabolic):
        if d != 2:
            raise ControlArgument(f"the Parabolic profile of {group!r} is defined along a curve (2D); on the "
                                  "surfaces of a 3D flow give a function of the points")
        s, normal = _arc_parameter_and_normal(fe, group, locs[:, nodes])
        values = profile.values(s, normal)
    else:
        values = np.asarray(profile(locs[:, nodes]), dtype=float)
        if values.shape != (d, nodes.size):
            raise ControlArgument(f"the profile of {group!r} must return an array of shape ({d}, n) for points of "
                                  f"shape ({d}, n), got {values.shape}")
    for c in range(d):
        mask = np.isin(nodes, comps[c])
        out[nodes[mask]] = values[c, mask]


def _arc_parameter_and_normal(fe: TaylorHood, group: str, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Arc parameter along the boundary chain of ``group`` and the unit normal into the fluid at ``points``."""
    mesh = fe.mesh
    facets = mesh.boundaries[group]
    ends = mesh.facets[:, facets]
    chain = _ordered_chain(ends, group)
    xy = mesh.p[:, chain]
    seg = np.hypot(*np.diff(xy, axis=1))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    # nearest point of the chain: project each point on each segment and keep the closest
    a, b = xy[:, :-1, None], xy[:, 1:, None]
    d = b - a
    t = np.clip(np.sum((points[:, None, :] - a) * d, axis=0) / np.sum(d * d, axis=0), 0.0, 1.0)
    dist = np.hypot(*(a + t * d - points[:, None, :]))
    k = np.argmin(dist, axis=0)
    s = (arc[k] + t[k, np.arange(points.shape[1])] * seg[k]) / arc[-1]
    # inward normal of each segment: the side of the segment's triangle
    tangent = d[:, :, 0] / seg
    normal = np.vstack([-tangent[1], tangent[0]])
    facet_of_segment = _segment_facets(mesh, chain, facets)
    tri = mesh.f2t[0, facet_of_segment]
    centroid = mesh.p[:, mesh.t[:, tri]].mean(axis=1)
    flip = np.sum((centroid - xy[:, :-1]) * normal, axis=0) < 0
    normal[:, flip] *= -1
    return np.clip(s, 0.0, 1.0), normal[:, k]


def _ordered_chain(ends: np.ndarray, group: str) -> np.ndarray:
    """Vertices of a connected chain of edges (``(2, m)`` end points), from one end to the other."""
    vertices, counts = np.unique(ends, return_counts=True)
    tips = vertices[counts == 1]
    if tips.size != 2:
        raise ControlArgument(f"a Parabolic profile needs the group {group!r} to be one open chain of edges; it has "
                              f"{tips.size} ends (give a profile function instead)")
    neighbours: dict[int, list[int]] = {}
    for u, v in ends.T:
        neighbours.setdefault(int(u), []).append(int(v))
        neighbours.setdefault(int(v), []).append(int(u))
    chain = [int(min(tips))]
    previous = -1
    while len(chain) <= ends.shape[1]:
        here = chain[-1]
        step = [v for v in neighbours[here] if v != previous]
        if not step:
            break
        previous, chain = here, chain + [step[0]]
    if len(chain) != ends.shape[1] + 1:
        raise ControlArgument(f"the group {group!r} is not one connected chain of edges (give a profile function)")
    return np.asarray(chain)


def _segment_facets(mesh, chain: np.ndarray, facets: np.ndarray) -> np.ndarray:
    """The facet index of each segment ``(chain[k], chain[k + 1])``."""
    key = {tuple(sorted(map(int, mesh.facets[:, f]))): int(f) for f in facets}
    return np.array([key[tuple(sorted((int(u), int(v))))] for u, v in zip(chain[:-1], chain[1:], strict=True)])


def _stationary_solve(sys: DescriptorSystem, rhs_mom: np.ndarray, rhs_div: np.ndarray, backend: str) -> np.ndarray:
    from ..linalg.backends import solve_once

    F = sp.bmat([[sys.A, sys.G], [sys.G.T, None]], format="csr")
    lifting = solve_once(F, np.vstack([rhs_mom, rhs_div]), backend, what="the stationary lifting that defines B")
    return lifting[: sys.n_v]


def _probe_matrix(fe: TaylorHood, free: np.ndarray, probes: np.ndarray, component: int) -> np.ndarray:
    """Rows selecting a velocity component at the mesh vertices at the probe points."""
    p = fe.mesh.p
    d = p.shape[0]
    if probes.ndim != 2 or probes.shape[1] != d or probes.shape[0] == 0:
        raise ValueError(f"probes must be an (n, {d}) array of points with n ≥ 1, got shape {probes.shape}")
    dofs = fe.velocity.nodal_dofs[component]
    pos = np.full(fe.velocity.N, -1)
    pos[free] = np.arange(free.size)
    C = np.zeros((len(probes), free.size))
    for k, pt in enumerate(probes):
        distance = np.linalg.norm(p - pt[:, None], axis=0)
        vtx = int(np.argmin(distance))
        if distance[vtx] > 1e-8:
            raise ValueError(f"probe {pt} is not a mesh vertex (nearest at distance {distance[vtx]:.2e})")
        col = pos[dofs[vtx]]
        if col < 0:
            raise ValueError(f"probe {pt} lies on a Dirichlet boundary")
        C[k, col] = 1.0
    return C
