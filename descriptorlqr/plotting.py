"""Figures (matplotlib, Agg backend): spectra, convergence histories, outputs, flow snapshots."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_spectrum", "plot_newton", "save"]


def save(fig, path: str | Path) -> Path:
    """Save ``fig`` as PNG (creating folders) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_spectrum(spectra: dict, title: str = "Finite eigenvalues near iR"):
    """Scatter plot of eigenvalue sets ``{label: eigenvalues}`` (Figure 2 style)."""
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    markers = "os^vDxP*"
    for k, (label, lam) in enumerate(spectra.items()):
        lam = np.asarray(lam)
        ax.plot(lam.real, lam.imag, markers[k % len(markers)], mfc="none", label=str(label))
    ax.axvline(0.0, color="k", lw=0.8)
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def plot_newton(histories: dict, title: str = "Newton–ADI convergence"):
    """Relative residual per Newton step and ADI steps per Newton step (Figures 6-7 style)."""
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
