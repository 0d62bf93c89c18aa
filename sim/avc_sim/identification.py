"""The board's stepped-sine identification of the secondary path, simulated: the same
drive (amplitude, settle and measure times, frequency points as `avc identify` uses),
through the same chips and plant as control, with the gearbox at rest (sensor noise and
a small broadband background only). Its result carries what a bench table carries:
noise, the previous point's decaying response near lightly damped modes, quantisation.

The estimate at each point is H = 2 <e e^{-j theta}> / A over the measure window, the
drive u = A cos theta in amplifier volts around V_DC and the sensor read at the same
sample: the controller's own convention (docs/CONTROL.md section 2).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, replace

import numpy as np

from avc.binding import IdentifySettings

from .excitation import Broadband, Excitation
from .runner import Scenario, run

_BOARD = IdentifySettings()  # what `avc identify` asks the board for


@dataclass(frozen=True)
class SteppedSine:
    points: int = _BOARD.points
    f_start_hz: float = _BOARD.f_start_hz
    f_stop_hz: float = _BOARD.f_stop_hz
    amplitude_v: float = _BOARD.amplitude_v
    settle_s: float = _BOARD.settle_s
    measure_s: float = _BOARD.measure_s
    background_n_rms: float = 0.002  # broadband force per bearing with the gearbox at rest
    seed: int = 11

    def freqs_hz(self) -> np.ndarray:
        return np.geomspace(self.f_start_hz, self.f_stop_hz, self.points)


def drive(settings: SteppedSine, fs_hz: float) -> tuple[np.ndarray, np.ndarray, list[tuple[int, int]]]:
    """(u (n,), phase (n,), per point its measure window [start, stop)) of the sweep."""
    settle = int(round(settings.settle_s * fs_hz))
    measure = int(round(settings.measure_s * fs_hz))
    per_point = settle + measure
    freqs = settings.freqs_hz()
    increments = np.repeat(2.0 * np.pi * freqs / fs_hz, per_point)
    phase = np.concatenate([[0.0], np.cumsum(increments)[:-1]])  # continuous from point to point
    windows = [(i * per_point + settle, (i + 1) * per_point) for i in range(freqs.size)]
    return settings.amplitude_v * np.cos(phase), phase, windows


_CACHE: dict[str, tuple[np.ndarray, np.ndarray]] = {}


def identify(scenario: Scenario, settings: SteppedSine | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(freqs (F,), H (F, n_sensors, n_actuators)) of the scenario's plant, one actuator
    at a time, as the board would measure it; cached per plant and settings."""
    settings = settings or SteppedSine()
    key = _key(scenario, settings)
    if key in _CACHE:
        return _CACHE[key]
    fs = scenario.fs_hz
    u, phase, windows = drive(settings, fs)
    na = len(scenario.actuators)
    quiet = Excitation(broadband=Broadband(settings.background_n_rms), seed=settings.seed)
    h = np.empty((settings.points, len(scenario.sensors), na), dtype=complex)
    for a in range(na):
        drives = np.zeros((u.size, na), dtype=np.float32)
        drives[:, a] = u
        sweep = replace(
            scenario, controller=None, duration_s=u.size / fs, excitation=quiet, drift=None,
            path_phase_error_deg=0.0, path_gain_error=1.0, sensor_faults={}, actuator_dead_s={},
        )  # fmt: skip
        result = run(sweep, drive=drives)
        e = result.sensor_volts.astype(np.float64)
        for i, (start, stop) in enumerate(windows):
            carrier = np.exp(-1j * phase[start:stop])
            h[i, :, a] = 2.0 * (e[start:stop] * carrier[:, None]).mean(axis=0) / settings.amplitude_v
    _CACHE[key] = (settings.freqs_hz(), h)
    return _CACHE[key]


def _key(scenario: Scenario, settings: SteppedSine) -> str:
    model = scenario.model
    model_id = getattr(model, "source_digest", None) or repr(model if isinstance(model, str) else id(model))
    text = json.dumps(
        [model_id, scenario.fs_hz, scenario.sensors, scenario.actuators, repr(scenario.chain), repr(scenario.amplifier),
         repr(scenario.ima), scenario.bus_pipeline, asdict(settings)],
        default=str,
    )  # fmt: skip
    return hashlib.sha256(text.encode()).hexdigest()
