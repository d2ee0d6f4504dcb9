"""How large a step may be: the IMEX scheme's convective limit, and the Courant number a run reaches.

Both measure ``dt · max|v| / h_min`` with ``h_min`` the shortest mesh edge: of the steady flow
``w`` for the IMEX step limit, of the simulated flow ``v`` at the recorded times for the check
that a run still resolves its convection.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CONVECTIVE_CFL", "RESOLVED_COURANT", "shortest_edge", "convective_step_limit", "CourantMonitor"]

#: Courant number ``dt · max|w| / h_min`` up to which the IMEX scheme of
#: :func:`~descriptorlqr.flows.simulate.simulate` resolves the flow.  Above it the extrapolated
#: (explicit) convection need not blow up, but it damps what it does not resolve, down to removing
#: the shedding.  The semi-implicit scheme has no such limit.
CONVECTIVE_CFL = 2.0
#: Courant number ``dt · max|v| / h_min`` of the simulated flow ``v`` above which
#: :func:`~descriptorlqr.flows.simulate.simulate` warns that the run no longer resolves its
#: convection.  The semi-implicit scheme stays finite there but is no longer accurate, and a run
#: whose control ran away goes on as finite nonsense.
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



def max_speed(v: np.ndarray, components) -> float:
    """Largest nodal speed of a velocity vector ``v`` on all DOFs (``components``: the DOFs of ``x`` and ``y``)."""
    vx, vy = (v[c] for c in components)
    return float(np.max(np.hypot(vx, vy)))


def convective_step_limit(model) -> float:
    """Largest step that resolves the convection in the IMEX scheme: ``CFL · h_min / max |w|``.

    The step limit of ``scheme='imex'`` in :func:`~descriptorlqr.flows.simulate.simulate`.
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
    speed = max(max_speed(model.w_full, model.fe.components), np.finfo(float).tiny)
    return CONVECTIVE_CFL * shortest_edge(model) / speed



@dataclass
class CourantMonitor:
    """The largest Courant number ``dt · max|v| / h_min`` of a run's flow ``v`` at the times it is shown.

    Parameters
    ----------
    dt : float
        The step of the run.
    h_min : float
        The shortest mesh edge (:func:`shortest_edge`).
    components : sequence of ndarray
        The velocity DOFs of the ``x`` and the ``y`` component.
    """

    dt: float
    h_min: float
    components: tuple
    largest: float = 0.0  #: the largest Courant number seen
    t: float = 0.0  #: when it was seen

    @classmethod
    def of(cls, model, dt: float) -> CourantMonitor:
        """The monitor of a run of ``model`` with step ``dt``."""
        return cls(dt, shortest_edge(model), tuple(model.fe.components))

    def see(self, t: float, v: np.ndarray) -> None:
        """Take the Courant number of the total velocity ``v`` (all velocity DOFs) at time ``t``."""
        courant = self.dt * max_speed(v, self.components) / self.h_min
        if courant > self.largest:
            self.largest, self.t = courant, t

    def warning(self) -> str | None:
        """What to warn when the run's flow exceeded :data:`RESOLVED_COURANT` (``None``: it did not)."""
        if self.largest <= RESOLVED_COURANT:
            return None
        return (f"the flow reached Courant number {self.largest:.3g} (dt · max|v| / h_min) at t = {self.t:.4g}, "
                f"above {RESOLVED_COURANT:g}: dt = {self.dt:g} no longer resolves it and the run is not a "
                "trustworthy flow; reduce dt (or the feedback gain if the control ran away)")
