"""The section 4.5 experiment: uncontrolled, K0-only and Riccati-feedback runs of the nonlinear flow."""

from __future__ import annotations

import numpy as np

from .flows.simulate import SimulationResult, initial_perturbation, simulate

__all__ = ["run_closed_loop_experiment", "shedding_frequency", "decay_rate"]

#: Fewest samples in the window from which :func:`shedding_frequency` reads a frequency.
MIN_FREQUENCY_SAMPLES = 4


def shedding_frequency(result: SimulationResult, probe: int = 3, window: float = 0.5) -> float:
    """Angular frequency of the output oscillation over the last ``window`` fraction of the run.

    Estimated from the FFT peak of ``y_probe(t)`` refined by parabolic interpolation; NaN when the
    window holds fewer than :data:`MIN_FREQUENCY_SAMPLES` samples (a run too short to tell).
    """
    t, y = result.t, result.y[:, probe]
    sel = t >= t[0] + (1 - window) * (t[-1] - t[0])
    if sel.sum() < MIN_FREQUENCY_SAMPLES:
        return float("nan")
    t, y = t[sel], y[sel] - y[sel].mean()
    dt = t[1] - t[0]
    n = 8 * len(y)
    spec = np.abs(np.fft.rfft(y * np.hanning(len(y)), n))
    k = int(np.argmax(spec[1:]) + 1)
    if 1 <= k < len(spec) - 1:
        a, b, c = np.log(spec[k - 1:k + 2] + np.finfo(float).tiny)
        if a - 2 * b + c != 0:
            k = k + 0.5 * (a - c) / (a - 2 * b + c)
    return float(2 * np.pi * k / (n * dt))


def decay_rate(result: SimulationResult, start_fraction: float = 0.3) -> float:
    """Exponential decay rate of ``‖y(t)‖`` fitted after ``start_fraction`` of the run (positive = decay)."""
    ny = np.linalg.norm(result.y, axis=1)
    sel = (result.t >= start_fraction * result.t[-1]) & (ny > np.finfo(float).tiny)
    sel &= ny > 1e-14 * ny.max()
    if sel.sum() < 3:
        return float("inf")
    slope = np.polyfit(result.t[sel], np.log(ny[sel]), 1)[0]
    return float(-slope)


def run_closed_loop_experiment(model, feedbacks: dict, *, T: float = 40.0, dt: float = 0.01,
                               amplitude: float = 1e-3, snapshot_times=(25.0,), progress: bool = False,
                               out_dir=None) -> dict:
    """Run the nonlinear flow once per feedback (``{'no feedback': None, 'K0': K0, 'K': K}``).

    All runs start from ``v(0) = w + z0`` with the same :func:`initial_perturbation` of the
    given amplitude.  Returns ``{label: SimulationResult}``; with ``out_dir`` each is saved as
    ``<label>.npz``.
    """
    z0 = initial_perturbation(model, amplitude=amplitude)
    results = {}
    for label, K in feedbacks.items():
        if progress:
            print(f"  simulating '{label}' to T={T:g} (dt={dt:g})", flush=True)
        res = simulate(model, K, T=T, dt=dt, z0=z0, snapshot_times=snapshot_times, progress=progress)
        res.meta["amplitude"] = amplitude
        results[label] = res
        if out_dir is not None:
            res.save(f"{out_dir}/{label.replace(' ', '_')}.npz")
    return results
