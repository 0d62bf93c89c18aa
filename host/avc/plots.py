"""Report plots (matplotlib, no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402


def spectra(
    path: Path, title: str, fs_hz: float, names: list[str], before: np.ndarray, after: np.ndarray, marks_hz: list[float]
) -> None:
    """Welch spectra before and after control at every sensor (volts; dB re 1 V^2/Hz)."""
    cols = 2
    rows = (len(names) + 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.3 * rows), sharex=True, squeeze=False)
    nper = min(4096, before.shape[0])
    for s, name in enumerate(names):
        ax = axes[s // cols][s % cols]
        f, pb = signal.welch(before[:, s], fs=fs_hz, nperseg=nper)
        _, pa = signal.welch(after[:, s], fs=fs_hz, nperseg=nper)
        ax.semilogy(f, pb, lw=0.8, label="before")
        ax.semilogy(f, pa, lw=0.8, label="after")
        for m in marks_hz:
            ax.axvline(m, color="k", lw=0.4, ls=":")
        ax.set_title(name, fontsize=9)
        ax.set_xlim(200, min(6000, fs_hz / 2))
    for s in range(len(names), rows * cols):
        axes[s // cols][s % cols].axis("off")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(title)
    fig.supxlabel("frequency (Hz)")
    fig.supylabel("PSD (V^2/Hz)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def convergence(path: Path, title: str, times_s: np.ndarray, coefficients: np.ndarray, control_on_s: float) -> None:
    """|W| of every actuator and harmonic over time."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    na, nh = coefficients.shape[1], coefficients.shape[2]
    for a in range(na):
        for h in range(nh):
            ax.plot(
                times_s,
                np.hypot(coefficients[:, a, h, 0], coefficients[:, a, h, 1]),
                lw=1,
                label=f"actuator {a + 1}, harmonic {h + 1}",
            )
    ax.axvline(control_on_s, color="k", lw=0.5, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("|U| (V)")
    ax.set_title(title)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def change_bars(path: Path, cases: list[dict[str, Any]], points: list[str]) -> None:
    """Change of level per mounting point and case (the study's figure 7.10)."""
    fig, ax = plt.subplots(figsize=(max(8, 1.2 * len(points)), 4.5))
    width = 0.8 / max(1, len(cases))
    x = np.arange(len(points))
    for i, case in enumerate(cases):
        change = [case["points"][p]["change_db"] for p in points]
        ax.bar(x + (i - (len(cases) - 1) / 2) * width, change, width, label=case["name"])
    ax.axhline(0, color="k", lw=0.6)
    ax.set_xticks(x, points)
    ax.set_ylabel("change (dB)")
    ax.set_title("Level change at the mounting points")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
