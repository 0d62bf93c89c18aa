"""Tone levels from recorded runs: phasors, acceleration levels in dB re 1 um/s^2
(ISO 1683), least-squares optima for a case's objective, convergence time."""

from __future__ import annotations

import numpy as np

ACCEL_REF = 1e-6  # m/s^2


def tone_phasors(x: np.ndarray, f_hz: float, fs_hz: float, start: int, stop: int) -> np.ndarray:
    """Complex amplitude of the tone f in samples [start, stop) of every column."""
    k = np.arange(start, stop)
    return 2.0 * (x[start:stop] * np.exp(-2j * np.pi * f_hz * k / fs_hz)[:, None]).mean(axis=0)


def accel_db(volts_phasor: np.ndarray, volts_per_m: np.ndarray | float, f_hz: float) -> np.ndarray:
    """Level of a tone's acceleration in dB re 1 um/s^2 from its sensor-volt phasor.

    volts_per_m: the sensor chain's sensitivity at f (strain gain times the conditioning)."""
    displacement = np.abs(volts_phasor) / np.abs(volts_per_m)
    accel_rms = (2 * np.pi * f_hz) ** 2 * displacement / np.sqrt(2.0)
    return 20.0 * np.log10(np.maximum(accel_rms, 1e-30) / ACCEL_REF)


def power_sum_db(levels_db: np.ndarray, axis: int = 0) -> np.ndarray:
    return 10.0 * np.log10(np.sum(10.0 ** (np.asarray(levels_db) / 10.0), axis=axis))


def objective_optimum(h: np.ndarray, d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """U* = argmin ||C (d + H U)||^2 (docs/CONTROL.md section 7) by least squares.

    h: (ns, na), d: (ns,), c: (n_objective, ns); returns the residual at every sensor."""
    u, *_ = np.linalg.lstsq(c @ h, -(c @ d), rcond=None)
    return d + h @ u


def convergence_time(
    e: np.ndarray,
    f_hz: float | list[float],
    fs_hz: float,
    start: int,
    block_s: float = 0.05,
    settle_db: float = 1.0,
    depth_db: float = 40.0,
) -> float | None:
    """Seconds after `start` until the tone level of e (the case's objective signals, one
    column each) first comes within settle_db of its final level (the median of the last
    0.3 s), or within settle_db of initial - depth_db when it goes deeper than that.
    Levels in blocks of block_s. None if the level never gets there, or never fell by
    settle_db."""
    block = max(1, int(block_s * fs_hz))
    n_blocks = (e.shape[0] - start) // block
    if n_blocks < 8:
        return None
    freqs = [f_hz] if isinstance(f_hz, float | int) else list(f_hz)
    levels = np.empty(n_blocks)
    for i in range(n_blocks):
        a = start + i * block
        power = sum(np.sum(np.abs(tone_phasors(e, f, fs_hz, a, a + block)) ** 2) for f in freqs)
        levels[i] = 10 * np.log10(power + 1e-30)
    final = float(np.median(levels[-max(2, int(0.3 / block_s)) :]))
    if levels[0] - final < settle_db:
        return None  # no reduction of settle_db: nothing converged
    target = max(final, levels[0] - depth_db) + settle_db
    inside = np.nonzero(levels <= target)[0]
    if inside.size == 0:
        return None
    return float(inside[0] * block / fs_hz)
