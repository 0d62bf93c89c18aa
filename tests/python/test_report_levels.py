"""Report numerics against constructed signals: order tracks along a sweep and the RMS
spectrum, both in dB re 1 um/s^2, from signals of known amplitude."""

from __future__ import annotations

import numpy as np

from avc.order_tracks import track
from avc.plots import spectrum_db

FS = 20000.0


def unit_scale(f_hz: np.ndarray) -> np.ndarray:
    """1 m/s^2 per volt: levels are then the signal's own RMS in dB re 1 um/s^2."""
    return np.ones_like(np.asarray(f_hz, dtype=float))


def level_db(amplitude: float) -> float:
    return 20.0 * np.log10(amplitude / np.sqrt(2.0) / 1e-6)


def test_an_order_track_follows_a_fast_sweep_at_its_amplitude_and_keeps_the_next_order_out() -> None:
    n = int(4.0 * FS)
    t = np.arange(n) / FS
    rpm = 500.0 + 1000.0 * t  # 1000 rpm/s: order 1 of 23 teeth moves 383 Hz per second
    f1 = rpm / 60.0 * 23.0
    phase = 2.0 * np.pi * np.cumsum(f1) / FS
    x = (2.0 * np.cos(phase) + 0.5 * np.cos(2.0 * phase + 0.3))[:, None]
    freqs = np.stack([f1, 2.0 * f1], axis=1)
    result = track(x, rpm, freqs, FS, unit_scale, ["order 1", "order 2"], block_s=0.1)
    inner = slice(1, -1)
    np.testing.assert_allclose(result.levels_db[inner, 0, 0], level_db(2.0), atol=0.05)
    np.testing.assert_allclose(result.levels_db[inner, 1, 0], level_db(0.5), atol=0.05)
    np.testing.assert_allclose(result.rpm, 500.0 + 1000.0 * result.times_s, rtol=1e-6)
    # A signal with order 2 alone: order 1's track stays 40 dB below it.
    only2 = (0.5 * np.cos(2.0 * phase))[:, None]
    leak = track(only2, rpm, freqs, FS, unit_scale, ["order 1", "order 2"], block_s=0.1)
    assert np.all(leak.levels_db[inner, 0, 0] < level_db(0.5) - 40.0)


def test_orders_below_the_lowest_frequency_are_not_reported() -> None:
    n = int(1.0 * FS)
    rpm = np.full(n, 100.0)  # 38 Hz: below the 100 Hz floor
    freqs = (rpm / 60.0 * 23.0)[:, None]
    result = track(np.zeros((n, 1)), rpm, freqs, FS, unit_scale, ["order 1"])
    assert np.all(np.isnan(result.levels_db))


def test_the_rms_spectrum_reads_a_tone_between_lines_at_its_rms_level() -> None:
    t = np.arange(int(2.0 * FS)) / FS
    f_tone = 2500.0 + 0.37 * FS / 4096  # off the line grid
    x = np.stack([3.0 * np.cos(2 * np.pi * f_tone * t), 0.1 * np.cos(2 * np.pi * 1000.0 * t)], axis=1)
    f, db = spectrum_db(x, FS, unit_scale)
    assert abs(float(db[:, 0].max()) - level_db(3.0)) < 0.1
    assert abs(float(db[:, 1].max()) - level_db(0.1)) < 0.1
    assert abs(f[np.argmax(db[:, 0])] - f_tone) < FS / 4096
