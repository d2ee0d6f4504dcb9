"""The linearised von Kármán vortex street as a ``DescriptorSystem``.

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

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..progress import Progress
from ..system import DescriptorSystem
from ..validation import checked_arguments
from .geometry import PAPER_TABLE1, ChannelGeometry, build_mesh, geometry_for_level
from .steady import SteadyState, continuation_path, solve_steady
from .taylor_hood import TaylorHood

__all__ = ["VonKarmanModel", "von_karman", "inflow_profile"]

log = logging.getLogger(__name__)

DIRICHLET = ("inflow", "walls", "obstacle")
#: Where the large-scale searches look for the unstable eigenvalues of the vortex street: its
#: shedding modes have imaginary parts 2-6 at Re 50-500 (``sys.search_shifts`` of the model).
SEARCH_SHIFTS = (0.5, 0.5 + 3j, 0.5 + 6j)
#: The shift-and-invert centre of the eigenvalue plots and ``descriptorlqr eigs``: the middle of
#: those searches, nearest the unstable pair of the vortex street.
SHEDDING_SHIFT = SEARCH_SHIFTS[1]


def inflow_profile(x: np.ndarray) -> np.ndarray:
    """Parabolic inflow ``(4 (1 − y) y, 0)`` at points ``x`` of shape ``(2, n)``."""
    return np.vstack([4.0 * (1.0 - x[1]) * x[1], np.zeros_like(x[1])])


@dataclass
class VonKarmanModel:
    """The linearised flow model and everything the closed-loop simulation needs.

    Built by :func:`von_karman`; each field is kept as the attribute of its name.  The examples
    of the methods are not run by the doctests (building a model takes about 2 s; the example
    of :func:`von_karman` runs).

    Parameters
    ----------
    sys : DescriptorSystem
        ``M, A = −(S/Re + K + R), G, B, C`` on the free velocity DOFs.
    level : int or None
        Refinement level.
    Re : float
        Reynolds number.
    geometry : ChannelGeometry
        The channel and obstacle.
    fe : TaylorHood
        Mesh, bases and constant matrices on all DOFs.
    free, dirichlet : ndarray of int
        Free and Dirichlet velocity DOFs (``sys`` lives on ``free``).
    steady : SteadyState
        Steady flow on all DOFs (``w_full``) with its Newton history.
    feed : ndarray, (n_all, n_r)
        Feedback profiles ``q_i`` on all velocity DOFs (non-zero only on Γ_feed,i).
    lifting : ndarray, (n_v, n_r)
        Stationary lifting ``V`` (free DOFs).
    feedthrough : ndarray, (n_a, n_r)
        ``D = C (I − Πᵀ) V``: the output of the non-solenoidal part of the lifting.
    probes : ndarray, (n_a, 2)
        Observation points.
    A_free_rows : scipy.sparse.csr_matrix
        ``−(S/Re + K + R)`` restricted to the free rows, all columns (couples the Dirichlet data
        of the feedback boundaries; ``sys.A`` is its free-column part).
    timings : dict
        Seconds spent per build phase.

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
    VonKarmanModel(level=0, Re=100, n_v=1066, n_p=173, n_r=2, n_a=7)
    """

    sys: DescriptorSystem
    level: int | None
    Re: float
    geometry: ChannelGeometry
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

    @property
    def w(self) -> np.ndarray:
        """Steady velocity at the free DOFs."""
        return self.steady.w[self.free]

    @property
    def w_full(self) -> np.ndarray:
        """Steady velocity on all DOFs."""
        return self.steady.w

    def full_velocity(self, z_free: np.ndarray, u: np.ndarray | None = None) -> np.ndarray:
        """Perturbation on all DOFs from free values and the boundary control ``u``.

        Parameters
        ----------
        z_free : ndarray, (n_v,)
            The perturbation at the free DOFs.
        u : ndarray, (n_r,), optional
            Boundary control: adds ``Σ uᵢ qᵢ`` on the feedback boundaries.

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

    def sizes(self) -> dict:
        """Unknown counts with the paper's Table 1 numbers for this level.

        Returns
        -------
        dict
            ``level``, ``n_v``, ``n_p`` and the paper's ``paper_n_v``, ``paper_n_p`` (``None``
            for level 0, which is not in Table 1).

        Raises
        ------
        None
            It reads the sizes.

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> dl.von_karman(level=0, Re=100).sizes()  # doctest: +SKIP
        {'level': 0, 'n_v': 1066, 'n_p': 173, 'paper_n_v': None, 'paper_n_p': None}
        """
        paper = PAPER_TABLE1.get(self.level, (None, None))
        return {"level": self.level, "n_v": self.sys.n_v, "n_p": self.sys.n_p,
                "paper_n_v": paper[0], "paper_n_p": paper[1]}

    def __repr__(self) -> str:
        return (f"VonKarmanModel(level={self.level}, Re={self.Re:g}, n_v={self.sys.n_v}, n_p={self.sys.n_p}, "
                f"n_r={self.sys.ninputs}, n_a={self.sys.noutputs})")

    def summary(self) -> str:
        """One line describing the model.

        Returns
        -------
        str
            Level, Reynolds number, sizes (with the paper's for levels 1-6), inputs and outputs.

        Raises
        ------
        None
            It formats the sizes.

        Examples
        --------
        >>> import descriptorlqr as dl
        >>> dl.von_karman(level=0, Re=100).summary()  # doctest: +SKIP
        'von Karman level 0, Re=100: n_v=1066, n_p=173, n_r=2, n_a=7'
        """
        s = self.sizes()
        paper = f" (paper: {s['paper_n_v']}/{s['paper_n_p']})" if s["paper_n_v"] else ""
        return (f"von Karman level {self.level}, Re={self.Re:g}: n_v={s['n_v']}, n_p={s['n_p']}{paper}, "
                f"n_r={self.sys.ninputs}, n_a={self.sys.noutputs}")


@checked_arguments
def von_karman(level: int = 1, Re: float = 300.0, *, backend: str = "auto", memory_budget: int | None = None,
               steady_tol: float = 1e-10, progress: bool | None = None, **geometry) -> VonKarmanModel:
    """Build the linearised von Kármán vortex street model.

    Parameters
    ----------
    level : int
        Refinement level: 0 (coarse teaching mesh) or 1-6 (Table 1 of the paper).
    Re : float
        Reynolds number (reference velocity 1, channel width 1).
    backend : {'auto', 'pardiso', 'superlu'}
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
    VonKarmanModel
        See the module docstring for the relation between ``sys``'s state and ``v − w``.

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
    show = (None if level >= 2 else False) if progress is None else progress  # levels 0-1 take seconds
    with Progress(f"von_karman level {level}, Re {Re:g}", 4, logger=log, show=show, unit="phase") as report:
        timings = {}
        t0 = time.perf_counter()
        geom = geometry_for_level(level, **geometry)
        report.phase("mesh")
        mesh = build_mesh(geom)
        timings["mesh"] = time.perf_counter() - t0
        report.update(1)
        report.phase(f"assembly, {mesh.t.shape[1]} triangles")
        t0 = time.perf_counter()
        fe = TaylorHood.assemble(mesh)
        timings["assembly"] = time.perf_counter() - t0

        vb = fe.velocity
        dirichlet = np.unique(vb.get_dofs(list(DIRICHLET)).all()).astype(np.int64)
        free = np.setdiff1d(np.arange(vb.N), dirichlet)
        locs = vb.doflocs
        comps = fe.components
        boundary_values = np.zeros(vb.N)
        inflow = np.unique(vb.get_dofs("inflow").all())
        prof = inflow_profile(locs[:, inflow])
        for c in range(2):
            mask = np.isin(inflow, comps[c])
            boundary_values[inflow[mask]] = prof[c, mask]
        walls = np.unique(vb.get_dofs("walls").all())
        boundary_values[walls] = 0.0

        feed = np.zeros((vb.N, 2))
        obstacle = np.unique(vb.get_dofs("obstacle").all())
        for i in range(2):
            q = geom.feed_profile(locs[:, obstacle], i)
            for c in range(2):
                mask = np.isin(obstacle, comps[c])
                feed[obstacle[mask], i] = q[c, mask]

        report.update(2)

        def on_newton_step(re, it, res):
            report.phase(f"steady state, Re {re:g}, Newton {it}: {res:.1e}")
            report.update(2 + path.index(re) / len(path))

        path = continuation_path(Re)
        t0 = time.perf_counter()
        steady = solve_steady(fe, dirichlet, boundary_values, Re, tol=steady_tol, backend=backend, path=path,
                              on_step=on_newton_step)
        timings["steady"] = time.perf_counter() - t0

        report.update(3)
        report.phase("linearisation, B and C")
        t0 = time.perf_counter()
        K, R = fe.convection_matrices(steady.w)
        A_all = -(fe.S / Re + K + R)
        A_all = sp.csr_matrix(A_all)
        A = A_all[free][:, free]
        M = fe.M[free][:, free]
        G = fe.D[free]
        probes = geom.probe_points()
        C = _probe_matrix(fe, free, probes)
        sysB = np.zeros((free.size, 2))
        sys = DescriptorSystem(M, A, G, sysB, C, backend=backend, memory_budget=memory_budget, check_rank=False,
                               search_shifts=SEARCH_SHIFTS)

        # stationary lifting: A V + A_fb q + G p = 0, Gᵀ V + G_bᵀ q = 0
        rhs_mom = -(A_all[free] @ feed)
        rhs_div = -(fe.D.T @ feed)
        lifting = _stationary_solve(sys, rhs_mom, rhs_div, backend)
        V_div = sys.project_velocity(lifting)
        B = -sys.project_dual(A @ V_div)
        sys.B = B
        feedthrough = C @ (lifting - V_div)
        sys.D = feedthrough
        timings["linearisation"] = time.perf_counter() - t0
        report.update(4)
        model = VonKarmanModel(sys=sys, level=level, Re=float(Re), geometry=geom, fe=fe, free=free,
                               dirichlet=dirichlet, steady=steady, feed=feed, lifting=lifting,
                               feedthrough=feedthrough, probes=probes, A_free_rows=A_all[free].tocsr(),
                               timings=timings)
    report.line(model.summary())
    return model


def _stationary_solve(sys, rhs_mom, rhs_div, backend):
    from ..linalg.backends import factorize

    F = sp.bmat([[sys.A, sys.G], [sys.G.T, None]], format="csr")
    sol = factorize(F, backend).solve(np.vstack([rhs_mom, rhs_div]))
    return sol[: sys.n_v]


def _probe_matrix(fe: TaylorHood, free: np.ndarray, probes: np.ndarray) -> np.ndarray:
    """Rows selecting the vertical velocity at mesh vertices closest to the probe points."""
    p = fe.mesh.p
    ydofs = fe.velocity.nodal_dofs[1]
    pos = np.full(fe.velocity.N, -1)
    pos[free] = np.arange(free.size)
    C = np.zeros((len(probes), free.size))
    for k, pt in enumerate(probes):
        vtx = int(np.argmin(np.hypot(p[0] - pt[0], p[1] - pt[1])))
        if np.hypot(*(p[:, vtx] - pt)) > 1e-8:
            raise ValueError(f"probe {pt} is not a mesh vertex (nearest at distance {np.hypot(*(p[:, vtx] - pt)):.2e})")
        col = pos[ydofs[vtx]]
        if col < 0:
            raise ValueError(f"probe {pt} lies on a Dirichlet boundary")
        C[k, col] = 1.0
    return C
