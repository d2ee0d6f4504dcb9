"""Figures (matplotlib): spectra, convergence histories, outputs, flow snapshots.

Importing this module chooses no backend: the figures appear wherever the user's matplotlib
shows them (a notebook, a window, or nowhere on a headless machine, where matplotlib itself
falls back to Agg).  The command line (:mod:`descriptorlqr.cli`) selects Agg, since it only
writes files.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.colors
import matplotlib.pyplot as plt
import matplotlib.tri
import numpy as np

__all__ = ["plot_spectrum", "plot_newton", "plot_outputs", "plot_snapshots", "animate", "save", "vertical_velocity",
           "plot_characteristic_values", "FIG13_CMAP"]


def save(fig, path: str | Path) -> Path:
    """Save ``fig`` as PNG (creating folders) and close it.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or path
        The file (130 dpi, tight bounding box).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    OSError
        If the folder cannot be created or the file cannot be written.

    Examples
    --------
    >>> import tempfile
    >>> save(plot_spectrum({"open loop": [0.5, -1 + 2j, -1 - 2j]}), tempfile.mkdtemp() + "/spectrum.png").suffix
    '.png'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_spectrum(spectra: dict, title: str = "Finite eigenvalues near iR"):
    """Scatter plot of eigenvalue sets ``{label: eigenvalues}`` (Figure 2 style).

    The spectra are real matrices' spectra: each set is drawn with its complex conjugates (once),
    and the real axis always shows both sides of the imaginary axis, the stable and the unstable
    half-plane.

    Parameters
    ----------
    spectra : dict
        ``{label: eigenvalues}``, one marker per set.
    title : str
        Title of the axes.

    Returns
    -------
    matplotlib.figure.Figure
        The figure (not shown or closed: see :func:`save`).

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> sys = random_ode(20, unstable=[0.5], seed=0)
    >>> K = sys.stabilize()
    >>> fig = plot_spectrum({"closed loop": np.linalg.eigvals(sys.A.toarray() - sys.B @ K),
    ...                      "open loop": np.linalg.eigvals(sys.A.toarray())})
    >>> [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    ['closed loop', 'open loop', 'unstable half-plane']
    >>> fig = plot_spectrum({"open loop": [0.1 + 3j, -1.0]})  # drawn with the conjugate
    >>> sorted(float(y) for y in fig.axes[0].lines[0].get_ydata())
    [-3.0, 0.0, 3.0]
    """
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    markers = "os^vDxP*"
    reach = 0.0
    for k, (label, lam) in enumerate(spectra.items()):
        lam = np.asarray(lam, dtype=complex).ravel()
        lam = np.unique(np.round(np.concatenate([lam, lam.conj()]), 12))
        ax.plot(lam.real, lam.imag, markers[k % len(markers)], mfc="none", label=str(label))
        reach = max(reach, float(np.abs(lam.real).max(initial=0.0)))
    reach = 1.1 * reach or 1.0
    ax.set_xlim(min(ax.get_xlim()[0], -0.25 * reach), max(ax.get_xlim()[1], 0.25 * reach))
    ax.axvspan(0.0, ax.get_xlim()[1], color="tab:red", alpha=0.06, lw=0, label="unstable half-plane")
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_newton(histories: dict, title: str = "Newton–ADI convergence"):
    """Relative residual per Newton step and ADI steps per Newton step (Figures 6-7 style).

    Parameters
    ----------
    histories : dict
        ``{label: LQRHistory}`` (any method: RADI and dense runs have one step).
    title : str
        Title of the figure.

    Returns
    -------
    matplotlib.figure.Figure
        Two panels: residuals (log scale) and ADI steps (bars).

    Raises
    ------
    KeyError
        If a history's steps lack ``residual`` or ``adi_steps`` (not a solver's history).

    Examples
    --------
    >>> from descriptorlqr.equations.results import LQRHistory
    >>> steps = [{"residual": r, "adi_steps": a} for r, a in [(1e-2, 20), (1e-6, 34), (1e-11, 40)]]
    >>> len(plot_newton({"newton-adi": LQRHistory(method="newton-adi", steps=steps)}).axes)
    2
    """
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / max(len(histories), 1)
    for k, (label, hist) in enumerate(histories.items()):
        res = [s["residual"] for s in hist.steps]
        adi = [s["adi_steps"] for s in hist.steps]
        ax1.semilogy(np.arange(1, len(res) + 1), res, "o-", label=str(label))
        ax2.bar(np.arange(1, len(adi) + 1) + (k - (len(histories) - 1) / 2) * width, adi, width=width,
                label=str(label))
    ax1.set_xlabel("Newton step")
    ax1.set_ylabel("relative residual ‖R(X)‖₂ / ‖λCᵀC‖₂")
    ax1.grid(alpha=0.3, which="both")
    ax1.legend(fontsize=8)
    ax2.set_xlabel("Newton step")
    ax2.set_ylabel("ADI steps")
    ax2.grid(alpha=0.3, axis="y")
    fig.suptitle(title)
    return fig


#: Figure 13's colour convention: red = strongest downward, yellow = zero, white = strongest upward.
FIG13_CMAP = matplotlib.colors.LinearSegmentedColormap.from_list("fig13", ["#b00000", "#ff2000", "#ffd800", "#fffbe0",
                                                                           "#ffffff"])


def plot_outputs(results: dict, title: str = "Closed-loop outputs and controls"):
    """‖y(t)‖, one probe's y(t) and the controls u(t) for each run (log and linear panels).

    Parameters
    ----------
    results : dict
        ``{label: SimulationResult}``.
    title : str
        Title of the figure.

    Returns
    -------
    matplotlib.figure.Figure
        Three panels sharing the time axis.

    Examples
    --------
    >>> from descriptorlqr.flows.simulate import SimulationResult
    >>> t = np.linspace(0.0, 10.0, 101)
    >>> decay = np.exp(-0.5 * t)[:, None]
    >>> run = SimulationResult(t, decay * np.ones(7), -0.1 * decay * np.ones(2), np.zeros(101))
    >>> len(plot_outputs({"K": run}).axes)
    3
    """
    fig, axes = plt.subplots(3, 1, figsize=(9, 8.5), sharex=True)
    for label, r in results.items():
        ny = np.linalg.norm(r.y, axis=1)
        axes[0].semilogy(r.t, np.maximum(ny, 1e-16), label=label)
        axes[1].plot(r.t, r.y[:, r.y.shape[1] // 2], label=label)
        for i in range(r.u.shape[1] if np.any(r.u) else 0):
            axes[2].plot(r.t, r.u[:, i], ls="-" if i == 0 else "--", label=f"{label}: u{i + 1}")
    probes = next(iter(results.values())).y.shape[1] if results else 0
    axes[0].set_ylabel(f"‖y(t)‖₂ ({probes} probes)")
    axes[1].set_ylabel("y at the middle probe")
    axes[2].set_ylabel("controls u(t)")
    axes[2].set_xlabel("t")
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:  # no controls drawn without feedback
            ax.legend(fontsize=8, loc="upper right")
    fig.suptitle(title)
    return fig


def plot_characteristic_values(balancing, orders: dict | None = None, title: str = "LQG characteristic values"):
    """The LQG characteristic values ``γ_k`` and the error bound ``ε_r`` over the order, with the orders tried.

    Parameters
    ----------
    balancing : LQGBalancing
        The balancing of an LQG design (:attr:`LQGCompensator.balancing
        <descriptorlqr.compensator.LQGCompensator.balancing>`).
    orders : dict, optional
        ``{order: stable}``: the reduced orders tried, marked as accepted (loop stable) or refused.
    title : str
        Title of the axes.

    Returns
    -------
    matplotlib.figure.Figure
        One panel, logarithmic; the margin ``(1 + γ₁²)^{-1/2}`` as a horizontal line.

    Examples
    --------
    >>> from descriptorlqr.synthetic import random_ode
    >>> from descriptorlqr.compensator import lqg
    >>> comp = lqg(random_ode(20, unstable=[0.3], seed=0), lam=1.0, rv=0.1)
    >>> fig = plot_characteristic_values(comp.balancing, {3: False, 8: True})
    >>> [t.get_text() for t in fig.axes[0].get_legend().get_texts()][:2]
    ['γ_k', 'error bound ε_r']
    """
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    gamma = balancing.values
    k = np.arange(1, gamma.size + 1)
    tiny = np.finfo(float).tiny
    ax.semilogy(k, np.maximum(gamma, tiny), ".", label="γ_k")
    r = np.arange(0, gamma.size + 1)
    bounds = np.array([balancing.error_bound(i) for i in r])
    ax.semilogy(r[bounds > 0], bounds[bounds > 0], "-", label="error bound ε_r")
    ax.axhline(balancing.stability_margin, color="0.5", ls=":", label="margin (1 + γ₁²)^(-1/2)")
    for order, stable in (orders or {}).items():
        ax.semilogy([order], [max(balancing.error_bound(order), tiny)], "o" if stable else "x", ms=9,
                    mfc="none", color="tab:green" if stable else "tab:red",
                    label=f"order {order}: {'loop stable' if stable else 'refused (loop unstable)'}")
    ax.set_xlabel("k, or the reduced order r")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title)
    return fig


def vertical_velocity(model, v: np.ndarray) -> np.ndarray:
    """The vertical component of a velocity on all DOFs (a snapshot) at the mesh vertices.

    Parameters
    ----------
    model : FlowModel
        The flow whose mesh the velocity lives on.
    v : ndarray
        A velocity on all velocity DOFs (``model.w_full``, a ``SimulationResult`` snapshot).

    Returns
    -------
    ndarray
        Its vertical component at the mesh vertices (the values the snapshot figures draw).

    Raises
    ------
    IndexError
        If ``v`` is shorter than the model's velocity DOFs.

    Examples
    --------
    >>> import descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=60)
    >>> vertical_velocity(model, model.w_full).shape == (model.fe.mesh.p.shape[1],)
    True
    """
    return np.asarray(v)[model.fe.velocity.nodal_dofs[1]]


def _snapshot_axes(ax, model, values, vmax, label):
    mesh = model.fe.mesh
    tri = matplotlib.tri.Triangulation(mesh.p[0], mesh.p[1], mesh.t.T)
    im = ax.tripcolor(tri, values, shading="gouraud", cmap=FIG13_CMAP, vmin=-vmax, vmax=vmax)
    (x0, y0), (x1, y1) = mesh.p.min(axis=1), mesh.p.max(axis=1)
    for k in range(1, 5):  # the grid of Figure 13: fifths of the domain's bounding box
        ax.axvline(x0 + k * (x1 - x0) / 5, color="k", lw=0.4, alpha=0.6)
        ax.axhline(y0 + k * (y1 - y0) / 5, color="k", lw=0.4, alpha=0.6)
    ax.plot(model.probes[:, 0], model.probes[:, 1], "k.", ms=3)
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_title(label, fontsize=9)
    ax.set_xticks([])
    ax.set_yticks([])
    return im


def plot_snapshots(model, results: dict, time: float, vmax: float | None = None):
    """Vertical velocity at ``time`` for each run, stacked (Figure 13 layout and colours).

    Parameters
    ----------
    model : FlowModel
        The flow whose mesh the snapshots live on.
    results : dict
        ``{label: SimulationResult}``; runs without a snapshot at ``time`` are left out.
    time : float
        A snapshot time of the runs (``snapshot_times`` of the simulation).
    vmax : float, optional
        Colour range ``[−vmax, vmax]`` (default: the largest magnitude shown).

    Returns
    -------
    matplotlib.figure.Figure
        One panel per run, with a common colour bar.

    Raises
    ------
    ValueError
        If no run has a snapshot at ``time``.

    Examples
    --------
    Not run by the doctests (a model and a run take some seconds):

    >>> import descriptorlqr as dl
    >>> from descriptorlqr.flows.simulate import simulate
    >>> model = dl.von_karman(level=0, Re=100)  # doctest: +SKIP
    >>> run = simulate(model, T=1.0, snapshot_times=[1.0])  # doctest: +SKIP
    >>> len(plot_snapshots(model, {"no feedback": run}, 1.0).axes)  # doctest: +SKIP
    2
    """
    fields = {k: vertical_velocity(model, r.snapshots[time]) for k, r in results.items() if time in r.snapshots}
    if vmax is None:
        vmax = max(np.abs(v).max() for v in fields.values())
    fig, axes = plt.subplots(len(fields), 1, figsize=(9, 2.1 * len(fields)), squeeze=False)
    for ax, (label, vals) in zip(axes[:, 0], fields.items(), strict=True):
        im = _snapshot_axes(ax, model, vals, vmax, f"{label}, t = {time:g}")
    fig.colorbar(im, ax=axes[:, 0].tolist(), shrink=0.8, label="vertical velocity")
    return fig


def animate(model, result, path: str | Path, vmax: float | None = None, fps: int = 8) -> Path:
    """GIF of the vertical velocity over the stored snapshot times of one run.

    Parameters
    ----------
    model : FlowModel
        The flow whose mesh the snapshots live on.
    result : SimulationResult
        A run with snapshots (one frame each, in time order).
    path : str or path
        The GIF file (folders are created).
    vmax : float, optional
        Colour range ``[−vmax, vmax]`` (default: the largest magnitude of the snapshots).
    fps : int
        Frames per second.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ValueError
        If the run has no snapshots.
    OSError
        If the folder cannot be created or the file cannot be written.

    Examples
    --------
    Not run by the doctests (a model and a run take some seconds):

    >>> import tempfile
    >>> import descriptorlqr as dl
    >>> from descriptorlqr.flows.simulate import simulate
    >>> model = dl.von_karman(level=0, Re=100)  # doctest: +SKIP
    >>> run = simulate(model, T=1.0, snapshot_times=[0.25, 0.5, 0.75, 1.0])  # doctest: +SKIP
    >>> animate(model, run, tempfile.mkdtemp() + "/run.gif").suffix  # doctest: +SKIP
    '.gif'
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    times = sorted(result.snapshots)
    frames = [vertical_velocity(model, result.snapshots[t]) for t in times]
    if vmax is None:
        vmax = max(np.abs(f).max() for f in frames)
    fig, ax = plt.subplots(figsize=(9, 2.2))

    def frame(i):
        ax.clear()
        _snapshot_axes(ax, model, frames[i], vmax, f"t = {times[i]:.1f}")

    anim = FuncAnimation(fig, frame, frames=len(times))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    anim.save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
