"""Nonlinear closed-loop Navier–Stokes simulation with boundary feedback (section 4.5).

The perturbation ``z = v − w`` of the steady flow obeys, on the model's Taylor–Hood mesh,

    M z' = A z + D p − N(z),   Dᵀ z = 0,   z = Σ uᵢ qᵢ on Γ_feed,i (zero on the other Dirichlet parts),

with ``A = −(S/Re + K(w) + R(w))`` and ``N(z) = ∫ (z·∇)z · φ`` — exactly the Navier–Stokes
equations (4.1) rewritten around ``w``.  Time stepping is BDF2 with the linear part implicit
and ``N`` extrapolated (``2zⁿ − zⁿ⁻¹``), so one constant saddle-point matrix is factorised once.
``N`` is explicit, so ``dt`` is bounded by a convective CFL condition on the perturbation:
``dt = 0.01`` is stable on levels 0-1 with fully developed shedding, ``dt = 0.02`` is not on
level 1; :func:`convective_step_limit` gives the bound of each mesh, and :func:`simulate` warns
above it.
The feedback ``u = −K z_free`` (``z_free`` the free velocity DOFs, i.e. ``u = −K (v − w)``,
exact for Riccati feedbacks since ``K Πᵀ = K``, see :mod:`descriptorlqr.flows.model`) is
applied implicitly: the response of a step to unit boundary data is precomputed, so each
step costs one solve and a 2x2 system.
"""

from __future__ import annotations

import json
import logging
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..equations.iteration import save_checkpoint
from ..linalg.backends import factorize
from ..progress import Progress
from ..validation import checked_arguments

__all__ = ["SimulationResult", "SimulationError", "simulate", "initial_perturbation", "ConvectionEvaluator",
           "convective_step_limit"]

log = logging.getLogger(__name__)


class SimulationError(RuntimeError):
    """The simulated state became non-finite (blow-up)."""


class ConvectionEvaluator:
    """Fast ``∫ (z·∇)z · φ_i`` for all test functions: basis values cached at quadrature points."""

    def __init__(self, basis):
        self.dofs = basis.element_dofs  # (nloc, nel)
        self.N = basis.N
        self.phi = np.array([np.asarray(b[0]) for b in basis.basis])  # (nloc, 2, nel, nq)
        self.dphi = np.array([b[0].grad for b in basis.basis])  # (nloc, 2, 2, nel, nq)
        self.dx = basis.dx  # (nel, nq)

    def __call__(self, z: np.ndarray) -> np.ndarray:
        ze = z[self.dofs]  # (nloc, nel)
        zq = np.einsum("je,jceq->ceq", ze, self.phi)
        gz = np.einsum("je,jcdeq->cdeq", ze, self.dphi)
        conv = np.einsum("cdeq,deq->ceq", gz, zq)
        local = np.einsum("ceq,jceq,eq->je", conv, self.phi, self.dx)
        return np.bincount(self.dofs.ravel(), weights=local.ravel(), minlength=self.N)


def initial_perturbation(model, amplitude: float = 1e-3, center=(1.5, 0.5), radius: float = 0.1) -> np.ndarray:
    """Divergence-free perturbation at the free DOFs: a projected Gaussian bump of vertical velocity.

    ``Πᵀ`` of ``amplitude · exp(−|x − center|² / radius²) e_y``; reproducible (no randomness).

    Parameters
    ----------
    model : VonKarmanModel
        The flow.
    amplitude : float
        Peak of the bump before the projection.
    center : tuple of float
        Its centre ``(x, y)`` (default in the wake, behind the obstacle).
    radius : float
        Its width.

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
        Step size, Reynolds number, wall time, perturbation, feedback norm, ...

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
        np.savez_compressed(path, t=self.t, y=self.y, u=self.u, energy=self.energy,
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
            If it lacks an array of a result (``t``, ``y``, ``u``, ``energy``, ``meta``).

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
            return cls(f["t"], f["y"], f["u"], f["energy"], snaps, json.loads(str(f["meta"])))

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


#: Courant number ``dt · max|w| / h_min`` up to which :func:`simulate` resolves the flow.  The
#: extrapolated (explicit) convection of the IMEX BDF2 scheme did not blow up in the runs
#: measured (level 1, Re 300, uncontrolled, T = 20: Courant numbers 2.7, 5.4, 11), but it damps
#: what it does not resolve: the shedding amplitude at T = 20 was 0.16, 0.12 and 0.05, and on
#: level 0 at dt = 0.25 (Courant 17) the perturbation decayed to 4e-7 instead of shedding.
CONVECTIVE_CFL = 2.0


def convective_step_limit(model) -> float:
    """Largest time step that resolves the convection in :func:`simulate`: ``CFL · h_min / max |w|``.

    ``h_min`` is the shortest mesh edge and ``w`` the steady velocity (:data:`CONVECTIVE_CFL`;
    levels 0 and 1: 0.030 and 0.015, so ``dt = 0.01`` is inside).  Larger steps give
    a flow whose shedding the scheme's damping has changed or removed.

    Parameters
    ----------
    model : VonKarmanModel
        The flow.

    Returns
    -------
    float
        The step limit.

    Raises
    ------
    None
        It only measures the mesh and the steady velocity.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> convective_step_limit(dl.von_karman(level=0, Re=100)) > 0.01
    True
    """
    mesh = model.fe.mesh
    edges = mesh.p[:, mesh.facets[0]] - mesh.p[:, mesh.facets[1]]
    h_min = float(np.min(np.hypot(edges[0], edges[1])))
    wx, wy = (model.w_full[c] for c in model.fe.components)
    speed = float(np.max(np.hypot(wx, wy)))
    return CONVECTIVE_CFL * h_min / max(speed, np.finfo(float).tiny)


@checked_arguments
def simulate(model, K=None, *, T: float = 40.0, dt: float = 0.01, z0: np.ndarray | None = None,
             record_every: int = 5, snapshot_times=(), checkpoint: str | Path | None = None,
             checkpoint_every: int = 500, progress: bool | None = None, backend: str = "auto") -> SimulationResult:
    """Simulate the nonlinear flow from ``v(0) = w + z0`` with the feedback ``u = −K (v − w)``.

    Parameters
    ----------
    model : VonKarmanModel
    K : ndarray (n_r, n_v) or compensator, optional
        State feedback on the free velocity DOFs (applied implicitly), or an output-feedback
        controller with ``reset()`` and ``step(y, u, dt) -> u`` (e.g.
        :class:`~descriptorlqr.compensator.LQGCompensator`), which sees only the measured
        ``y = C (v − w)`` and sets the control of the next step; ``None`` runs the
        uncontrolled flow.
    T, dt : float
        End time and step size.
    z0 : ndarray, optional
        Initial perturbation at the free DOFs (default :func:`initial_perturbation`).
    record_every : int
        Record outputs every that many steps.
    snapshot_times : iterable of float
        Times at which the velocity field is stored (``result.snapshots``; ParaView files:
        :func:`~descriptorlqr.flows.export.write_time_series`).
    checkpoint : path, optional
        ``.npz`` file for resumable checkpoints; an existing compatible checkpoint is resumed.
    checkpoint_every : int
        Steps between checkpoints.
    progress : bool, optional
        Progress bar (simulated time, ``‖y‖``): ``None`` (default) when standard error is a
        terminal or in a Jupyter kernel, ``True`` always, ``False`` never; a line per tenth of
        the run goes to ``logging`` (INFO) either way (:mod:`descriptorlqr.progress`).
    backend : {'auto', 'pardiso', 'superlu'}
        Sparse direct solver of the time-stepping matrices.

    Returns
    -------
    SimulationResult
        Outputs, controls and energy over time, the snapshots, and the run's parameters.

    Raises
    ------
    ValueError
        If ``T`` or ``dt`` is not positive and finite, or ``K`` has the wrong shape.
    SimulationError
        If the state becomes non-finite; the message gives the time.

    Examples
    --------
    >>> import numpy as np, descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> run = simulate(model, T=0.1, dt=0.01, snapshot_times=[0.1])
    >>> run.y.shape[1] == model.sys.C.shape[0], sorted(run.snapshots)
    (True, [0.1])
    """
    if not (dt > 0 and T > 0 and np.isfinite(dt) and np.isfinite(T)):
        raise ValueError(f"T and dt must be positive and finite, got T={T}, dt={dt}")
    limit = convective_step_limit(model)
    if dt > limit:
        warnings.warn(f"dt = {dt:g} exceeds the step that resolves the convection on this mesh, about {limit:.3g} "
                      f"(Courant number {CONVECTIVE_CFL:g}): the scheme's damping changes the flow", RuntimeWarning,
                      stacklevel=2)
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
    A_rows = model.A_free_rows  # assembled once by the model
    M_all = fe.M.tocsr()
    D = fe.D.tocsr()
    conv = ConvectionEvaluator(fe.velocity)
    feed = model.feed  # (nv_all, n_r)
    Mff, Aff, Df = M_all[free][:, free], model.sys.A, D[free]

    def stepper(c):
        """Factorisation of ``[[cM − A, −D], [−Dᵀ, 0]]`` and its response to unit boundary data."""
        fac = factorize(sp.bmat([[c * Mff - Aff, -Df], [-Df.T, None]], format="csr"), backend)
        rhs = np.vstack([-(c * M_all[free] @ feed) + A_rows @ feed, D.T @ feed])
        return fac, fac.solve(rhs)[:n]

    bdf2_fac, bdf2_Phi = stepper(1.5 / dt)
    start_fac, start_Phi = stepper(1.0 / dt)

    z0 = initial_perturbation(model) if z0 is None else np.asarray(z0, dtype=float)
    nsteps = int(round(T / dt))
    state = {"step": 0, "z": z0.copy(), "z_old": z0.copy(), "u": np.zeros(feed.shape[1]),
             "u_old": np.zeros(feed.shape[1]), "rec": []}
    if checkpoint is not None and Path(checkpoint).exists():
        with np.load(checkpoint) as ck:
            if int(ck["n"]) == n and float(ck["dt"]) == dt:
                state = {"step": int(ck["step"]), "z": ck["z"], "z_old": ck["z_old"], "u": ck["u"],
                         "u_old": ck["u_old"], "rec": list(ck["rec"])}
                log.info("resuming from checkpoint %s at step %d", checkpoint, state["step"])
    snaps = {}
    snapshot_times = sorted(float(s) for s in snapshot_times)
    C = model.sys.C
    Mf = M_all[free][:, free]

    def record(step, z, u):
        state["rec"].append(np.concatenate([[step * dt], C @ z, u, [0.5 * z @ (Mf @ z)]]))

    if state["step"] == 0:
        record(0, state["z"], state["u"])
        if snapshot_times and abs(snapshot_times[0]) <= 0.5 * dt:
            snaps[snapshot_times[0]] = model.w_full + model.full_velocity(state["z"], state["u"])
    t0 = time.perf_counter()
    z, z_old, u, u_old = state["z"], state["z_old"], state["u"], state["u_old"]
    with Progress(f"simulate level {model.level}, Re {model.Re:g}", nsteps, logger=log, show=progress) as report:
        report.update(state["step"])
        for step in range(state["step"] + 1, nsteps + 1):
            zf_full_n = model.full_velocity(z, u)
            if step == 1:  # BDF1 start (its own factorisation, once)
                fac, Phi1, zstar, hist_term = start_fac, start_Phi, zf_full_n, M_all[free] @ zf_full_n / dt
            else:
                zf_full_o = model.full_velocity(z_old, u_old)
                fac, Phi1 = bdf2_fac, bdf2_Phi
                zstar = 2.0 * zf_full_n - zf_full_o
                hist_term = M_all[free] @ (2.0 * zf_full_n - 0.5 * zf_full_o) / dt
            rhs = np.concatenate([hist_term - conv(zstar)[free], np.zeros(npr)])
            a = fac.solve(rhs)[:n]
            if K is not None:
                unew = -np.linalg.solve(np.eye(K.shape[0]) + K @ Phi1, K @ a)
            elif controller is not None:
                unew = controller.step(C @ z, u, dt)  # measured output of the current state
            else:
                unew = np.zeros(feed.shape[1])
            znew = a + Phi1 @ unew
            if not np.all(np.isfinite(znew)):
                raise SimulationError(f"the state became non-finite at t = {step * dt:.4g} (step {step}); "
                                      "reduce dt or the feedback gain")
            z_old, z, u_old, u = z, znew, u, unew
            if step % record_every == 0 or step == nsteps:
                record(step, z, u)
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
                                rec=np.array(state["rec"]))
    rec = np.array(state["rec"])
    na, nr = C.shape[0], feed.shape[1]
    meta = {"Re": model.Re, "level": model.level, "dt": dt, "T": T, "wall_seconds": time.perf_counter() - t0,
            "K_norm": float(np.linalg.norm(K)) if K is not None else 0.0, "perturbation": "projected Gaussian bump",
            "controller": "state feedback" if K is not None else ("output feedback" if controller else "none"),
            "z0_norm": float(np.sqrt(z0 @ (Mf @ z0)))}
    return SimulationResult(rec[:, 0], rec[:, 1:1 + na], rec[:, 1 + na:1 + na + nr], rec[:, -1], snaps, meta)
