"""What the iterative drivers share: remaining-time estimates, checkpoints, the stall rule, a memory guard.

Their progress goes through :class:`descriptorlqr.progress.Progress`; checkpoint files are
written and read by :mod:`descriptorlqr.checkpoint`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..checkpoint import read_checkpoint
from ..errors import ControlArgument, ConvergenceError
from ..linalg.memory import available_memory

__all__ = ["remaining_steps", "load_checkpoint", "StallGuard", "FactorMemoryGuard",
           "FactorOutgrewMemory", "FACTOR_MEMORY_SHARE", "AUTO_FACTOR_SHARE", "CERTIFICATE_WORKSPACE"]

#: With ``factor=True`` RADI and the ADI of each Newton step stop (``ConvergenceError``) once
#: their factor holds more than this share of the memory available when they started: the
#: factor grows by a block per step, and the certificate needs several arrays of its rank
#: (:data:`CERTIFICATE_WORKSPACE`): a run stops with its history instead of being killed for memory.
FACTOR_MEMORY_SHARE = 0.4
#: With ``factor='auto'`` (RADI's default) the factor is given up for the sketch estimate already
#: when it and the factored certificate's arrays (:data:`CERTIFICATE_WORKSPACE` times the factor
#: at most) would pass this share: with the factorisation cache (a quarter of the machine's
#: memory, at most a third of the available, ``linalg.memory.default_memory_budget``) about half
#: the memory available at the start stays free on an otherwise idle machine
#: (``docs/benchmarks.md``, "Memory").
AUTO_FACTOR_SHARE = 0.25
#: Arrays of the size of the M-orthonormal basis ``Q`` (``n × rank``, never larger than the factor)
#: that the factored certificate holds at once after compressing the factor (``M Q``, ``F̂ Q`` and
#: its solve, the new directions and their mass products), as measured with ``tracemalloc``
#: (``docs/benchmarks.md``, "Memory").
CERTIFICATE_WORKSPACE = 8


def remaining_steps(residuals: list[float], tol: float, seconds: float) -> str:
    """Rough estimate of the Newton steps still needed, from the observed order of convergence."""
    if len(residuals) < 2 or not 0 < residuals[-1] < min(1.0, residuals[-2]) or residuals[-1] <= tol:
        return ""
    r0, r1 = np.log(residuals[-2]), np.log(residuals[-1])
    if not r1 < r0:  # two residuals too close to tell a rate
        return ""
    order = r1 / r0 if r0 < 0 else 1.0
    if order > 1.1:  # superlinear: r_{m+1} ≈ r_m^order
        steps = np.log(np.log(tol) / r1) / np.log(order)
    else:  # linear: r_{m+1} ≈ (r_m / r_{m-1}) r_m
        steps = np.log(tol / residuals[-1]) / (r1 - r0)
    steps = max(1, int(np.ceil(steps)))
    return f", ~{steps} more step{'s' * (steps > 1)}, ~{steps * seconds:.0f} s at this step's cost"


def load_checkpoint(path, sys, lam, kind: str, fingerprint: str):
    """The arrays of a checkpoint of this ``kind`` written for ``sys`` and ``lam``, or ``None``.

    ``fingerprint`` is that of the system the run solves (:meth:`~descriptorlqr.system.DescriptorSystem.fingerprint`:
    its matrices with the weights in its inputs and outputs); a checkpoint of another one, or of
    none (an older file), is refused by name.
    """
    if path is None or not Path(path).exists():
        return None
    data = read_checkpoint(path)
    K = data.get("K")
    if str(data.get("kind")) != kind or K is None or K.shape != (sys.ninputs, sys.n_v) \
            or float(data["lam"]) != float(lam):
        raise ControlArgument(f"checkpoint {path} does not fit this system / lam / method (kind "
                              f"{str(data.get('kind'))!r}, K shape {None if K is None else K.shape}, "
                              f"lam {data.get('lam')}); expected a {kind!r} checkpoint")
    saved = str(data["fingerprint"]) if "fingerprint" in data else None
    if saved != fingerprint:
        what = "names no system (written by an older version)" if saved is None else \
            f"was written for another system or weight (fingerprint {saved[:12]}…, this one {fingerprint[:12]}…)"
        raise ControlArgument(f"checkpoint {path} {what}: it is not resumed; remove it or give another path")
    return data


@dataclass
class StallGuard:
    """The stall rule of the ADI and RADI iterations: no progress on a reference value for ``window`` steps.

    A value below ``factor`` times the reference becomes the new reference; the iteration has
    stalled when ``window`` steps pass without one.  LR-ADI asks its residual to halve
    (``factor = 0.5``), RADI to improve on its best (``factor = 1``).

    Example
    -------
    >>> guard = StallGuard(window=2, factor=0.5, reference=1.0)
    >>> [guard.stalled(step, r) for step, r in enumerate([0.4, 0.3, 0.25], start=1)]
    [False, False, True]
    """

    window: int
    factor: float = 1.0
    reference: float = np.inf
    reference_step: int = 0

    def stalled(self, step: int, value: float) -> bool:
        """Record ``value`` at ``step``; true if the iteration has stalled."""
        if value < self.factor * self.reference:
            self.reference, self.reference_step = value, step
            return False
        return step - self.reference_step >= self.window


class FactorOutgrewMemory(ConvergenceError):
    """Raised by :class:`FactorMemoryGuard`; the drivers re-raise it as a ``ConvergenceError`` with their history."""


class FactorMemoryGuard:
    """Bytes of a growing low-rank factor, against :data:`FACTOR_MEMORY_SHARE` of the memory available at the start.

    ``what`` names the iteration in the error.  With ``keep=False`` (no factor kept) it never raises;
    with ``auto`` (a run that goes on without the factor when it is full) the factor counts with
    the certificate's arrays (:data:`CERTIFICATE_WORKSPACE`) against :data:`AUTO_FACTOR_SHARE`.

    Example
    -------
    >>> guard = FactorMemoryGuard("RADI", keep=True)
    >>> guard.add(np.zeros((10, 2)), steps=1)   # 160 bytes: far below the limit
    160
    """

    def __init__(self, what: str, *, keep: bool, held: int = 0, auto: bool = False):
        self.what, self.held = what, int(held)
        self.share = AUTO_FACTOR_SHARE if auto else FACTOR_MEMORY_SHARE
        self.weight = 1 + CERTIFICATE_WORKSPACE if auto else 1  # bytes counted per byte of the factor
        self.limit = self.share * available_memory() if keep else np.inf

    def add(self, block: np.ndarray, steps: int) -> int:
        """Count ``block``; raise :class:`FactorOutgrewMemory` past the limit.  Bytes held."""
        self.held += block.nbytes
        if self.weight * self.held > self.limit:
            raise FactorOutgrewMemory(f"{self.what} stopped after {steps} steps: its factor holds "
                                      f"{self.held / 2**30:.2f} GiB, more than {self.share:.0%} of the memory "
                                      "available at its start; pass factor=False to keep only K (the certificate is "
                                      "then the sketch estimate)")
        return self.held
