"""A measured path table brought to the board's size.

`avc frf` and `avc plant export` write thousands of points; the board holds
AVC_MAX_TABLE_POINTS (1024) per table. The points kept are measured ones (no resampling):
a quarter evenly spaced, the rest added where the board's interpolation between the points
kept so far misses most, so a lightly damped mode keeps its shape. The board interpolates
linearly in magnitude and in unwrapped phase; the figures reported are that interpolation's
error at every point left out, so the user sees what thinning cost.
"""

from __future__ import annotations

import heapq
from dataclasses import dataclass

import numpy as np

from .link.protocol import C

BOARD_TABLE_POINTS = int(C["AVC_MAX_TABLE_POINTS"])


@dataclass(frozen=True)
class Thinning:
    """What the board's interpolation between the kept points misses at those left out."""

    points_in: int
    points_kept: int
    worst_error_db: float  # complex error, dB re each path's own peak, anywhere
    near_peak_level_db: float  # where a path is within NEAR_PEAK_DB of its peak
    near_peak_phase_deg: float

    def describe(self, path: str) -> str:
        return (
            f"{path}: {self.points_in} points, more than the board's {BOARD_TABLE_POINTS}: kept {self.points_kept} "
            f"(a quarter evenly spaced, the rest where its interpolation needs them most); at the "
            f"{self.points_in - self.points_kept} left out it is off by at most "
            f"{self.worst_error_db:.0f} dB re each path's peak, and by {self.near_peak_level_db:.2f} dB and "
            f"{self.near_peak_phase_deg:.1f} degrees where a path is within {NEAR_PEAK_DB:.0f} dB of its peak"
        )


NEAR_PEAK_DB = 20.0


def _cells(h: np.ndarray) -> np.ndarray:
    """(F, cells): every path of a (F,), (F, rows) or (F, rows, cols) table."""
    return h.reshape(h.shape[0], -1)


def board_interpolation(freqs: np.ndarray, h: np.ndarray, at_hz: np.ndarray) -> np.ndarray:
    """The board's reading of a table at frequencies inside it: magnitude and unwrapped
    phase, each linear between neighbouring points (transfer_table.hpp)."""
    cells = _cells(h)
    out = np.empty((at_hz.size, cells.shape[1]), complex)
    for c in range(cells.shape[1]):
        level = np.interp(at_hz, freqs, np.abs(cells[:, c]))
        phase = np.interp(at_hz, freqs, np.unwrap(np.angle(cells[:, c])))
        out[:, c] = level * np.exp(1j * phase)
    return out.reshape((at_hz.size, *h.shape[1:]))


def _interval_error(freqs: np.ndarray, cells: np.ndarray, scale: np.ndarray, lo: int, hi: int) -> tuple[float, int]:
    """Worst error, relative to each path's peak, of the board's interpolation between
    points lo and hi at the points between them, and where it is."""
    if hi - lo < 2:
        return 0.0, lo
    t = (freqs[lo + 1 : hi] - freqs[lo]) / (freqs[hi] - freqs[lo])
    a, b = cells[lo], cells[hi]
    turn = np.angle(b * np.conj(a))  # the unwrapped step: within +-pi
    level = np.abs(a) + t[:, None] * (np.abs(b) - np.abs(a))
    guess = level * np.exp(1j * (np.angle(a) + t[:, None] * turn))
    error = np.max(np.abs(guess - cells[lo + 1 : hi]) / scale, axis=1)
    worst = int(np.argmax(error))
    return float(error[worst]), lo + 1 + worst


def choose_points(freqs: np.ndarray, h: np.ndarray, limit: int = BOARD_TABLE_POINTS) -> np.ndarray:
    """Indices (increasing, first and last included) of at most limit points: a quarter
    evenly spaced, the rest added one by one where the board's interpolation between the
    points kept so far misses the path most (relative to each path's peak)."""
    n = freqs.size
    if n <= limit:
        return np.arange(n)
    cells = _cells(h)
    scale = np.maximum(np.max(np.abs(cells), axis=0), 1e-300)
    kept = set(np.round(np.linspace(0, n - 1, max(limit // 4, 2))).astype(int).tolist())
    ordered = sorted(kept)
    heap: list[tuple[float, int, int, int]] = []
    for lo, hi in zip(ordered[:-1], ordered[1:], strict=True):
        error, at = _interval_error(freqs, cells, scale, lo, hi)
        heapq.heappush(heap, (-error, lo, hi, at))
    while len(kept) < limit and heap:
        error, lo, hi, at = heapq.heappop(heap)
        if error == 0.0:
            break
        kept.add(at)
        for a, b in ((lo, at), (at, hi)):
            e, where = _interval_error(freqs, cells, scale, a, b)
            heapq.heappush(heap, (-e, a, b, where))
    return np.array(sorted(kept))


def fit_to_board(
    freqs: np.ndarray, h: np.ndarray, limit: int = BOARD_TABLE_POINTS
) -> tuple[np.ndarray, np.ndarray, Thinning | None]:
    """The table as the board can hold it, and what thinning cost (None: it fitted)."""
    keep = choose_points(freqs, h, limit)
    if keep.size == freqs.size:
        return freqs, h, None
    left_out = np.setdiff1d(np.arange(freqs.size), keep)
    # From the float32 values the board stores (at 1e-6 of relative precision, which a
    # path turning by a radian per point makes visible).
    stored = h[keep].astype(np.complex64).astype(complex)
    guess = _cells(board_interpolation(freqs[keep].astype(np.float32).astype(float), stored, freqs[left_out]))
    truth = _cells(h[left_out])
    peak = np.maximum(np.max(np.abs(_cells(h)), axis=0), 1e-300)
    worst = float(np.max(np.abs(guess - truth) / peak))
    near = np.abs(truth) >= peak * 10.0 ** (-NEAR_PEAK_DB / 20.0)
    ratio = guess[near] / truth[near]
    level = float(np.max(np.abs(20.0 * np.log10(np.abs(ratio))), initial=0.0))
    phase = float(np.max(np.abs(np.degrees(np.angle(ratio))), initial=0.0))
    return freqs[keep], h[keep], Thinning(freqs.size, keep.size, 20.0 * np.log10(max(worst, 1e-15)), level, phase)
