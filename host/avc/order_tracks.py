"""Order tracks: the level of each controlled order at every sensor against time and rpm.

Each order is demodulated along its own phase, the running integral of its frequency
(rpm / 60 x tooth contacts per revolution x order, gear by gear), so a block follows
the tone however fast the speed changes. Blocks are Hann-weighted (sidelobes -31 dB,
falling 18 dB per octave) to keep the neighbouring orders and the broadband noise out.
Levels are acceleration in dB re 1 um/s^2, converted with the sensor chain's gain at
each block's frequency, as the report's tables are."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avc_sim.excitation import gear_at
from avc_sim.runner import Scenario

from .levels import ACCEL_REF

# m/s^2 (peak) per sensor volt (peak) at each frequency.
AccelScale = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class OrderTrack:
    times_s: np.ndarray  # (blocks,) block centres
    rpm: np.ndarray  # (blocks,)
    freqs_hz: np.ndarray  # (blocks, orders)
    levels_db: np.ndarray  # (blocks, orders, sensors); NaN where the order is below min_hz
    labels: list[str]  # one per order


def order_frequencies(scenario: Scenario, n_samples: int) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """(rpm (n,), frequencies (n, orders), labels) at every sample of a run whose controller
    follows orders; the frequencies as the controller computes them from rpm and gear."""
    cfg = scenario.controller
    assert cfg is not None and cfg.orders is not None
    t = np.arange(n_samples) / scenario.fs_hz
    rpm = scenario.excitation.rpm.at(t)
    gear = gear_at(scenario.excitation, t)
    per_rev = np.zeros((n_samples, len(cfg.orders)))
    for g in np.unique(gear):
        # Frequencies are linear in rpm: at 60 rpm they are the tone periods per revolution.
        per_rev[gear == g] = cfg.frequencies_hz(60.0, int(g))
    meshes = [cfg.mesh] * len(cfg.orders) if isinstance(cfg.mesh, str) or cfg.mesh is None else list(cfg.mesh)
    kinds = {"gear": "gear mesh order", "final": "final drive order"}
    labels = [f"{kinds.get(str(m), 'order')} {o:g}" for o, m in zip(cfg.orders, meshes, strict=True)]
    return rpm, per_rev * (rpm / 60.0)[:, None], labels


def track(
    x: np.ndarray,
    rpm: np.ndarray,
    freqs_hz: np.ndarray,
    fs_hz: float,
    accel_scale: AccelScale,
    labels: list[str],
    block_s: float = 0.1,
    min_hz: float = 100.0,
) -> OrderTrack:
    """Order levels of x (n, sensors) in blocks of block_s; freqs_hz (n, orders) per sample."""
    block = max(8, int(round(block_s * fs_hz)))
    n_blocks = x.shape[0] // block
    stop = n_blocks * block
    phase = 2.0 * np.pi * np.cumsum(freqs_hz[:stop], axis=0) / fs_hz
    window = np.hanning(block + 2)[1:-1]
    window /= window.sum()
    xb = x[:stop].reshape(n_blocks, block, x.shape[1])
    f_mid = freqs_hz[:stop].reshape(n_blocks, block, -1).mean(axis=1)
    levels = np.full((n_blocks, freqs_hz.shape[1], x.shape[1]), np.nan)
    for k in range(freqs_hz.shape[1]):
        carrier = np.exp(-1j * phase[:, k]).reshape(n_blocks, block) * window
        amplitude = 2.0 * np.abs(np.einsum("bi,bis->bs", carrier, xb))
        scale = np.abs(accel_scale(f_mid[:, k]))
        accel_rms = amplitude * scale[:, None] / np.sqrt(2.0)
        db = 20.0 * np.log10(np.maximum(accel_rms, 1e-30) / ACCEL_REF)
        levels[:, k] = np.where((f_mid[:, k] >= min_hz)[:, None], db, np.nan)
    times = (np.arange(n_blocks) * block + 0.5 * (block - 1)) / fs_hz  # mean sample time
    return OrderTrack(times, rpm[:stop].reshape(n_blocks, block).mean(axis=1), f_mid, levels, labels)


def write_csv(
    path: Path, controlled: OrderTrack, uncontrolled: OrderTrack, sensors: list[str], gear: np.ndarray
) -> None:
    """One row per block: time, rpm, the gear engaged, each order's frequency, then each
    order's level at each sensor with control and in the open-loop twin (dB re 1 um/s^2)."""
    columns = ["time_s", "rpm", "gear"] + [f"{lab} Hz" for lab in controlled.labels]
    data = [controlled.times_s[:, None], controlled.rpm[:, None], np.asarray(gear, float)[:, None], controlled.freqs_hz]
    formats = ["%.5f", "%.2f", "%d"] + ["%.3f"] * len(controlled.labels)
    for k, lab in enumerate(controlled.labels):
        for s, name in enumerate(sensors):
            columns += [f"{name} {lab} controlled dB", f"{name} {lab} uncontrolled dB"]
            data += [controlled.levels_db[:, k, s : s + 1], uncontrolled.levels_db[:, k, s : s + 1]]
            formats += ["%.2f", "%.2f"]
    np.savetxt(path, np.hstack(data), delimiter=",", header=",".join(columns), comments="", fmt=formats)
