"""Whether a run's step resolves its dynamics: the BDF2 local error estimated from third differences.

BDF2's local error is ``(2/9) dt³ z'''`` to leading order, and the third difference
``Δ³zⁿ⁺¹ = zⁿ⁺¹ − 3zⁿ + 3zⁿ⁻¹ − zⁿ⁻²`` of the computed states is ``dt³ z'''`` to the same order,
so ``(2/9) ‖Δ³z‖ / ‖z‖`` estimates the relative error each step makes.  For an oscillation
``e^{iωt}`` it is ``(2/9) (2 sin(ω dt / 2))³`` (``(2/9) |λ dt|³`` for any mode ``e^{λt}`` with
``|λ dt|`` small); :class:`StepResolution` turns the run's estimate back into the number of
steps per period ``2π / (ω dt)`` of the dynamics that carry the perturbation, and
:func:`~descriptorlqr.flows.simulate.simulate` warns below :data:`RESOLVED_STEPS_PER_PERIOD`.

The estimate is amplitude-weighted over the run, ``Σ ‖Δ³z‖ / Σ ‖z‖`` (energy norms), so the few
steps of the start-up transient and the round-off of a perturbation that has decayed to nothing
do not decide it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["RESOLVED_STEPS_PER_PERIOD", "BDF2_ERROR_CONSTANT", "FIRST_STEP", "MIN_SAMPLES", "StepResolution"]

#: Steps per period of the perturbation's dynamics below which
#: :func:`~descriptorlqr.flows.simulate.simulate` warns that ``dt`` does not resolve the flow.
#: Per step of ``θ = 2π / P`` BDF2 shifts a frequency by about ``(2/9) θ²`` (relative) and damps
#: by about ``θ⁴ / 4``: at 20 steps per period 2 % and 0.6 % per period; on the vortex street
#: at level 0, Re 300, 16 steps per period already turn the slowly growing shedding into a
#: decaying one (``docs/benchmarks.md``, "Time stepping").
RESOLVED_STEPS_PER_PERIOD = 20.0
#: The leading error constant of BDF2: local error ``(2/9) dt³ z'''``.
BDF2_ERROR_CONSTANT = 2.0 / 9.0
#: The first step whose state the estimate takes: the initial state and the BDF1 start are left
#: out (their third differences measure the start-up, not the step's resolution of the flow).
FIRST_STEP = 2
#: Third differences a run needs before its estimate may warn (a run of a few steps claims no dynamics).
MIN_SAMPLES = 10


@dataclass
class StepResolution:
    """The amplitude-weighted BDF2 local error of a run, from the third differences of its states.

    Parameters
    ----------
    norm : callable
        ``norm(z) -> float``, the norm of a perturbation (the energy norm of the run).
    error_sum, size_sum : float
        ``Σ (2/9) ‖Δ³z‖`` and ``Σ ‖z‖`` over the steps seen (a resumed run starts from its checkpoint's).
    samples : int
        How many third differences the sums hold.

    Examples
    --------
    A sampled oscillation ``cos(ω t)`` with 20 steps per period:

    >>> res = StepResolution(lambda z: float(np.linalg.norm(z)))
    >>> for t in np.arange(200) * (2 * np.pi / 20):
    ...     res.see(np.array([np.cos(t), np.sin(t)]))
    >>> round(res.steps_per_period(), 6)
    20.0
    """

    norm: object
    error_sum: float = 0.0
    size_sum: float = 0.0
    samples: int = 0
    _last: list = field(default_factory=list, repr=False)

    def see(self, z: np.ndarray) -> None:
        """Take the state of the next step."""
        self._last = [*self._last[-3:], z]
        if len(self._last) == 4:
            z3, z2, z1, z0 = self._last
            self.error_sum += BDF2_ERROR_CONSTANT * self.norm(z0 - 3.0 * z1 + 3.0 * z2 - z3)
            self.size_sum += self.norm(z0)
            self.samples += 1

    def older_state(self) -> np.ndarray:
        """The state before the last two (empty before three were seen): with them it resumes the estimate."""
        return self._last[-3] if len(self._last) >= 3 else np.zeros(0)

    def local_error(self) -> float:
        """The estimated relative local error per step (``nan`` before four states were seen)."""
        if self.samples == 0:
            return float("nan")
        return self.error_sum / self.size_sum if self.size_sum > 0.0 else 0.0

    def steps_per_period(self) -> float:
        """Steps per period ``2π / |λ dt|`` of the dynamics that make the local error (``inf``: none)."""
        error = self.local_error()
        if not error > 0.0:
            return float("inf") if error == 0.0 else float("nan")
        # ‖Δ³ e^{iθn}‖ = (2 sin(θ/2))³ ‖e^{iθn}‖: θ from the sampled oscillation (at most π, 2 steps per period)
        theta = 2.0 * np.arcsin(min(1.0, 0.5 * np.cbrt(error / BDF2_ERROR_CONSTANT)))
        return float(2.0 * np.pi / theta)

    def warning(self, dt: float) -> str | None:
        """What to warn when the run has fewer than :data:`RESOLVED_STEPS_PER_PERIOD` steps per period.

        ``None`` also before :data:`MIN_SAMPLES` third differences.
        """
        steps = self.steps_per_period()
        if self.samples < MIN_SAMPLES or not steps < RESOLVED_STEPS_PER_PERIOD:
            return None
        theta = 2.0 * np.pi / steps
        return (f"dt = {dt:g} does not resolve the flow's dynamics: about {steps:.3g} steps per period (BDF2 local "
                f"error estimate {self.local_error():.2g} per step, from the third differences of the states), "
                f"fewer than {RESOLVED_STEPS_PER_PERIOD:g}; BDF2 shifts the frequencies by about "
                f"{2.0 / 9.0 * theta ** 2:.0%} and changes growth rates by about {theta ** 4 / 4.0 / dt:.2g} per "
                "time unit: reduce dt")
