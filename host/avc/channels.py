"""Raw board codes as named channels in engineering units, from the board settings a
recording or a log carries: sensor s on ADC channel sensor_channel[s] is called by its
name and read in its unit (volts at the ADC pin / its sensitivity), an actuator's DAC
channel becomes its drive at the amplifier output, and the speed and gear ride along as
channels of their own."""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .export import Channel, TimeSeries
from .inputs import InputError

if TYPE_CHECKING:
    from .design.calibration import Calibration

CALIBRATED_UNIT = "m/s^2"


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


def sensor_names(board: dict[str, Any]) -> list[str]:
    """The sensors' names in sensor order (s<index> where none was given)."""
    infos = board.get("sensor_info") or []
    return [(infos[s].get("name") if s < len(infos) else "") or f"s{s}" for s in range(int(board["n_sensors"]))]


def is_channel_name(name: str) -> bool:
    """Whether a name is one the channels below give themselves (adcN, dacN, drive_..., rpm,
    gear) or the time axis: a sensor or actuator called so would collide in an export."""
    low = name.casefold()
    if low in ("rpm", "gear", "time", "time_s") or low.startswith("drive_"):
        return True
    return re.fullmatch(r"(adc|dac)\d+", low) is not None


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
    calibrations: Mapping[str, Calibration] | None = None,
) -> TimeSeries:
    """A TimeSeries of the given pin volts (samples x channels) with names and units.
    calibrations: sensor name -> an MFC calibration (avc calibrate mfc), which turns that
    sensor's volts into acceleration over the calibration's band."""
    adc, dac = adc_labels(board), dac_labels(board, amp_gain)
    calibrations = calibrations or {}
    recorded = {adc[c].name for c in adc_channels}
    for name, cal in calibrations.items():
        if name not in recorded:
            raise InputError(f"--calibration {name}: {name} is not among the recorded channels")
        if cal.band_hz[0] >= fs_hz / 2:
            raise InputError(
                f"--calibration {name}: its band {cal.band_hz[0]:g}-{cal.band_hz[1]:g} Hz lies above the "
                f"{fs_hz / 2:g} Hz the data holds at {fs_hz:g} Hz"
            )
        if cal.band_hz[1] > fs_hz / 2:
            print(
                f"avc: --calibration {name}: its band ends at {cal.band_hz[1]:g} Hz, the data at {fs_hz / 2:g} Hz: "
                f"{name} is calibrated up to there",
                file=sys.stderr,
            )
    channels = []
    for i, c in enumerate(adc_channels):
        volts = adc_volts[:, i].astype(np.float64)
        sensor_cal = calibrations.get(adc[c].name)
        if sensor_cal is None:
            channels.append(Channel(adc[c].name, adc[c].unit, volts * adc[c].per_volt))
        else:
            channels.append(Channel(adc[c].name, CALIBRATED_UNIT, _calibrated(sensor_cal, volts, fs_hz, times_s)))
    channels += [
        Channel(dac[a].name, dac[a].unit, dac_volts[:, i].astype(np.float64) * dac[a].per_volt)
        for i, a in enumerate(dac_channels)
    ]
    if rpm is not None:
        channels.append(Channel("rpm", "1/min", np.asarray(rpm, dtype=np.float64)))
    if gear is not None:
        channels.append(Channel("gear", "", np.asarray(gear, dtype=np.float64)))
    return TimeSeries(fs_hz, channels, start_s, comment, times_s)


def _calibrated(cal: Calibration, volts: np.ndarray, fs_hz: float, times_s: np.ndarray | None) -> np.ndarray:
    """The calibration applied to every run of samples without a gap (it works on spectra)."""
    from .design.calibration import apply

    if times_s is None:
        return apply(cal, volts, fs_hz)
    breaks = np.flatnonzero(np.diff(times_s) > 1.5 / fs_hz) + 1
    out = np.empty_like(volts)
    for run in np.split(np.arange(volts.size), breaks):
        out[run] = apply(cal, volts[run], fs_hz) if run.size > 1 else 0.0
    return out


def load_calibrations(items: Sequence[str], sensors: Sequence[str]) -> dict[str, Calibration]:
    """--calibration NAME=FILE items: each file an avc calibrate mfc result for a named sensor."""
    from .design.calibration import Calibration

    out: dict[str, Calibration] = {}
    for item in items:
        name, sep, file = item.partition("=")
        if not sep or not name or not file:
            raise InputError(f"--calibration {item!r}: give SENSOR=FILE, e.g. MPB1=mpb1_calibration.json")
        if name not in sensors:
            raise InputError(f"--calibration {item!r}: no sensor {name!r}; the sensors are {', '.join(sensors)}")
        if name in out:
            raise InputError(f"--calibration {item!r}: {name} has a calibration already")
        out[name] = Calibration.load(Path(file))
    return out


def hold(at_ticks: np.ndarray, values: np.ndarray, ticks: np.ndarray, before: float = np.nan) -> np.ndarray:
    """A value known at some ticks, held until the next, at every sample tick."""
    if at_ticks.size == 0:
        return np.full(ticks.size, before)
    i = np.searchsorted(at_ticks, ticks, side="right") - 1
    out = np.asarray(values, dtype=np.float64)[np.clip(i, 0, None)]
    # Before the first known point the first frame's value holds (it covers those samples).
    return out
