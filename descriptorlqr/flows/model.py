"""The linearised flow model: a ``DescriptorSystem`` and what the nonlinear simulation needs.

Built by :func:`~descriptorlqr.flows.builder.build_flow_model` for any 2D geometry (the vortex
street of :func:`~descriptorlqr.flows.von_karman.von_karman`, the DFG cylinder of
:func:`~descriptorlqr.flows.cylinder.cylinder`).

State relation under boundary control
-------------------------------------
Let ``z_f`` be the perturbation ``v − w`` of the flow at the free velocity DOFs while the
Dirichlet data ``u_i q_i`` act on the feedback boundaries.  With the stationary lifting
``V`` (free part of the steady linearised solution with Dirichlet data ``q_i``; section 2.4),
the model state of ``M x' = A x + G p + B u, Gᵀx = 0`` is the Leray part

    x = Πᵀ z_f,      and exactly      z_f = x + (I − Πᵀ) V u,

with ``B = −Π A Πᵀ V``.  The relation is exact in continuous time and for any one-step
implicit scheme applied to both (the non-solenoidal part of ``z_f`` follows the boundary
data instantaneously).  Consequently ``y = C z_f = C x + D u`` with the feedthrough
``D = C (I − Πᵀ) V`` (stored as ``model.feedthrough``, small because ``C`` measures the
vertical velocity far downstream), and since every Riccati feedback satisfies ``K Πᵀ = K``,
``u = −K (v − w) = −K x`` holds exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp

from ..system import DescriptorSystem
from .steady import SteadyState
from .taylor_hood import TaylorHood

__all__ = ["FlowModel"]


@dataclass
class FlowModel:
    """The linearised flow model and everything the closed-loop simulation needs.

    Built by :func:`~descriptorlqr.flows.builder.build_flow_model` (and so by
    :func:`~descriptorlqr.flows.von_karman.von_karman` and
    :func:`~descriptorlqr.flows.cylinder.cylinder`); each field is kept as the attribute of its
    name.  The examples of the methods are not run by the doctests (building a model takes seconds;
    the examples of the builders run).

    Parameters
    ----------
    sys : DescriptorSystem
        ``M, A = −(ν S + K + R), G, B, C, D`` on the free velocity DOFs.
    name : str
        The flow's name (``'von Karman'``, ``'DFG cylinder'``, ...).
    level : int or None
        Refinement level.
    Re : float
        Reynolds number ``U L / ν`` of the setup's reference length and velocity.
    viscosity : float
        The kinematic viscosity ``ν`` of the equations.
    velocity_scale : float
        The characteristic velocity ``U`` at this Reynolds number (the profiles' scale times the
        setup's reference velocity); forces are made coefficients with it.
    setup : FlowSetup
        The geometry and the meaning of its boundaries.
    fe : TaylorHood
        Mesh, bases and constant matrices on all DOFs.
    free, dirichlet : ndarray of int
        Free and Dirichlet velocity DOFs (``sys`` lives on ``free``).
    steady : SteadyState
        Steady flow on all DOFs (``w_full``, pressure ``chi``) with its Newton history.
    feed : ndarray, (n_all, n_r)
        Control profiles ``q_i`` on all velocity DOFs (non-zero only on their boundaries).
    lifting : ndarray, (n_v, n_r)
        Stationary lifting ``V`` (free DOFs).
    feedthrough : ndarray, (n_a, n_r)
        ``D = C (I − Πᵀ) V``: the output of the non-solenoidal part of the lifting.
    probes : ndarray, (n_a, 2)
        Observation points.
    A_free_rows : scipy.sparse.csr_matrix
        ``−(ν S + K + R)`` restricted to the free rows, all columns (couples the Dirichlet data
        of the control boundaries; ``sys.A`` is its free-column part).
    timings : dict
        Seconds spent per build phase.
    geometry : object, optional
        The parameters the geometry was drawn from (e.g. a
        :class:`~descriptorlqr.flows.geometry.ChannelGeometry`).

    Attributes
    ----------
    w : ndarray
        Steady velocity at the free DOFs.
    w_full : ndarray
        Steady velocity on all DOFs.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=100)  # doctest: +SKIP
    >>> model  # doctest: +SKIP
    FlowModel('von Karman', level=0, Re=100, n_v=1066, n_p=173, n_r=2, n_a=7)
    """

    sys: DescriptorSystem
    name: str
    level: int | None
    Re: float
    viscosity: float
    velocity_scale: float
    setup: Any
    fe: TaylorHood
    free: np.ndarray
    dirichlet: np.ndarray
    steady: SteadyState
    feed: np.ndarray
    lifting: np.ndarray
    feedthrough: np.ndarray
    probes: np.ndarray
    A_free_rows: sp.csr_matrix
    timings: dict = field(default_factory=dict)
    geometry: Any = None
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    @property
    def w(self) -> np.ndarray:
        """Steady velocity at the free DOFs."""
        return self.steady.w[self.free]

    @property
    def w_full(self) -> np.ndarray:
        """Steady velocity on all DOFs."""
        return self.steady.w

    @property
    def eig_shift(self) -> complex:
        """Shift-and-invert centre of the eigenvalue plots: the middle search shift of the setup."""
        shifts = self.sys.search_shifts
        return shifts[len(shifts) // 2]

    def full_velocity(self, z_free: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """Perturbation on all DOFs from free values and the boundary control ``u``.

        Parameters
        ----------
        z_free : ndarray, (n_v,)
            The perturbation at the free DOFs.
        u : ndarray, (n_r,), optional
            Boundary control: adds ``Σ uᵢ qᵢ`` on the control boundaries.

        Returns
        -------
        ndarray
            The perturbation on all velocity DOFs (zero on the other Dirichlet boundaries).

        Raises
        ------
        ValueError
            If ``z_free`` or ``u`` has the wrong length (from numpy's assignment and product).

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> model = dl.von_karman(level=0, Re=100)  # doctest: +SKIP
        >>> z = model.full_velocity(np.zeros(model.sys.n_v), u=[1.0, 0.0])  # doctest: +SKIP
        >>> z.shape, np.count_nonzero(z)  # doctest: +SKIP
        ((1276,), 12)
        """
        out = np.zeros(self.fe.velocity.N)
        out[self.free] = z_free
        if u is not None:
            out += self.feed @ np.asarray(u)
        return out

    def force(self, v: np.ndarray | None = None, p: np.ndarray | None = None,
              dvdt: np.ndarray | None = None) -> np.ndarray:
        """Force of the fluid on the obstacle, ``(F_x, F_y)``, by the volume (residual) formula.

        ``F·e = −[(v', φ) + ν (∇v, ∇φ) + ((v·∇)v, φ) − (p, div φ)]`` with the finite-element
        function ``φ`` equal to ``e`` at the obstacle's velocity DOFs and zero at all others: the
        discrete momentum residual on the obstacle.  It converges faster than the boundary
        integral of the stress and needs no normals.

        Parameters
        ----------
        v, p : ndarray, optional
            Velocity on all velocity DOFs and pressure on all pressure DOFs; default the steady
            flow ``w`` and its pressure.
        dvdt : ndarray, optional
            Time derivative of ``v`` (all DOFs) for an unsteady flow; default zero.

        Returns
        -------
        ndarray, (2,)
            The drag and lift forces (density 1).

        Raises
        ------
        ValueError
            If the setup names no ``obstacle`` group.

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> dl.cylinder(level=0, Re=20).force().round(4)  # doctest: +SKIP
        array([0.1125, 0.0002])
        """
        if not self.setup.obstacle:
            raise ValueError(f"the setup of {self.name!r} names no obstacle group: set FlowSetup.obstacle")
        v = self.w_full if v is None else np.asarray(v, dtype=float)
        p = self.steady.chi if p is None else np.asarray(p, dtype=float)
        if "force" not in self._cache:  # the obstacle's DOFs per component and the fast convection, once
            from .simulate import ConvectionEvaluator

            body = np.unique(self.fe.velocity.get_dofs(list(self.setup.obstacle)).all())
            self._cache["force"] = ([np.intersect1d(body, comp) for comp in self.fe.components],
                                    ConvectionEvaluator(self.fe.velocity))
        rows, convection = self._cache["force"]
        residual = self.viscosity * (self.fe.S @ v) + convection(v) - self.fe.D @ p
        if dvdt is not None:
            residual += self.fe.M @ np.asarray(dvdt, dtype=float)
        return np.array([-residual[r].sum() for r in rows])

    def forces(self, v: np.ndarray | None = None, p: np.ndarray | None = None,
               dvdt: np.ndarray | None = None) -> tuple[float, float]:
        """Drag and lift coefficients ``2 F / (U² L)`` of the steady flow (or of a given state).

        Parameters
        ----------
        v, p, dvdt : ndarray, optional
            As for :meth:`force`; default the steady flow.

        Returns
        -------
        tuple of float
            ``(drag_coefficient, lift_coefficient)`` with the reference length ``L`` of the
            setup and the model's ``velocity_scale`` ``U`` (the mean inflow for the DFG cylinder).

        Raises
        ------
        ValueError
            If the setup names no ``obstacle`` group.

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> cd, cl = dl.cylinder(level=2, Re=20).forces()  # doctest: +SKIP
        >>> round(cd, 2)  # doctest: +SKIP
        5.58
        """
        F = self.force(v, p, dvdt)
        c = 2.0 / (self.velocity_scale**2 * self.setup.reference_length)
        return float(c * F[0]), float(c * F[1])

    def pressure_difference(self, p: np.ndarray | None = None) -> float:
        """Pressure difference between the setup's two ``pressure_points`` (mesh vertices).

        Parameters
        ----------
        p : ndarray, optional
            Pressure on all pressure DOFs; default the steady pressure.

        Returns
        -------
        float
            ``p(a) − p(b)`` in the model's units (density 1).

        Raises
        ------
        ValueError
            If the setup has no ``pressure_points`` or one is not a mesh vertex.

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> round(dl.cylinder(level=2, Re=20).pressure_difference(), 3)  # doctest: +SKIP
        0.117
        """
        if self.setup.pressure_points is None:
            raise ValueError(f"the setup of {self.name!r} has no pressure_points")
        p = self.steady.chi if p is None else np.asarray(p, dtype=float)
        mesh = self.fe.mesh
        values = []
        for point in self.setup.pressure_points:
            dist = np.hypot(mesh.p[0] - point[0], mesh.p[1] - point[1])
            vertex = int(np.argmin(dist))
            if dist[vertex] > 1e-8:
                raise ValueError(f"pressure point {tuple(point)} is not a mesh vertex (nearest at {dist[vertex]:.2e})")
            values.append(p[self.fe.pressure.nodal_dofs[0, vertex]])
        return float(values[0] - values[1])

    def force_observer(self) -> Callable:
        """An ``observe`` function for :func:`~descriptorlqr.flows.simulate.simulate`: drag, lift and Δp.

        Returns
        -------
        callable
            ``observe(t, v, p, dvdt) -> [c_D, c_L, Δp]`` of the unsteady flow (``Δp`` only when the
            setup has ``pressure_points``).

        Raises
        ------
        ValueError
            If the setup names no ``obstacle`` group (when called).

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> from descriptorlqr.flows.simulate import simulate
        >>> model = dl.cylinder(level=0, Re=100)  # doctest: +SKIP
        >>> run = simulate(model, T=0.05, observe=model.force_observer())  # doctest: +SKIP
        >>> run.observed.shape[1]  # doctest: +SKIP
        3
        """
        with_dp = self.setup.pressure_points is not None

        def observe(t, v, p, dvdt):
            values = list(self.forces(v, p, dvdt))
            return values + [self.pressure_difference(p)] if with_dp else values

        return observe

    def sizes(self) -> dict:
        """Unknown counts, with those of the setup's reference publication for this level.

        Returns
        -------
        dict
            ``level``, ``n_v``, ``n_p`` and the published ``paper_n_v``, ``paper_n_p`` (``None``
            where the publication has no such level, e.g. level 0 of the paper's Table 1).

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> dl.von_karman(level=0, Re=100).sizes()  # doctest: +SKIP
        {'level': 0, 'n_v': 1066, 'n_p': 173, 'paper_n_v': None, 'paper_n_p': None}
        """
        paper = self.setup.published_sizes.get(self.level, (None, None))
        return {"level": self.level, "n_v": self.sys.n_v, "n_p": self.sys.n_p,
                "paper_n_v": paper[0], "paper_n_p": paper[1]}

    def __repr__(self) -> str:
        return (f"FlowModel({self.name!r}, level={self.level}, Re={self.Re:g}, n_v={self.sys.n_v}, "
                f"n_p={self.sys.n_p}, n_r={self.sys.ninputs}, n_a={self.sys.noutputs})")

    def summary(self) -> str:
        """One line describing the model.

        Returns
        -------
        str
            Name, level, Reynolds number, sizes (with the published ones where known), inputs and
            outputs.

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> dl.von_karman(level=0, Re=100).summary()  # doctest: +SKIP
        'von Karman level 0, Re=100: n_v=1066, n_p=173, n_r=2, n_a=7'
        """
        s = self.sizes()
        paper = f" (paper: {s['paper_n_v']}/{s['paper_n_p']})" if s["paper_n_v"] else ""
        level = f" level {self.level}" if self.level is not None else ""
        return (f"{self.name}{level}, Re={self.Re:g}: n_v={s['n_v']}, n_p={s['n_p']}{paper}, "
                f"n_r={self.sys.ninputs}, n_a={self.sys.noutputs}")
