"""Report plots (matplotlib, no display needed)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy import signal  # noqa: E402

from .levels import ACCEL_REF  # noqa: E402
from .order_tracks import AccelScale, OrderTrack  # noqa: E402

SPECTRUM_NPERSEG = 4096
SPECTRUM_WINDOW = "flattop"  # amplitude within 0.01 dB wherever a tone falls between lines


def spectrum_db(x: np.ndarray, fs_hz: float, accel_scale: AccelScale) -> tuple[np.ndarray, np.ndarray]:
    """Welch RMS spectrum of x (n, sensors) as acceleration levels, dB re 1 um/s^2 per line
    (a tone reads its RMS level, as in the tables)."""
    f, p = signal.welch(
        x, fs=fs_hz, window=SPECTRUM_WINDOW, nperseg=min(SPECTRUM_NPERSEG, x.shape[0]), scaling="spectrum", axis=0
    )
    scale = np.abs(accel_scale(f))[:, None]
    return f, 10.0 * np.log10(np.maximum(p * scale**2, 1e-30) / ACCEL_REF**2)


def spectra(
    path: Path,
    title: str,
    fs_hz: float,
    names: list[str],
    accel_scale: AccelScale,
    curves: list[tuple[str, np.ndarray]],
    marks_hz: list[float],
) -> None:
    """RMS spectra of each (label, samples) curve at every sensor, dB re 1 um/s^2."""
    cols = 2
    rows = (len(names) + 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.3 * rows), sharex=True, sharey=True, squeeze=False)
    levels = [(label, *spectrum_db(x, fs_hz, accel_scale)) for label, x in curves]
    f_lo, f_hi = 200.0, min(6000.0, fs_hz / 2)
    shown = np.concatenate([db[(f >= f_lo) & (f <= f_hi)].ravel() for _, f, db in levels])
    y_range = (float(np.percentile(shown, 1)) - 10.0, float(shown.max()) + 5.0)
    for s, name in enumerate(names):
        ax = axes[s // cols][s % cols]
        for label, f, db in levels:
            ax.plot(f, db[:, s], lw=0.8, label=label)
        for m in marks_hz:
            ax.axvline(m, color="k", lw=0.4, ls=":")
        ax.set_title(name, fontsize=9)
        ax.set_xlim(f_lo, f_hi)
        ax.set_ylim(*y_range)
        ax.grid(True, alpha=0.3)
    for s in range(len(names), rows * cols):
        axes[s // cols][s % cols].axis("off")
    axes[0][0].legend(fontsize=8)
    fig.suptitle(f"{title}: RMS spectra ({SPECTRUM_WINDOW} window, {SPECTRUM_NPERSEG} samples per segment)")
    fig.supxlabel("frequency (Hz)")
    fig.supylabel("acceleration (dB re 1 um/s^2)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def convergence(
    path: Path,
    title: str,
    times_s: np.ndarray,
    levels_db: np.ndarray,
    names: list[str],
    optimum_db: list[float],
    control_on_s: float,
) -> None:
    """Tone level at every sensor over time (levels_db (blocks, sensors)), each point's
    least-squares optimum dotted in its colour."""
    fig, ax = plt.subplots(figsize=(9, 4))
    for s, name in enumerate(names):
        (line,) = ax.plot(times_s, levels_db[:, s], lw=1, label=name)
        ax.axhline(optimum_db[s], color=line.get_color(), lw=0.7, ls=":")
    ax.axvline(control_on_s, color="k", lw=0.5, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tone level (dB re 1 um/s^2)")
    ax.set_title(f"{title}: convergence (dotted: optimum; dashed: control on)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def order_tracks(path: Path, title: str, names: list[str], controlled: OrderTrack, uncontrolled: OrderTrack) -> None:
    """Level of each order against rpm at every sensor over the run's longest stretch of
    one direction (the run-up, or the coast-down): controlled dark, open-loop twin light."""
    cols = 2
    rows = (len(names) + 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(11, 2.5 * rows), sharex=True, sharey=True, squeeze=False)
    a, b = max(_monotone_runs(controlled.rpm), key=lambda r: abs(controlled.rpm[r[1] - 1] - controlled.rpm[r[0]]))
    rising = controlled.rpm[b - 1] >= controlled.rpm[a]
    pairs = [plt.get_cmap("tab20")(i) for i in range(20)]
    for s, name in enumerate(names):
        ax = axes[s // cols][s % cols]
        for k, label in enumerate(controlled.labels):
            dark, light = pairs[(2 * k) % 20], pairs[(2 * k + 1) % 20]
            ax.plot(uncontrolled.rpm[a:b], uncontrolled.levels_db[a:b, k, s], color=light, lw=1.2,
                    label=f"{label} uncontrolled")  # fmt: skip
            ax.plot(controlled.rpm[a:b], controlled.levels_db[a:b, k, s], color=dark, lw=1, label=f"{label} controlled")
        ax.set_title(name, fontsize=9)
        ax.grid(True, alpha=0.3)
    for s in range(len(names), rows * cols):
        axes[s // cols][s % cols].axis("off")
    axes[0][0].legend(fontsize=7)
    stretch = "run-up" if rising else "coast-down"
    span = f"{controlled.times_s[a]:.1f}-{controlled.times_s[b - 1]:.1f} s"
    fig.suptitle(f"{title}: order tracks of the {stretch}, {span} (Hann blocks of {_block_s(controlled):.2f} s)")
    fig.supxlabel("input speed (rpm)")
    fig.supylabel("order level (dB re 1 um/s^2)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def campbell(
    path: Path,
    title: str,
    names: list[str],
    fs_hz: float,
    accel_scale: AccelScale,
    rpm_at: Callable[[np.ndarray], np.ndarray],
    controlled: np.ndarray,
    uncontrolled: np.ndarray,
    orders_per_rev: list[tuple[str, float]],
    span: tuple[float, float],
    stretch: str = "run-up",
) -> bool:
    """Campbell diagram of a sweep (time span over which the speed only rises, or only
    falls): spectrogram level against rpm and frequency at every sensor, open-loop twin
    left, controlled right, the controlled orders named at the sweep's end. Cells are max-pooled to about the figure's
    pixels so that one-line tones stay visible. False (nothing written) when the span is
    too short."""
    nper = 2048
    a, b = int(span[0] * fs_hz), int(span[1] * fs_hz)
    if b - a < 4 * nper:
        return False
    rows = len(names)
    fig, axes = plt.subplots(
        rows, 2, figsize=(12, 2.6 * rows), sharex=True, sharey=True, squeeze=False, layout="constrained"
    )
    images = []
    top_hz = min(6000.0, fs_hz / 2)
    for col, x in enumerate((uncontrolled, controlled)):
        f, t, p = signal.spectrogram(x[a:b], fs=fs_hz, window="hann", nperseg=nper, noverlap=nper // 2,
                                     scaling="spectrum", axis=0)  # fmt: skip
        keep = f <= top_hz
        f, p = f[keep], p[keep]
        p = p * (np.abs(accel_scale(f)) ** 2)[:, None, None]
        f_pool = max(1, f.size // 200)
        t_pool = max(1, t.size // 400)
        nf, nt = f.size // f_pool, t.size // t_pool
        pooled = p[: nf * f_pool, :, : nt * t_pool].reshape(nf, f_pool, p.shape[1], nt, t_pool).max(axis=(1, 4))
        f_c = f[: nf * f_pool].reshape(nf, f_pool).mean(axis=1)
        rpm = rpm_at(span[0] + t[: nt * t_pool].reshape(nt, t_pool).mean(axis=1))
        for s in range(rows):
            db = 10.0 * np.log10(np.maximum(pooled[:, s, :], 1e-30) / ACCEL_REF**2)
            ax = axes[s][col]
            images.append(ax.pcolormesh(rpm, f_c, db, shading="nearest", rasterized=True, cmap="inferno"))
            ax.set_title(f"{names[s]}, {'controlled' if col else 'uncontrolled (open-loop twin)'}", fontsize=9)
            if col == 1:
                edge = float(rpm.max())
                for label, per_rev in orders_per_rev:
                    f_end = edge / 60.0 * per_rev
                    if f_end < top_hz:
                        ax.annotate(label, (edge, f_end), xytext=(4, 0), textcoords="offset points",
                                    fontsize=7, va="center", annotation_clip=False)  # fmt: skip
    top = max(float(np.nanmax(im.get_array())) for im in images)
    for im in images:
        im.set_clim(top - 50.0, top)
    fig.colorbar(images[0], ax=axes, location="bottom", shrink=0.5,
                 label="dB re 1 um/s^2 (Hann, 2048 samples, max-pooled)")  # fmt: skip
    fig.suptitle(f"{title}: Campbell diagram of the {stretch}, {span[0]:g}-{span[1]:g} s")
    fig.supxlabel("input speed (rpm)")
    fig.supylabel("frequency (Hz)")
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def _monotone_runs(rpm: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges over which rpm does not change direction."""
    if rpm.size < 2:
        return [(0, rpm.size)]
    direction = np.sign(np.diff(rpm))
    runs, start = [], 0
    for i in range(1, direction.size):
        if direction[i] != 0 and direction[i - 1] != 0 and direction[i] != direction[i - 1]:
            runs.append((start, i + 1))
            start = i
    runs.append((start, rpm.size))
    return runs


def _block_s(track: OrderTrack) -> float:
    return float(track.times_s[1] - track.times_s[0]) if track.times_s.size > 1 else 0.0


def change_bars(path: Path, cases: list[dict[str, Any]], points: list[str]) -> None:
    """Change of level per mounting point and case."""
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
