"""Live samples from STREAM_DATA frames: assembled in order, every gap counted.

Each frame says which timer tick its first sample had and the decimation, so a missing
frame (lost on the link, or never sent because the board's transmit buffer was full)
shows as a jump in ticks; nothing is interpolated. Each frame also carries the operating
point at its last sample: rpm, gear, controller state and the tracked frequencies.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from avc.native import ffi

from .protocol import C, Frame, unpack

_HEAD = ffi.sizeof("avc_msg_stream_data_t")


def split_frame(payload: bytes) -> tuple[object, np.ndarray] | None:
    """A STREAM_DATA payload as its header and its values (samples x channels in bit
    order, uint16); None when the payload does not hold what its header says."""
    try:
        h = unpack("avc_msg_stream_data_t", payload)
    except ValueError:
        return None
    channels = bin(int(h.channel_mask)).count("1")
    n = int(h.n_samples)
    if channels == 0 or len(payload) != _HEAD + 2 * n * channels:
        return None
    return h, np.frombuffer(payload, "<u2", n * channels, _HEAD).reshape(n, channels)


def channel_names(mask: int) -> list[str]:
    names = [f"adc{c}" for c in range(8) if mask & (1 << c)]
    names += [f"dac{a}" for a in range(2) if mask & (1 << (C["AVC_STREAM_DAC_SHIFT"] + a))]
    return names


def parse_channels(text: str) -> int:
    """'adc0-7,dac0-1' or 'adc0,adc3,dac0' or 'all' -> channel mask."""
    if text == "all":
        return 0x3FF
    mask = 0
    for part in text.split(","):
        part = part.strip()
        kind = "adc" if part.startswith("adc") else "dac" if part.startswith("dac") else None
        if kind is None:
            raise ValueError(f"channel {part!r}: expected adcN, dacN, a range like adc0-7, or 'all'")
        span = part[3:]
        lo, _, hi = span.partition("-")
        try:
            first, last = int(lo), int(hi or lo)
        except ValueError:
            raise ValueError(f"channel {part!r}: not a number") from None
        top = 7 if kind == "adc" else 1
        if not 0 <= first <= last <= top:
            raise ValueError(f"channel {part!r}: {kind} channels are 0..{top}")
        shift = 0 if kind == "adc" else C["AVC_STREAM_DAC_SHIFT"]
        for c in range(first, last + 1):
            mask |= 1 << (shift + c)
    return mask


@dataclass
class OperatingPoints:
    """Per stream frame: the 64-bit tick of its last sample and the board's operating
    point there."""

    tick: np.ndarray  # int64
    rpm: np.ndarray  # float32, 1/min
    gear: np.ndarray  # uint8, 0 = not known
    state: np.ndarray  # uint8, AVC_STATE_*
    frequencies_hz: np.ndarray  # (frames, harmonics) float32, NaN past a frame's harmonics


class StreamAssembler:
    """Collects stream frames (a Board subscriber) into arrays; thread-safe."""

    def __init__(self, channel_mask: int, decimation: int) -> None:
        self.channel_mask = channel_mask
        self.decimation = decimation
        self.n_channels = bin(channel_mask).count("1")
        self._chunks: list[np.ndarray] = []
        self._ticks: list[np.ndarray] = []
        self._lock = threading.Lock()
        self._next_tick: int | None = None  # 64-bit tick of the next sample expected
        self.samples = 0
        self.lost_samples = 0
        self.frames = 0
        self.board_ring_dropped = 0
        self.board_stream_dropped = 0
        self.gaps: list[tuple[int, int]] = []  # (first missing tick, samples)
        self._points: list[tuple[int, float, int, int, np.ndarray]] = []

    def __call__(self, frame: Frame) -> None:
        parsed = split_frame(frame.payload)
        if parsed is None:
            return
        h: Any = parsed[0]
        values = parsed[1]
        if h.channel_mask != self.channel_mask or h.decimation != self.decimation:
            return  # frames of an earlier stream setting still in flight
        n = h.n_samples
        with self._lock:
            # Ticks are 32-bit on the wire; the distance from the expected one (mod 2^32)
            # extends them to 64 bits and says how many samples did not arrive.
            start = int(h.first_tick) if self._next_tick is None else self._next_tick
            step = (int(h.first_tick) - start) & 0xFFFFFFFF
            if 0 < step < 0x80000000:
                missing = step // self.decimation
                self.lost_samples += missing
                self.gaps.append((start, missing))
                start += step
            # (step >= 2^31: earlier than expected, the board restarted its timer; the
            # numbering here simply continues.)
            ticks = start + self.decimation * np.arange(n, dtype=np.int64)
            self._chunks.append(values.copy())
            self._ticks.append(ticks)
            self._next_tick = start + n * self.decimation
            nh = min(int(h.n_harmonics), C["AVC_MAX_HARMONICS"])
            freqs = np.array([h.frequencies_hz[k] for k in range(nh)], dtype=np.float32)
            if n > 0:
                self._points.append((int(ticks[-1]), float(h.rpm), int(h.gear), int(h.controller_state), freqs))
            self.samples += n
            self.frames += 1
            self.board_ring_dropped = int(h.ring_dropped)
            self.board_stream_dropped = int(h.stream_dropped)

    def operating_points(self) -> OperatingPoints:
        with self._lock:
            points = list(self._points)
        nh = max((p[4].size for p in points), default=0)
        freqs = np.full((len(points), nh), np.nan, dtype=np.float32)
        for i, p in enumerate(points):
            freqs[i, : p[4].size] = p[4]
        return OperatingPoints(
            np.array([p[0] for p in points], dtype=np.int64),
            np.array([p[1] for p in points], dtype=np.float32),
            np.array([p[2] for p in points], dtype=np.uint8),
            np.array([p[3] for p in points], dtype=np.uint8),
            freqs,
        )

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            if not self._chunks:
                return np.zeros(0, np.int64), np.zeros((0, self.n_channels), np.uint16)
            return np.concatenate(self._ticks), np.concatenate(self._chunks)
