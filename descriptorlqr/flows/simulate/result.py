"""What a run of :func:`~descriptorlqr.flows.simulate.simulate` returns, and the error of a run that blew up."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["SimulationResult", "SimulationError"]


class SimulationError(RuntimeError):
    """The simulated state became non-finite (blow-up)."""


@dataclass
class SimulationResult:
    """Recorded closed-loop trajectory, as :func:`~descriptorlqr.flows.simulate.simulate` returns it.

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
        What the ``observe`` hook of :func:`~descriptorlqr.flows.simulate.simulate` returned at each
        output time (default ``(nt, 0)``: no hook).

    Examples
    --------
    A result made by hand (a run of :func:`~descriptorlqr.flows.simulate.simulate` takes seconds even on
    level 0):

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
            without ``observed`` loads with none).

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

