"""Checkpoints of a simulation: the state of a run written every ``checkpoint_every`` steps, and read back to resume it.

A checkpoint holds the last two states (``z``, ``u`` and ``z_old``, ``u_old``), what was recorded
(``rec``, ``obs``), the reference velocity of the BDF2 factorisation (``zref``, empty for ``w``
alone), the semi-implicit scheme's initial guesses (``guess``) and the step-resolution estimate
(``resolution``, the state before the last two ``z_older``), with the run's number of
unknowns ``n``, ``dt``, ``scheme`` and a fingerprint of the model and the feedback: a run
resumes only a checkpoint of its own kind, and refuses another one by name.  The files
go through :mod:`descriptorlqr.checkpoint` (atomic writes, checked reads).
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...checkpoint import read_checkpoint, save_checkpoint
from ...errors import ControlArgument
from .recorder import Recorder
from .steppers import BDFStepper, FlowState

__all__ = ["SavedRun", "read_run", "run_fingerprint", "Checkpoints"]

log = logging.getLogger(__package__)


@dataclass(frozen=True)
class SavedRun:
    """A run as a checkpoint left it.

    Parameters
    ----------
    now, before : FlowState
        The last two states.
    rows, observations : list
        What the run had recorded.
    zref : ndarray or None
        The velocity about which its BDF2 step matrix was factorised (``None``: ``w`` alone).
    guesses : list
        The semi-implicit scheme's last solutions (its GMRES initial guesses).
    resolution : tuple
        The run's :class:`~descriptorlqr.flows.simulate.accuracy.StepResolution` sums.
    older : ndarray
        The state before ``before`` (empty if the run had not got that far), for the estimate.
    """

    now: FlowState
    before: FlowState
    rows: list
    observations: list
    zref: np.ndarray | None
    guesses: list
    resolution: tuple = (0.0, 0.0, 0)
    older: np.ndarray = field(default_factory=lambda: np.zeros(0))


def run_fingerprint(model, K, controller) -> str:
    """A SHA-256 of what a run's states depend on besides ``dt`` and the scheme: the model and the feedback.

    The model's system (its matrices: the mesh, the steady state and ``Re`` through the
    linearisation), ``Re`` and the level, and the state feedback ``K`` (none, or its entries);
    an output-feedback controller is not resumed at all (its state is not saved).

    Example
    -------
    >>> from types import SimpleNamespace
    >>> from descriptorlqr.synthetic import random_ode
    >>> model = SimpleNamespace(sys=random_ode(4, seed=0), Re=100.0, level=0)
    >>> run_fingerprint(model, None, None) == run_fingerprint(model, np.zeros((2, 4)), None)
    False
    """
    digest = hashlib.sha256(model.sys.fingerprint().encode())
    digest.update(repr((float(model.Re), model.level, type(controller).__name__)).encode())
    digest.update(b"no feedback" if K is None else np.ascontiguousarray(K, dtype=float).tobytes())
    return digest.hexdigest()


def read_run(path: str | Path | None, n: int, dt: float, scheme: str, fingerprint: str) -> SavedRun | None:
    """The run saved in ``path``: ``None`` without a file, else a run of ``n`` unknowns, step ``dt``, ``scheme``.

    Raises
    ------
    ControlArgument
        If ``path`` exists but is not a readable checkpoint (:func:`~descriptorlqr.checkpoint.read_checkpoint`),
        or was written by another run: other unknowns, step, scheme, model or feedback
        (``fingerprint``, :func:`run_fingerprint`), or by a version that recorded no fingerprint.
    """
    if path is None or not Path(path).exists():
        return None
    ck = read_checkpoint(path)
    saved_scheme = str(ck["scheme"]) if "scheme" in ck else "imex"  # a checkpoint that names no scheme is IMEX's
    saved = str(ck["fingerprint"]) if "fingerprint" in ck else None
    differs = [what for what, mine, theirs in (("unknowns", n, int(ck["n"])), ("dt", dt, float(ck["dt"])),
                                               ("scheme", scheme, saved_scheme)) if mine != theirs]
    if saved != fingerprint:
        differs.append("model or feedback (Re, mesh, K)" if saved is not None else "fingerprint (an older file)")
    if differs:
        raise ControlArgument(f"checkpoint {path} was written by another run (its {', '.join(differs)} differ from "
                              f"this one's): it is not resumed; remove it or give another path")
    step = int(ck["step"])
    log.info("resuming from checkpoint %s at step %d", path, step)
    zref = ck["zref"] if "zref" in ck and ck["zref"].size else None
    return SavedRun(now=FlowState(step, ck["z"], ck["u"]), before=FlowState(step - 1, ck["z_old"], ck["u_old"]),
                    rows=list(ck["rec"]), observations=list(ck["obs"]) if "obs" in ck else [], zref=zref,
                    guesses=list(ck["guess"]) if "guess" in ck else [],
                    resolution=tuple(ck["resolution"].tolist()) if "resolution" in ck else (0.0, 0.0, 0),
                    older=ck["z_older"] if "z_older" in ck else np.zeros(0))


@dataclass(frozen=True)
class Checkpoints:
    """Where and how often a run writes its checkpoint.

    Parameters
    ----------
    path : path or None
        The ``.npz`` file (``None``: no checkpoints).
    every : int
        Steps between checkpoints.
    scheme : str
        The run's scheme, recorded so that only a run of the same scheme resumes it.
    fingerprint : str
        :func:`run_fingerprint` of the run, recorded so that only the same model and feedback resume it.
    """

    path: str | Path | None
    every: int
    scheme: str
    fingerprint: str = ""

    def due(self, step: int) -> bool:
        """Whether the run writes its checkpoint after ``step``."""
        return self.path is not None and step % self.every == 0

    def save(self, now: FlowState, before: FlowState, recorder: Recorder, stepper: BDFStepper) -> None:
        """Write the run at ``now`` (after ``before``)."""
        zref, guesses = stepper.bdf2.zref, stepper.guesses
        save_checkpoint(self.path, n=now.z.size, dt=recorder.dt, step=now.step, z=now.z, z_old=before.z, u=now.u,
                        u_old=before.u, rec=np.array(recorder.rows), obs=np.array(recorder.observations),
                        scheme=self.scheme, fingerprint=self.fingerprint,
                        resolution=np.array([recorder.resolution.error_sum, recorder.resolution.size_sum,
                                             recorder.resolution.samples]),
                        z_older=recorder.resolution.older_state(),
                        zref=zref if zref is not None else np.zeros(0),
                        guess=np.array(guesses).reshape(len(guesses), -1) if guesses else np.zeros((0, now.z.size)))
