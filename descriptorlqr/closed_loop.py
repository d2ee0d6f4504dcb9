"""The section 4.5 experiment: uncontrolled, K0-only and Riccati-feedback runs of the nonlinear flow."""

from __future__ import annotations

import numpy as np

from .flows.schemes import default_step
from .flows.simulate import SimulationResult, initial_perturbation, simulate

__all__ = ["run_closed_loop_experiment", "shedding_frequency", "decay_rate"]

#: Fewest samples in the window from which :func:`shedding_frequency` reads a frequency.
MIN_FREQUENCY_SAMPLES = 4


def shedding_frequency(result: SimulationResult, probe: int = 3, window: float = 0.5) -> float:
    """Angular frequency of the output oscillation over the last ``window`` fraction of the run.

    Estimated from the FFT peak of ``y_probe(t)`` refined by parabolic interpolation; NaN when the
    window holds fewer than :data:`MIN_FREQUENCY_SAMPLES` samples (a run too short to tell).

    Parameters
    ----------
    result : SimulationResult
        A run (equispaced output times).
    probe : int
        The output whose oscillation is measured.
    window : float
        Fraction of the run, at its end, that is analysed.

    Returns
    -------
    float
        Angular frequency ``ω`` (``y ~ sin(ω t)``), or NaN.

    Raises
    ------
    IndexError
        If ``probe`` is not an output index (numpy's error).

    Examples
    --------
    >>> from descriptorlqr.flows.simulate import SimulationResult
    >>> t = np.arange(0.0, 40.0, 0.05)
    >>> y = np.sin(2.5 * t)[:, None] * np.ones(7)
    >>> res = SimulationResult(t, y, np.zeros((t.size, 2)), np.zeros(t.size))
    >>> round(shedding_frequency(res), 2)
    2.5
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
    """Exponential decay rate of ``‖y(t)‖`` fitted after ``start_fraction`` of the run (positive = decay).

    Parameters
    ----------
    result : SimulationResult
        A run.
    start_fraction : float
        The fit uses the samples after this fraction of the end time.

    Returns
    -------
    float
        ``−slope`` of the least-squares line through ``log ‖y(t)‖``; ``inf`` when fewer than
        three samples are non-zero there (the output has vanished).

    Examples
    --------
    >>> from descriptorlqr.flows.simulate import SimulationResult
    >>> t = np.linspace(0.0, 10.0, 101)
    >>> res = SimulationResult(t, np.exp(-0.5 * t)[:, None] * np.ones(3), np.zeros((101, 2)), np.zeros(101))
    >>> round(decay_rate(res), 6)
    0.5
    """
    ny = np.linalg.norm(result.y, axis=1)
    sel = (result.t >= start_fraction * result.t[-1]) & (ny > np.finfo(float).tiny)
    sel &= ny > 1e-14 * ny.max()
    if sel.sum() < 3:
        return float("inf")
    slope = np.polyfit(result.t[sel], np.log(ny[sel]), 1)[0]
    return float(-slope)


def run_closed_loop_experiment(model, feedbacks: dict, *, T: float = 40.0, dt: float | None = None,
                               amplitude: float = 1e-3, snapshot_times=(25.0,), progress: bool = False,
                               out_dir=None, scheme: str = "semi-implicit") -> dict:
    """Run the nonlinear flow once per feedback (``{'no feedback': None, 'K0': K0, 'K': K}``).

    All runs start from ``v(0) = w + z0`` with the same :func:`initial_perturbation` of the
    given amplitude.

    Parameters
    ----------
    model : FlowModel
        The flow.
    feedbacks : dict
        ``{label: K}``, each ``K`` a state feedback ``(n_r, n_v)``, a compensator (see
        :func:`~descriptorlqr.flows.simulate.simulate`) or ``None`` for the uncontrolled flow.
    T : float
        End time of each run.
    dt : float, optional
        Step size (default: the scheme's, :data:`~descriptorlqr.flows.schemes.DEFAULT_STEP`).
    amplitude : float
        Amplitude of the initial perturbation.
    snapshot_times : iterable of float
        Times at which the vertical velocity is stored.
    progress : bool
        Print a line per run and a progress bar.
    out_dir : str or path, optional
        Save each result as ``<out_dir>/<label>.npz`` (spaces in the label become ``_``).
    scheme : {'semi-implicit', 'imex'}
        Time stepping of :func:`~descriptorlqr.flows.simulate.simulate`.

    Returns
    -------
    dict
        ``{label: SimulationResult}``, in the order of ``feedbacks``.

    Raises
    ------
    SimulationError
        If a run blows up (its state becomes non-finite).
    ValueError
        If ``T`` or ``dt`` is not positive, a feedback has the wrong shape, or ``scheme`` is unknown.
    OSError
        If a result cannot be written to ``out_dir``.

    Examples
    --------
    Not run by the doctests (a model and three runs take some seconds):

    >>> import descriptorlqr as dl
    >>> model = dl.von_karman(level=0, Re=100)  # doctest: +SKIP
    >>> K = model.sys.lqr(lam=2.0).K  # doctest: +SKIP
    >>> runs = run_closed_loop_experiment(model, {"no feedback": None, "K": K}, T=5.0)  # doctest: +SKIP
    >>> sorted(runs)  # doctest: +SKIP
    ['K', 'no feedback']
    """
    dt = default_step(scheme) if dt is None else dt
    z0 = initial_perturbation(model, amplitude=amplitude)
    results = {}
    for label, K in feedbacks.items():
        if progress:
            print(f"  simulating '{label}' to T={T:g} (dt={dt:g}, {scheme})", flush=True)
        res = simulate(model, K, T=T, dt=dt, z0=z0, snapshot_times=snapshot_times, progress=progress, scheme=scheme)
        res.meta["amplitude"] = amplitude
        results[label] = res
        if out_dir is not None:
            res.save(f"{out_dir}/{label.replace(' ', '_')}.npz")
    return results
