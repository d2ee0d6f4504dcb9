"""Nonlinear closed-loop Navier–Stokes simulation with boundary feedback (section 4.5).

The perturbation ``z = v − w`` of the steady flow obeys, on the model's Taylor–Hood mesh,

    M z' = A z + D p − N(z),   Dᵀ z = 0,   z = Σ uᵢ qᵢ on Γ_feed,i (zero on the other Dirichlet parts),

with ``A = −(S/Re + K(w) + R(w))`` and ``N(z) = ∫ (z·∇)z · φ`` — exactly the Navier–Stokes
equations (4.1) rewritten around ``w``.  Time stepping is BDF2 (BDF1 for the first step) with
the Oseen operator about ``w`` implicit; two treatments of ``N`` are selectable:

``scheme='semi-implicit'`` (default)
    Linearly implicit: the convection of the perturbation is linearised about the extrapolation
    ``z* = 2zⁿ − zⁿ⁻¹``, ``N ≈ (z*·∇) zⁿ⁺¹``, which differs from ``N(zⁿ⁺¹)`` by ``O(dt²)``, so
    the scheme stays second order and solves the same discrete Navier–Stokes equations as the
    IMEX one, without its convective step limit.  The step matrix ``F0 + E(z*)`` changes every
    step; it is not factorised but solved by flexible GMRES right-preconditioned by the one
    factorisation of the step matrix ``F0`` about ``w`` (:class:`FrozenConvection` applies
    ``E(z*)`` matrix-free).  When a step needs more than :data:`REFACTOR_ITERATIONS`
    iterations, the step matrix is factorised anew about ``w + z*`` of the next step and used
    as the preconditioner from then on; ``result.meta`` counts the iterations and
    refactorisations.  The dt is limited by accuracy (``docs/benchmarks.md``: from developed
    shedding on level 1 at Re 300 the amplitude is within 1 % of a dt = 0.005 reference at
    dt = 0.02 and within 5 % at dt = 0.04, steps at which the IMEX scheme blows up).
``scheme='imex'``
    ``N`` extrapolated explicitly (``N(2zⁿ − zⁿ⁻¹)``): one constant saddle-point matrix is
    factorised once and each step is one solve, but ``dt`` is bounded by a convective CFL
    condition on the perturbation: ``dt = 0.01`` resolves the flow on levels 0-1 with fully
    developed shedding, ``dt = 0.02`` not on level 1; :func:`convective_step_limit` gives the
    bound of each mesh, and :func:`simulate` warns above it.

The feedback ``u = −K z_free`` (``z_free`` the free velocity DOFs, i.e. ``u = −K (v − w)``,
exact for Riccati feedbacks since ``K Πᵀ = K``, see :mod:`descriptorlqr.flows.model`) is
implicit in both schemes: the control is an unknown of the step's linear system
(``[[F, g], [K, I]]`` with ``g`` the coupling of the boundary data), solved exactly by the
factorisation, the precomputed response ``Phi`` to unit boundary data and a 2x2 system — the
preconditioner of the semi-implicit GMRES is that same solve, so the control is part of the
iteration.  Output-feedback controllers set the control of the next step from the measured
output of the current one.
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.linalg import solve_triangular
from skfem import asm

from ..checkpoint import save_checkpoint
from ..linalg.backends import factorize, require_refined, solve_once
from ..progress import Progress
from ..validation import checked_arguments
from .schemes import DEFAULT_STEP, SCHEMES, default_step
from .taylor_hood import convection

__all__ = ["SimulationResult", "SimulationError", "simulate", "initial_perturbation", "ConvectionEvaluator",
           "FrozenConvection", "convective_step_limit", "SCHEMES", "DEFAULT_STEP", "default_step"]

log = logging.getLogger(__name__)

#: Relative residual ``‖b − F x‖ / ‖b‖`` at which the semi-implicit GMRES stops.  On level 1
#: (Re 300, amplitude 0.3, T = 3, dt = 0.02) 1e-6 changed ``y`` by 1.8e-5 of its peak against
#: 1e-8, a thousandth of the time-stepping error (2.8e-2), with 37 % fewer iterations (337 vs 533).
GMRES_RTOL = 1e-6
#: Iterations after which GMRES gives up on a step: the step matrix is factorised and the step solved exactly.
GMRES_MAXITER = 30
#: A step that needs at most this many iterations never makes the next one refactorise its preconditioner.
REFACTOR_ITERATIONS = 4
#: What a factorisation of the step matrix (assembly, factorisation, response to the boundary data)
#: costs in GMRES iterations: 0.17 s against 8 ms per iteration on level 1 (one thread).
FACTORISATION_COST = 20


class SimulationError(RuntimeError):
    """The simulated state became non-finite (blow-up)."""


class ConvectionEvaluator:
    """Fast ``∫ (z·∇)z · φ_i`` for all test functions: basis values cached at quadrature points.

    Parameters
    ----------
    basis : skfem.Basis
        The velocity basis (``model.fe.velocity``).

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=100)
    >>> N = ConvectionEvaluator(model.fe.velocity)
    >>> bool(np.allclose(N(model.w_full), model.fe.nonlinear_term(model.w_full)))
    True
    """

    def __init__(self, basis):
        self.dofs = basis.element_dofs  # (nloc, nel)
        self.N = basis.N
        self.phi = np.array([np.asarray(b[0]) for b in basis.basis])  # (nloc, 2, nel, nq)
        self.dphi = np.array([b[0].grad for b in basis.basis])  # (nloc, 2, 2, nel, nq)
        self.dx = basis.dx  # (nel, nq)
        self.phi_dx = self.phi * self.dx  # test functions times quadrature weights
        # element-major copies for the linear map of FrozenConvection (contiguous per element)
        nloc, _, nel, nq = self.phi.shape
        self.dofs_e = np.ascontiguousarray(self.dofs.T)  # (nel, nloc)
        self.phi_e = np.ascontiguousarray(self.phi.transpose(2, 0, 1, 3))  # (nel, nloc, 2, nq)
        self.dphi_e = np.ascontiguousarray(self.dphi.transpose(3, 0, 1, 2, 4))  # (nel, nloc, 2, 2, nq)
        self.phi_dx_e = np.ascontiguousarray(self.phi_dx.transpose(2, 0, 1, 3).reshape(nel, nloc, 2 * nq))

    def __call__(self, z: np.ndarray) -> np.ndarray:
        ze = z[self.dofs]  # (nloc, nel)
        zq = np.einsum("je,jceq->ceq", ze, self.phi)
        gz = np.einsum("je,jcdeq->cdeq", ze, self.dphi)
        conv = np.einsum("cdeq,deq->ceq", gz, zq)
        local = np.einsum("ceq,jceq->je", conv, self.phi_dx)
        return np.bincount(self.dofs.ravel(), weights=local.ravel(), minlength=self.N)


class FrozenConvection:
    """The linear map ``v ↦ ∫ (z*·∇)v · φ_i`` for a fixed advecting velocity ``z*``, matrix-free.

    The convection matrix ``K(z*)`` of :meth:`~descriptorlqr.flows.taylor_hood.TaylorHood.convection_matrices`
    applied without assembling it: the derivative of every local basis function along ``z*`` is
    cached at the quadrature points once, so an application costs two small contractions per
    element and a scatter.

    Parameters
    ----------
    evaluator : ConvectionEvaluator
        Supplies the cached basis values (shared, not copied).
    zstar : ndarray
        The advecting velocity on all velocity DOFs.

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=100)
    >>> E = FrozenConvection(ConvectionEvaluator(model.fe.velocity), model.w_full)
    >>> K, _ = model.fe.convection_matrices(model.w_full)
    >>> v = np.cos(np.arange(model.fe.velocity.N))
    >>> bool(np.allclose(E(v), K @ v))
    True
    """

    def __init__(self, evaluator: ConvectionEvaluator, zstar: np.ndarray):
        self.evaluator = ev = evaluator
        zq = np.einsum("ej,ejdq->edq", zstar[ev.dofs_e], ev.phi_e)  # z* at the quadrature points
        nel, nloc = ev.dofs_e.shape
        self.advected = np.einsum("ejcdq,edq->ejcq", ev.dphi_e, zq).reshape(nel, nloc, -1)  # (z*·∇) φ_j

    def __call__(self, v: np.ndarray) -> np.ndarray:
        ev = self.evaluator
        conv = np.einsum("ej,ejk->ek", v[ev.dofs_e], self.advected)  # (z*·∇)v at the quadrature points
        local = np.einsum("ejk,ek->ej", ev.phi_dx_e, conv)
        return np.bincount(ev.dofs_e.ravel(), weights=local.ravel(), minlength=ev.N)


def _fgmres(op: Callable, precond: Callable, b: np.ndarray, rtol: float, maxiter: int,
            x0: np.ndarray | None = None):
    """Flexible GMRES (right preconditioning, no restart) for ``op(x) = b`` from ``x0`` (default 0).

    Returns ``(x, iterations, converged)``; ``converged`` when the residual estimate
    ``‖b − op(x)‖ ≤ rtol ‖b‖``.  Classical Gram–Schmidt with one reorthogonalisation.
    """
    bnorm = float(np.linalg.norm(b))
    if x0 is None:
        x0, r0 = np.zeros_like(b), b
    else:
        r0 = b - op(x0)
    beta = float(np.linalg.norm(r0))
    if beta <= rtol * bnorm:
        return x0, 0, True
    rtol = rtol * bnorm / beta  # relative to ‖r0‖ below
    V = np.zeros((maxiter + 1, b.size))
    Z = np.zeros((maxiter, b.size))
    H = np.zeros((maxiter + 1, maxiter))
    cs, sn = np.zeros(maxiter), np.zeros(maxiter)
    g = np.zeros(maxiter + 1)
    g[0] = beta
    V[0] = r0 / beta
    k = 0
    for k in range(maxiter):
        Z[k] = precond(V[k])
        w = op(Z[k])
        h = V[:k + 1] @ w
        w -= V[:k + 1].T @ h
        h2 = V[:k + 1] @ w
        w -= V[:k + 1].T @ h2
        h += h2
        hk1 = float(np.linalg.norm(w))
        for i in range(k):  # earlier rotations
            h[i], h[i + 1] = cs[i] * h[i] + sn[i] * h[i + 1], -sn[i] * h[i] + cs[i] * h[i + 1]
        r = np.hypot(h[k], hk1)
        cs[k], sn[k] = (h[k] / r, hk1 / r) if r > 0 else (1.0, 0.0)
        H[:k + 1, k] = h
        H[k, k] = r
        g[k + 1] = -sn[k] * g[k]
        g[k] = cs[k] * g[k]
        if abs(g[k + 1]) <= rtol * beta or hk1 == 0.0:
            break
        V[k + 1] = w / hk1
    m = k + 1
    y = solve_triangular(H[:m, :m], g[:m])
    return x0 + Z[:m].T @ y, m, bool(abs(g[m]) <= rtol * beta or hk1 == 0.0)


class _StepMatrix:
    """A BDF step ``[[c M − A + K(z_ref), −D], [−Dᵀ, 0]]`` in ``(z_free, p')`` with the boundary control eliminated.

    Factorised for ``z_ref`` (``None``: the Oseen operator about ``w`` alone).  Under state
    feedback the boundary data ``Σ uᵢ qᵢ`` with ``u = −K z_free`` are part of the matrix (a rank
    ``n_r`` coupling), so ``u`` is exactly ``−K z`` of the same step; otherwise the (prescribed)
    control goes to the right-hand side (:meth:`boundary`).  :meth:`solve` is exact for this
    matrix: the factorisation, the response ``Phi`` to unit boundary data and an ``n_r x n_r``
    system (Woodbury).
    """

    def __init__(self, c: float, ctx: dict, zref: np.ndarray | None = None):
        self.c, self.ctx = c, ctx
        self.rows0 = (c * ctx["M_rows"] - ctx["A_rows"]).tocsr()  # free rows, all velocity columns
        self.refactor(zref)

    def refactor(self, zref: np.ndarray | None) -> None:
        ctx = self.ctx
        free, Df, feed = ctx["free"], ctx["Df"], ctx["feed"]
        rows = self.rows0
        if zref is not None:
            basis = ctx["basis"]
            rows = (rows + asm(convection, basis, w=basis.interpolate(zref)).tocsr()[free]).tocsr()
        self.fac = factorize(sp.bmat([[rows[:, free], -Df], [-Df.T, None]], format="csr"), ctx["backend"])
        self.Phi = self.fac.solve(np.vstack([-(rows @ feed), ctx["D"].T @ feed]))  # (n + n_p, n_r)
        require_refined(self.fac, "the boundary-control solve of the time stepper")
        self.zref = zref
        K = ctx["K"]
        self.coupling = None if K is None else np.linalg.inv(np.eye(K.shape[0]) + K @ self.Phi[:ctx["n"]])

    def solve(self, r: np.ndarray) -> np.ndarray:
        a = self.fac.solve(r)
        require_refined(self.fac, "the saddle-point solve of a time step")
        K = self.ctx["K"]
        if K is None:
            return a
        return a - self.Phi @ (self.coupling @ (K @ a[:self.ctx["n"]]))

    def _rows(self, v: np.ndarray, frozen: FrozenConvection | None) -> np.ndarray:
        mom = self.rows0 @ v
        if frozen is not None:
            mom += frozen(v)[self.ctx["free"]]
        return mom

    def boundary(self, u: np.ndarray, frozen: FrozenConvection | None) -> np.ndarray:
        """The step matrix (with the convection of ``frozen``, if any) times the boundary data ``Σ uᵢ qᵢ``."""
        v = self.ctx["feed"] @ u
        return np.concatenate([self._rows(v, frozen), -(self.ctx["D"].T @ v)])

    def apply(self, x: np.ndarray, frozen: FrozenConvection) -> np.ndarray:
        """The step matrix with the convection ``K(z*)`` of ``frozen`` in place of ``K(z_ref)``, times ``x``."""
        ctx = self.ctx
        n, K = ctx["n"], ctx["K"]
        v = np.zeros(ctx["basis"].N)
        v[ctx["free"]] = x[:n]
        if K is not None:
            v -= ctx["feed"] @ (K @ x[:n])
        return np.concatenate([self._rows(v, frozen) - ctx["Df"] @ x[n:], -(ctx["D"].T @ v)])


def initial_perturbation(model, amplitude: float = 1e-3, center=None, radius: float | None = None) -> np.ndarray:
    """Divergence-free perturbation at the free DOFs: a projected Gaussian bump of vertical velocity.

    ``Πᵀ`` of ``amplitude · exp(−|x − center|² / radius²) e_y``; reproducible (no randomness).

    Parameters
    ----------
    model : FlowModel
        The flow.
    amplitude : float
        Peak of the bump before the projection.
    center : tuple of float, optional
        Its centre ``(x, y)`` (default the setup's ``perturbation``: in the wake, behind the
        obstacle).
    radius : float, optional
        Its width (default the setup's).

    Returns
    -------
    ndarray
        The perturbation ``z0`` on the free velocity DOFs, with ``Gᵀ z0 = 0``.

    Raises
    ------
    SolverError
        If the projection's saddle-point solve fails.

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> z0 = initial_perturbation(model, amplitude=1e-2)
    >>> bool(np.abs(model.sys.G.T @ z0).max() < 1e-12)
    True
    """
    default_center, default_radius = model.setup.perturbation
    center = default_center if center is None else center
    radius = default_radius if radius is None else radius
    locs = model.fe.velocity.doflocs[:, model.free]
    ycomp = np.isin(model.free, model.fe.components[1])
    bump = amplitude * np.exp(-((locs[0] - center[0]) ** 2 + (locs[1] - center[1]) ** 2) / radius**2)
    return model.sys.project_velocity(np.where(ycomp, bump, 0.0))


@dataclass
class SimulationResult:
    """Recorded closed-loop trajectory, as :func:`simulate` returns it.

    Each field is kept as the attribute of its name.

    Parameters
    ----------
    t : ndarray
        Output times.
    y : ndarray, (nt, n_a)
        Output ``C (v − w)`` (vertical velocity perturbation at the probes).
    u : ndarray, (nt, n_r)
        Controls.
    energy : ndarray
        ``½ (v − w)ᵀ M (v − w)`` on the free DOFs.
    snapshots : dict
        Time → velocity ``v`` on all velocity DOFs (both components, P2; ParaView export:
        :func:`descriptorlqr.flows.export.write_time_series`).
    meta : dict
        Step size, Reynolds number, wall time, perturbation, feedback norm, scheme and (for the
        semi-implicit scheme) the GMRES iterations and refactorisations, ...
    observed : ndarray, (nt, k), optional
        What the ``observe`` hook of :func:`simulate` returned at each output time (default
        ``(nt, 0)``: no hook).

    Examples
    --------
    A result made by hand (a run of :func:`simulate` takes seconds even on level 0):

    >>> t = np.linspace(0.0, 1.0, 11)
    >>> res = SimulationResult(t, np.exp(-t)[:, None] * np.ones(3), np.zeros((11, 2)), 0.5 * np.exp(-2 * t))
    >>> res.y.shape, res.u.shape
    ((11, 3), (11, 2))
    """

    t: np.ndarray
    y: np.ndarray
    u: np.ndarray
    energy: np.ndarray
    snapshots: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)
    observed: np.ndarray | None = None

    def __post_init__(self):
        if self.observed is None:
            self.observed = np.zeros((len(self.t), 0))

    def save(self, path: str | Path) -> Path:
        """Write a compressed ``.npz``.

        Parameters
        ----------
        path : str or path
            The file (folders are created; ``numpy`` appends ``.npz`` to a name without it).

        Returns
        -------
        Path
            ``path`` as given.

        Raises
        ------
        OSError
            If the folder cannot be created or the file cannot be written.
        TypeError
            If a ``meta`` value cannot be stored as JSON.

        Examples
        --------
        >>> import tempfile
        >>> t = np.linspace(0.0, 1.0, 11)
        >>> res = SimulationResult(t, np.ones((11, 3)), np.zeros((11, 2)), np.ones(11), meta={"dt": 0.1})
        >>> back = SimulationResult.load(res.save(tempfile.mkdtemp() + "/run.npz"))
        >>> back.meta, bool(np.array_equal(back.t, t))
        ({'dt': 0.1}, True)
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        snaps = {f"snap_{k:.6g}": v for k, v in self.snapshots.items()}
        np.savez_compressed(path, t=self.t, y=self.y, u=self.u, energy=self.energy, observed=self.observed,
                            meta=json.dumps(self.meta), **snaps)
        return path

    @classmethod
    def load(cls, path: str | Path) -> SimulationResult:
        """Read a result written by :meth:`save`.

        Parameters
        ----------
        path : str or path
            The ``.npz`` file.

        Returns
        -------
        SimulationResult
            The trajectory, snapshots and metadata.

        Raises
        ------
        FileNotFoundError
            If the file does not exist.
        ValueError
            If it is not an ``.npz`` file (numpy's error).
        KeyError
            If it lacks an array of a result (``t``, ``y``, ``u``, ``energy``, ``meta``; a file
            without ``observed``, written before the hook existed, loads with none).

        Examples
        --------
        >>> import tempfile
        >>> t = np.linspace(0.0, 1.0, 11)
        >>> res = SimulationResult(t, np.ones((11, 3)), np.zeros((11, 2)), np.ones(11), {0.5: np.zeros(4)})
        >>> SimulationResult.load(res.save(tempfile.mkdtemp() + "/run.npz")).snapshots
        {0.5: array([0., 0., 0., 0.])}
        """
        with np.load(path) as f:
            snaps = {float(k[5:]): f[k] for k in f.files if k.startswith("snap_")}
            observed = f["observed"] if "observed" in f.files else None
            return cls(f["t"], f["y"], f["u"], f["energy"], snaps, json.loads(str(f["meta"])), observed)

    def decay(self) -> dict:
        """Final / peak ratios of ``‖y‖`` and of ``‖v − w‖_M``.

        Returns
        -------
        dict
            ``y_final_over_peak`` and ``state_final_over_peak`` (small for a stabilised run).

        Raises
        ------
        ValueError
            If the result holds no sample (numpy's error for the maximum of an empty array).

        Examples
        --------
        >>> t = np.linspace(0.0, 1.0, 11)
        >>> res = SimulationResult(t, np.exp(-t)[:, None] * np.ones(3), np.zeros((11, 2)), 0.5 * np.exp(-2 * t))
        >>> {k: round(v, 4) for k, v in res.decay().items()}
        {'y_final_over_peak': 0.3679, 'state_final_over_peak': 0.3679}
        """
        ny = np.linalg.norm(self.y, axis=1)
        ne = np.sqrt(2 * self.energy)
        return {"y_final_over_peak": float(ny[-1] / max(ny.max(), np.finfo(float).tiny)),
                "state_final_over_peak": float(ne[-1] / max(ne.max(), np.finfo(float).tiny))}


#: Courant number ``dt · max|w| / h_min`` up to which the IMEX scheme of :func:`simulate` resolves
#: the flow.  The extrapolated (explicit) convection of the IMEX BDF2 scheme did not blow up in the
#: runs measured (level 1, Re 300, uncontrolled, T = 20: Courant numbers 2.7, 5.4, 11), but it
#: damps what it does not resolve: the shedding amplitude at T = 20 was 0.16, 0.12 and 0.05, and
#: on level 0 at dt = 0.25 (Courant 17) the perturbation decayed to 4e-7 instead of shedding.
#: The semi-implicit scheme has no such limit.
CONVECTIVE_CFL = 2.0
#: Courant number ``dt · max|v| / h_min`` of the simulated flow ``v`` above which :func:`simulate`
#: warns that the run no longer resolves its convection.  The semi-implicit scheme stays finite
#: there, but on level 1 it was accurate to 5 % only up to Courant 5.5 (developed shedding,
#: dt = 0.04), and runs whose controls ran away (the ellipse's K(λ=2) from the developed street at
#: dt = 0.02: max |u| 4.5e4) went on as finite nonsense.
RESOLVED_COURANT = 20.0


def shortest_edge(model) -> float:
    """Length of the shortest mesh edge of a flow model (the ``h_min`` of the Courant numbers).

    Parameters
    ----------
    model : FlowModel
        The flow.

    Returns
    -------
    float
        The shortest edge of its mesh.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> 0 < shortest_edge(dl.von_karman(level=0, Re=100)) < 0.1
    True
    """
    mesh = model.fe.mesh
    edges = mesh.p[:, mesh.facets[0]] - mesh.p[:, mesh.facets[1]]
    return float(np.min(np.hypot(edges[0], edges[1])))


def _speed(model, v: np.ndarray) -> float:
    """Largest nodal speed of a full velocity vector."""
    vx, vy = (v[c] for c in model.fe.components)
    return float(np.max(np.hypot(vx, vy)))


def convective_step_limit(model) -> float:
    """Largest step that resolves the convection in the IMEX scheme of :func:`simulate`: ``CFL · h_min / max |w|``.

    ``h_min`` is the shortest mesh edge and ``w`` the steady velocity (:data:`CONVECTIVE_CFL`;
    levels 0 and 1: 0.030 and 0.015, so ``dt = 0.01`` is inside).  Larger steps of
    ``scheme='imex'`` give a flow whose shedding the scheme's damping has changed or removed.
    The default ``scheme='semi-implicit'`` treats the convection implicitly and is not bound by
    it (its step is limited by accuracy).

    Parameters
    ----------
    model : FlowModel
        The flow.

    Returns
    -------
    float
        The step limit of the IMEX scheme.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> convective_step_limit(dl.von_karman(level=0, Re=100)) > 0.01
    True
    """
    return CONVECTIVE_CFL * shortest_edge(model) / max(_speed(model, model.w_full), np.finfo(float).tiny)


def _initial_rates(model, ctx: dict, v0: np.ndarray, conv: ConvectionEvaluator) -> tuple[np.ndarray, np.ndarray]:
    """``z'(0)`` on all velocity DOFs and the perturbation pressure ``p'(0)`` from ``M z' = A z + D p' − N(z)``.

    The boundary data are taken constant at ``t = 0``; zero for ``z(0) = 0``.
    """
    free, Df, n = ctx["free"], ctx["Df"], ctx["n"]
    if not np.any(v0):
        return np.zeros(v0.size), np.zeros(Df.shape[1])
    x = solve_once(sp.bmat([[ctx["M_rows"][:, free], -Df], [-Df.T, None]], format="csr"),
                   np.concatenate([ctx["A_rows"] @ v0 - conv(v0)[free], np.zeros(Df.shape[1])]), ctx["backend"],
                   what="the initial rates of the simulation")
    return model.full_velocity(x[:n]), x[n:]


@checked_arguments
def simulate(model, K=None, *, T: float = 40.0, dt: float | None = None, z0: np.ndarray | None = None,
             record_every: int | None = None, snapshot_times=(), checkpoint: str | Path | None = None,
             checkpoint_every: int = 500, progress: bool | None = None, backend: str = "auto",
             scheme: str = "semi-implicit", observe: Callable | None = None) -> SimulationResult:
    """Simulate the nonlinear flow from ``v(0) = w + z0`` with the feedback ``u = −K (v − w)``.

    Parameters
    ----------
    model : FlowModel
    K : ndarray (n_r, n_v) or compensator, optional
        State feedback on the free velocity DOFs (applied implicitly), or an output-feedback
        controller with ``reset()`` and ``step(y, u, dt) -> u`` (e.g.
        :class:`~descriptorlqr.compensator.LQGCompensator`), which sees only the measured
        ``y = C (v − w)`` and sets the control of the next step; ``None`` runs the
        uncontrolled flow.
    T : float
        End time.
    dt : float, optional
        Step size (default :data:`DEFAULT_STEP` of the scheme, 0.02 semi-implicit and 0.01 IMEX,
        times the setup's ``time_scale``: 0.005 and 0.0025 s for the DFG cylinder).
    z0 : ndarray, optional
        Initial perturbation at the free DOFs (default :func:`initial_perturbation`).
    record_every : int, optional
        Record outputs every that many steps (default: every ``0.05`` of the flow's time unit,
        at least every step; 5 steps for ``dt = 0.01`` on the vortex street).
    snapshot_times : iterable of float
        Times at which the velocity field is stored (``result.snapshots``; ParaView files:
        :func:`~descriptorlqr.flows.export.write_time_series`).
    checkpoint : path, optional
        ``.npz`` file for resumable checkpoints; an existing compatible checkpoint (same
        number of unknowns, ``dt`` and scheme) is resumed.
    checkpoint_every : int
        Steps between checkpoints.
    progress : bool, optional
        Progress bar (simulated time, ``‖y‖``): ``None`` (default) when standard error is a
        terminal or in a Jupyter kernel, ``True`` always, ``False`` never; a line per tenth of
        the run goes to ``logging`` (INFO) either way (:mod:`descriptorlqr.progress`).
    backend : {'auto', 'pardiso', 'superlu', 'petsc'}
        Sparse direct solver of the time-stepping matrices.
    scheme : {'semi-implicit', 'imex'}
        ``'semi-implicit'`` (default): the convection of the perturbation linearised about its
        extrapolation and implicit, solved by GMRES preconditioned with the factorised Oseen
        step (``dt`` limited by accuracy); ``'imex'``: the quadratic term explicit, one
        factorisation and one solve per step (``dt`` bounded by :func:`convective_step_limit`,
        a warning above it).  See the module docstring.
    observe : callable, optional
        ``observe(t, v, p, dvdt) -> 1-D array``, called at every recorded time with the total
        velocity ``v = w + z`` on all velocity DOFs, the total pressure ``p = χ + p'`` on all
        pressure DOFs (``model.steady.chi`` plus the perturbation pressure of the step, so that
        ``M v' + S v / Re + N(v) − D p = 0``) and the scheme's time derivative ``dvdt`` (the BDF
        difference; at ``t = 0`` the consistent ``v'(0)`` and ``p(0)`` of the semi-discrete
        equations with constant boundary data, which are ``0`` and ``χ`` for ``z0 = 0``).  The
        values go to ``result.observed`` (e.g. drag and lift from the momentum residual on the
        obstacle).

    Returns
    -------
    SimulationResult
        Outputs, controls, energy and observed values over time, the snapshots, and the run's
        parameters (``meta``: ``scheme``; ``gmres_iterations``, ``gmres_max_iterations``,
        ``refactorisations`` and ``exact_steps`` of the semi-implicit scheme).

    Raises
    ------
    ValueError
        If ``T`` or ``dt`` is not positive and finite, ``K`` has the wrong shape, ``scheme`` is
        not one of :data:`SCHEMES`, or ``observe`` is not callable.
    SimulationError
        If the state becomes non-finite; the message gives the time.

    Warns
    -----
    RuntimeWarning
        If the flow's Courant number ``dt · max|v| / h_min`` at a recorded time exceeds
        :data:`RESOLVED_COURANT` (a run that stays finite but no longer resolves its convection,
        e.g. a control that ran away; ``meta['max_courant']`` holds the largest), and for
        ``scheme='imex'`` above :func:`convective_step_limit`.

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> run = simulate(model, T=0.1, dt=0.01, snapshot_times=[0.1])
    >>> run.y.shape[1] == model.sys.C.shape[0], sorted(run.snapshots), run.meta["scheme"]
    (True, [0.1], 'semi-implicit')

    The hook records any function of the flow, here the pressure at one point:

    >>> run = simulate(model, T=0.1, dt=0.05, observe=lambda t, v, p, dvdt: p[:1])
    >>> run.observed.shape
    (3, 1)
    """
    # ValueError naming the argument for an unknown scheme, also when dt is given; the default step
    # is the scheme's in the flow's time unit
    scheme_step = default_step(scheme)
    dt = scheme_step * model.setup.time_scale if dt is None else dt
    if not (dt > 0 and T > 0 and np.isfinite(dt) and np.isfinite(T)):
        raise ValueError(f"T and dt must be positive and finite, got T={T}, dt={dt}")
    if observe is not None and not callable(observe):
        raise ValueError(f"observe must be callable observe(t, v, p, dvdt), got {type(observe).__name__}")
    implicit = scheme == "semi-implicit"
    if not implicit:
        limit = convective_step_limit(model)
        if dt > limit:
            warnings.warn(f"dt = {dt:g} exceeds the step that resolves the convection of the IMEX scheme on this "
                          f"mesh, about {limit:.3g} (Courant number {CONVECTIVE_CFL:g}): the scheme's damping changes "
                          "the flow; scheme='semi-implicit' has no such limit", RuntimeWarning, stacklevel=2)
    if record_every is None:
        record_every = max(1, int(round(0.05 * model.setup.time_scale / dt)))
    fe, free = model.fe, model.free
    npr = fe.pressure.N
    n = free.size
    controller = K if hasattr(K, "step") else None
    if controller is not None:
        controller.reset()
        K = None
    if K is not None:
        K = np.asarray(K, dtype=float)
        if K.shape != (model.sys.ninputs, n):
            raise ValueError(f"K must have shape {(model.sys.ninputs, n)}, got {K.shape}")
    M_all = fe.M.tocsr()
    D = fe.D.tocsr()
    conv = ConvectionEvaluator(fe.velocity)
    feed = model.feed  # (nv_all, n_r)
    nr = feed.shape[1]
    ctx = {"free": free, "n": n, "M_rows": M_all[free], "A_rows": model.A_free_rows, "D": D,
           "Df": D[free], "feed": feed, "K": K, "basis": fe.velocity, "backend": backend}
    bdf2 = _StepMatrix(1.5 / dt, ctx)
    start = _StepMatrix(1.0 / dt, ctx)
    M_rows = ctx["M_rows"]

    z0 = initial_perturbation(model) if z0 is None else np.asarray(z0, dtype=float)
    nsteps = int(round(T / dt))
    state = {"step": 0, "z": z0.copy(), "z_old": z0.copy(), "u": np.zeros(nr), "u_old": np.zeros(nr), "rec": [],
             "obs": []}
    resumed_guess = []
    if checkpoint is not None and Path(checkpoint).exists():
        with np.load(checkpoint) as ck:
            ck_scheme = str(ck["scheme"]) if "scheme" in ck.files else "imex"
            if int(ck["n"]) == n and float(ck["dt"]) == dt and ck_scheme == scheme:
                state = {"step": int(ck["step"]), "z": ck["z"], "z_old": ck["z_old"], "u": ck["u"],
                         "u_old": ck["u_old"], "rec": list(ck["rec"]),
                         "obs": list(ck["obs"]) if "obs" in ck.files else []}
                if "zref" in ck.files and ck["zref"].size:
                    bdf2.refactor(ck["zref"])
                resumed_guess = list(ck["guess"]) if "guess" in ck.files else []
                log.info("resuming from checkpoint %s at step %d", checkpoint, state["step"])
    snaps = {}
    snapshot_times = sorted(float(s) for s in snapshot_times)
    C = model.sys.C
    Mf = M_all[free][:, free]
    chi = model.steady.chi

    h_min = shortest_edge(model)
    resolution = {"max_courant": 0.0, "t": 0.0}  # the largest Courant number of the flow at the recorded times

    def record(step, z, u, p, dvdt):
        state["rec"].append(np.concatenate([[step * dt], C @ z, u, [0.5 * z @ (Mf @ z)]]))
        v = model.w_full + model.full_velocity(z, u)
        courant = dt * _speed(model, v) / h_min
        if courant > resolution["max_courant"]:
            resolution.update(max_courant=courant, t=step * dt)
        if observe is not None:
            values = np.atleast_1d(np.asarray(observe(step * dt, v, chi + p, dvdt), dtype=float))
            if values.ndim != 1:
                raise ValueError(f"observe must return a 1-D array, got shape {values.shape}")
            state["obs"].append(values)

    if state["step"] == 0:
        if observe is not None:
            dvdt0, p0 = _initial_rates(model, ctx, model.full_velocity(state["z"], state["u"]), conv)
            record(0, state["z"], state["u"], p0, dvdt0)
        else:
            record(0, state["z"], state["u"], None, None)
        if snapshot_times and abs(snapshot_times[0]) <= 0.5 * dt:
            snaps[snapshot_times[0]] = model.w_full + model.full_velocity(state["z"], state["u"])
    counts = {"gmres_iterations": 0, "gmres_max_iterations": 0, "refactorisations": 0, "exact_steps": 0}
    refactor_next = False
    cycle = [0, 0]  # BDF2 steps and GMRES iterations since the last factorisation
    solutions = resumed_guess  # the last two (z, p', u) of the semi-implicit steps: initial guess of GMRES
    t0 = time.perf_counter()
    z, z_old, u, u_old = state["z"], state["z_old"], state["u"], state["u_old"]
    with Progress(f"simulate level {model.level}, Re {model.Re:g}", nsteps, logger=log, show=progress) as report:
        report.update(state["step"])
        for step in range(state["step"] + 1, nsteps + 1):
            v_n = model.full_velocity(z, u)
            if step == 1:  # BDF1 start (its own factorisation, once)
                st, zstar, hist_term, v_o = start, v_n, M_rows @ v_n / dt, None
            else:
                v_o = model.full_velocity(z_old, u_old)
                st, zstar = bdf2, 2.0 * v_n - v_o
                hist_term = M_rows @ (2.0 * v_n - 0.5 * v_o) / dt
            if controller is not None:
                r_u = np.asarray(controller.step(C @ z, u, dt), dtype=float)  # measured output of the current state
            else:
                r_u = np.zeros(nr)  # no control, or state feedback (part of the step matrix)
            if implicit:
                if refactor_next and st is bdf2:
                    st.refactor(zstar)
                    counts["refactorisations"] += 1
                    cycle = [0, 0]
                    refactor_next = False
                frozen = FrozenConvection(conv, zstar)
                b = np.concatenate([hist_term, np.zeros(npr)])
                if controller is not None:
                    b -= st.boundary(r_u, frozen)
                guess = (2.0 * solutions[1] - solutions[0] if len(solutions) == 2 else
                         solutions[0] if solutions else None)
                x, its, ok = _fgmres(lambda y, st=st, frozen=frozen: st.apply(y, frozen), st.solve, b,
                                     GMRES_RTOL, GMRES_MAXITER, guess)
                if not ok:  # the preconditioner is too far off: factorise this step's matrix and solve exactly
                    st.refactor(zstar)
                    counts["refactorisations"] += 1
                    counts["exact_steps"] += 1
                    cycle = [0, 0] if st is bdf2 else cycle
                    x, more, ok = _fgmres(lambda y, st=st, frozen=frozen: st.apply(y, frozen), st.solve, b,
                                          GMRES_RTOL, GMRES_MAXITER)
                    its += more
                elif st is bdf2:
                    # refactorise when this step's iterations exceed the mean cost per step since the last
                    # factorisation (counted as FACTORISATION_COST iterations): minimises the mean cost per step
                    cycle = [cycle[0] + 1, cycle[1] + its]
                    refactor_next = its > max(REFACTOR_ITERATIONS, (FACTORISATION_COST + cycle[1]) / cycle[0])
                solutions = [*solutions[-1:], x]
                counts["gmres_iterations"] += its
                counts["gmres_max_iterations"] = max(counts["gmres_max_iterations"], its)
            else:
                b = np.concatenate([hist_term - conv(zstar)[free], np.zeros(npr)])
                if controller is not None:
                    b -= st.boundary(r_u, None)
                x = st.solve(b)
            znew, pnew = x[:n], x[n:]
            unew = -(K @ znew) if K is not None else r_u
            if not np.all(np.isfinite(znew)):
                raise SimulationError(f"the state became non-finite at t = {step * dt:.4g} (step {step}); "
                                      "reduce dt or the feedback gain")
            z_old, z, u_old, u = z, znew, u, unew
            if step % record_every == 0 or step == nsteps:
                dvdt = None
                if observe is not None:
                    v_new = model.full_velocity(z, u)
                    dvdt = (v_new - v_n) / dt if v_o is None else (1.5 * v_new - 2.0 * v_n + 0.5 * v_o) / dt
                record(step, z, u, pnew, dvdt)
            tnow = step * dt
            for ts in snapshot_times:
                if abs(tnow - ts) <= 0.5 * dt + 1e-12 and ts not in snaps:
                    snaps[ts] = model.w_full + model.full_velocity(z, u)
            report.update(step, t=f"{tnow:.2f}", y=f"{np.linalg.norm(C @ z):.2e}")
            if step % max(1, nsteps // 10) == 0:
                report.line(f"simulate: t = {tnow:.2f} of {T:g}, |y| = {np.linalg.norm(C @ z):.3e}, "
                            f"{time.perf_counter() - t0:.1f} s")
            if checkpoint is not None and step % checkpoint_every == 0:
                save_checkpoint(checkpoint, n=n, dt=dt, step=step, z=z, z_old=z_old, u=u, u_old=u_old,
                                rec=np.array(state["rec"]), obs=np.array(state["obs"]), scheme=scheme,
                                zref=bdf2.zref if bdf2.zref is not None else np.zeros(0),
                                guess=np.array(solutions).reshape(len(solutions), -1))
    rec = np.array(state["rec"])
    na = C.shape[0]
    observed = np.array(state["obs"]) if observe is not None else np.zeros((len(rec), 0))
    meta = {"Re": model.Re, "level": model.level, "dt": dt, "T": T, "wall_seconds": time.perf_counter() - t0,
            "K_norm": float(np.linalg.norm(K)) if K is not None else 0.0, "perturbation": "projected Gaussian bump",
            "controller": "state feedback" if K is not None else ("output feedback" if controller else "none"),
            "z0_norm": float(np.sqrt(z0 @ (Mf @ z0))), "scheme": scheme}
    if implicit:
        meta.update(counts)
    meta["max_courant"] = resolution["max_courant"]
    if resolution["max_courant"] > RESOLVED_COURANT:
        warnings.warn(f"the flow reached Courant number {resolution['max_courant']:.3g} (dt · max|v| / h_min) at "
                      f"t = {resolution['t']:.4g}, above {RESOLVED_COURANT:g}: dt = {dt:g} no longer resolves it "
                      "and the run is not a trustworthy flow; reduce dt (or the feedback gain if the control "
                      "ran away)", RuntimeWarning, stacklevel=2)
    return SimulationResult(rec[:, 0], rec[:, 1:1 + na], rec[:, 1 + na:1 + na + nr], rec[:, -1], snaps, meta,
                            observed)
