"""FE-to-test correlation (docs/TOOLS.md section 2, "Correlation"): the test's modes by
peak picking on its receptances, paired with a model's modes by the modal assurance
criterion, with the frequency and damping deviations of each pair.

Peak picking: the indicator is the sum of |H|^2 over every response and reference; its
peaks (scipy.signal.find_peaks, a prominence in dB) are the test's modes. At each, the
frequency comes from a parabola through the three bins of the indicator's log, the
damping ratio from the half-power bandwidth of the strongest single FRF around it, and
the shape from the imaginary part of the receptance column with the largest response
(quadrature picking: at resonance a lightly damped mode's receptance is imaginary,
proportional to phi_r phi_ref).

MAC(a, b) = |a^H b|^2 / ((a^H a)(b^H b)); pairs maximise the summed MAC
(scipy.optimize.linear_sum_assignment) and count as paired from --min-mac.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import optimize, signal

from avc_sim.model import ModalModel

from .model_update import Measurement


@dataclass(frozen=True)
class PickedModes:
    freqs_hz: np.ndarray  # (M,)
    damping: np.ndarray  # (M,) nan where the half-power points are not both inside the data
    shapes: np.ndarray  # (M, O) real
    indicator: np.ndarray  # (F,) the summed power the peaks were picked on


def mac(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """MAC between the rows of a (M, O) and of b (N, O): (M, N)."""
    cross = np.abs(a.conj() @ b.T) ** 2
    return cross / np.outer(np.sum(np.abs(a) ** 2, axis=1), np.sum(np.abs(b) ** 2, axis=1))


def half_power_damping(freqs: np.ndarray, power: np.ndarray, k: int) -> float:
    """zeta = (f2 - f1) / (2 f0) from where |H|^2 falls to half its peak at bin k."""
    half = power[k] / 2.0
    lo = k
    while lo > 0 and power[lo] > half:
        lo -= 1
    hi = k
    while hi < power.size - 1 and power[hi] > half:
        hi += 1
    if power[lo] > half or power[hi] > half:
        return float("nan")

    def cross(i: int, j: int) -> float:  # linear interpolation of the half-power crossing
        return float(freqs[i] + (half - power[i]) * (freqs[j] - freqs[i]) / (power[j] - power[i]))

    f1, f2 = cross(lo, lo + 1), cross(hi, hi - 1)
    return (f2 - f1) / (2.0 * freqs[k])


def pick_peaks(meas: Measurement, prominence_db: float = 6.0) -> PickedModes:
    if meas.kind != "receptance":
        raise ValueError("correlation needs receptances (force inputs), not a transmissibility")
    h = meas.data  # (F, O, I)
    f = meas.freqs_hz
    indicator = np.sum(np.abs(h) ** 2, axis=(1, 2))
    level = 10 * np.log10(np.maximum(indicator, np.finfo(float).tiny))
    peaks, _ = signal.find_peaks(level, prominence=prominence_db)
    peaks = peaks[(peaks > 0) & (peaks < f.size - 1)]
    freqs, damping, shapes = [], [], []
    for k in peaks:
        y0, y1, y2 = level[k - 1], level[k], level[k + 1]
        denom = y0 - 2 * y1 + y2
        shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
        freqs.append(float(f[k] + shift * (f[k + 1] - f[k - 1]) / 2.0))
        column = int(np.argmax(np.sum(np.abs(h[k]) ** 2, axis=0)))
        strongest = int(np.argmax(np.abs(h[k, :, column])))
        damping.append(half_power_damping(f, np.abs(h[:, strongest, column]) ** 2, k))
        shapes.append(h[k, :, column].imag)
    return PickedModes(np.array(freqs), np.array(damping), np.array(shapes).reshape(len(freqs), h.shape[1]), indicator)


def correlate(model: ModalModel, meas: Measurement, prominence_db: float = 6.0, min_mac: float = 0.6) -> dict[str, Any]:
    """The test's picked modes against the model's modes in the measured band, at the
    measured response points."""
    test = pick_peaks(meas, prominence_db)
    lo, hi = float(meas.freqs_hz[0]), float(meas.freqs_hz[-1])
    inside = np.flatnonzero((model.freqs_hz >= lo) & (model.freqs_hz <= hi))
    fe_shapes = model.shapes[np.ix_(inside, np.array(model.indices(meas.outputs), dtype=int))]
    matrix = mac(test.shapes, fe_shapes) if test.freqs_hz.size and inside.size else np.zeros((test.freqs_hz.size, 0))
    rows, cols = optimize.linear_sum_assignment(-matrix) if matrix.size else (np.array([], int), np.array([], int))
    pairs = []
    for t, c in zip(rows, cols, strict=True):
        value = float(matrix[t, c])
        if value < min_mac:
            continue
        r = int(inside[c])
        f_t, f_fe = float(test.freqs_hz[t]), float(model.freqs_hz[r])
        z_t, z_fe = float(test.damping[t]), float(model.damping[r])
        pairs.append(
            {
                "test_mode": int(t) + 1,
                "model_mode": r + 1,
                "test_hz": f_t,
                "model_hz": f_fe,
                "frequency_deviation_percent": 100.0 * (f_fe - f_t) / f_t,
                "test_damping": None if np.isnan(z_t) else z_t,
                "model_damping": z_fe,
                "damping_deviation_percent": None if np.isnan(z_t) else 100.0 * (z_fe - z_t) / z_t,
                "mac": value,
            }
        )
    paired = {p["test_mode"] for p in pairs}
    return {
        "band_hz": [lo, hi],
        "test_modes": [
            {"mode": i + 1, "hz": float(fr), "damping": None if np.isnan(z) else float(z), "paired": (i + 1) in paired}
            for i, (fr, z) in enumerate(zip(test.freqs_hz, test.damping, strict=True))
        ],
        "model_modes_in_band": [int(r) + 1 for r in inside],
        "pairs": pairs,
        "mac": matrix,
        "min_mac": min_mac,
    }


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f"{len(r['test_modes'])} test modes picked in {r['band_hz'][0]:.0f}-{r['band_hz'][1]:.0f} Hz, "
        f"{len(r['model_modes_in_band'])} model modes there; {len(r['pairs'])} pairs with MAC >= {r['min_mac']:g}",
        "test  model   test Hz  model Hz  df (%)  test zeta  model zeta  dzeta (%)   MAC",
    ]
    for p in r["pairs"]:
        zt = "-" if p["test_damping"] is None else f"{p['test_damping']:.5f}"
        dz = "-" if p["damping_deviation_percent"] is None else f"{p['damping_deviation_percent']:+.0f}"
        lines.append(
            f"{p['test_mode']:>4} {p['model_mode']:>6} {p['test_hz']:>9.1f} {p['model_hz']:>9.1f} "
            f"{p['frequency_deviation_percent']:>+7.2f} {zt:>10} {p['model_damping']:>11.5f} {dz:>10} {p['mac']:>5.2f}"
        )
    unpaired = [m for m in r["test_modes"] if not m["paired"]]
    if unpaired:
        lines.append("unpaired test modes: " + ", ".join(f"{m['mode']} ({m['hz']:.0f} Hz)" for m in unpaired))
    return "\n".join(lines)


def plot_mac(r: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    matrix = r["mac"]
    fig, ax = plt.subplots(figsize=(7, 6))
    image = ax.imshow(matrix, vmin=0.0, vmax=1.0, cmap="viridis", origin="lower", aspect="auto")
    ax.set_xlabel("model mode (in band)")
    ax.set_ylabel("test mode (picked)")
    modes = r["model_modes_in_band"]
    step = max(1, len(modes) // 12)
    ax.set_xticks(range(0, len(modes), step), [str(m) for m in modes[::step]])
    ax.set_yticks(range(0, len(r["test_modes"]), step), [str(m["mode"]) for m in r["test_modes"][::step]])
    for p in r["pairs"]:
        ax.plot(modes.index(p["model_mode"]), p["test_mode"] - 1, "r+", ms=8)
    fig.colorbar(image, ax=ax, label="MAC")
    ax.set_title("MAC, test against model (+: pairs)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
