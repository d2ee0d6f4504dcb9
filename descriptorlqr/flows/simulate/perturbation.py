"""The default initial condition of a simulation: a reproducible divergence-free bump in the wake."""

from __future__ import annotations

import numpy as np

__all__ = ["initial_perturbation"]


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

