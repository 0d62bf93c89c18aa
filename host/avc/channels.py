"""Raw board codes as named channels in engineering units, from the board settings a
recording or a log carries: sensor s on ADC channel sensor_channel[s] is called by its
name and read in its unit (volts at the ADC pin / its sensitivity), an actuator's DAC
channel becomes its drive at the amplifier output, and the speed and gear ride along as
channels of their own."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .export import Channel, TimeSeries


@dataclass(frozen=True)
class Label:
    name: str
    unit: str
    per_volt: float  # unit per volt at the pin (1 / sensitivity, or the amplifier gain)


def adc_labels(board: dict[str, Any]) -> list[Label]:
    """Per ADC channel 0..7: the sensor wired to it (name, unit) or adc<c> in volts."""
    out = [Label(f"adc{c}", "V", 1.0) for c in range(8)]
    infos = board.get("sensor_info") or []
    for s in range(int(board["n_sensors"])):
        c = int(board["sensor_channel"][s])
        info = infos[s] if s < len(infos) else {}
        name = info.get("name") or f"s{s}"
        vpu = float(info.get("volts_per_unit", 0.0))
        unit = (info.get("unit") or "V") if vpu > 0 else "V"
        out[c] = Label(name, unit, 1.0 / vpu if vpu > 0 else 1.0)
    return out


def dac_labels(board: dict[str, Any], amp_gain: float) -> list[Label]:
    """Per DAC channel (A, B): the actuator's drive in volts at the amplifier output."""
    names = [n for n in board.get("actuator_name", []) if n]
    return [Label(f"drive_{names[a] if a < len(names) else f'dac{a}'}", "V", amp_gain) for a in range(2)]


def series(
    fs_hz: float,
    adc_volts: np.ndarray,
    adc_channels: Sequence[int],
    dac_volts: np.ndarray,
    dac_channels: Sequence[int],
    board: dict[str, Any],
    amp_gain: float,
    rpm: np.ndarray | None,
    gear: np.ndarray | None,
    start_s: float = 0.0,
    comment: str = "",
    times_s: np.ndarray | None = None,
) -> TimeSeries:
    """A TimeSeries of the given pin volts (samples x channels) with names and units."""
    adc, dac = adc_labels(board), dac_labels(board, amp_gain)
    channels = [
        Channel(adc[c].name, adc[c].unit, adc_volts[:, i].astype(np.float64) * adc[c].per_volt)
        for i, c in enumerate(adc_channels)
    ]
    channels += [
        Channel(dac[a].name, dac[a].unit, dac_volts[:, i].astype(np.float64) * dac[a].per_volt)
        for i, a in enumerate(dac_channels)
    ]
    if rpm is not None:
        channels.append(Channel("rpm", "1/min", np.asarray(rpm, dtype=np.float64)))
    if gear is not None:
        channels.append(Channel("gear", "", np.asarray(gear, dtype=np.float64)))
    return TimeSeries(fs_hz, channels, start_s, comment, times_s)


def hold(at_ticks: np.ndarray, values: np.ndarray, ticks: np.ndarray, before: float = np.nan) -> np.ndarray:
    """A value known at some ticks, held until the next, at every sample tick."""
    if at_ticks.size == 0:
        return np.full(ticks.size, before)
    i = np.searchsorted(at_ticks, ticks, side="right") - 1
    out = np.asarray(values, dtype=np.float64)[np.clip(i, 0, None)]
    # Before the first known point the first frame's value holds (it covers those samples).
    return out
