"""A closed-loop case evaluated the way the study reports it: tone level before and after
control at every mounting point (dB re 1 um/s^2), next to the least-squares optimum of
the case's own objective, with the convergence time and the controller's cost."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import tomli_w

from avc_sim.excitation import gear_at
from avc_sim.model import ModalModel, load_model
from avc_sim.runner import Plant, Scenario, SimResult, build_plant, run

from . import controller_settings
from .controller import Algorithm, ControllerConfig, _algorithm
from .levels import accel_db, convergence_time, objective_optimum, power_sum_db, tone_phasors
from .order_tracks import AccelScale, track


def objective_matrix(cfg: ControllerConfig, h: np.ndarray) -> np.ndarray:
    """C with the case's objective = ||C e||^2 at one frequency; h: (ns, na) paths there."""
    ns = h.shape[0]
    a = np.sqrt((np.abs(h) ** 2).sum(axis=1))
    algorithm = Algorithm(_algorithm(cfg.algorithm))

    def weights(members: list[int]) -> np.ndarray:
        if isinstance(cfg.weights, str) and cfg.weights == "path":
            b = np.zeros(ns)
            b[members] = a[members] / np.sum(a[members] ** 2)
            return b
        if not isinstance(cfg.weights, str):
            return np.asarray(cfg.weights, dtype=float)
        return np.ones(ns)

    if algorithm == Algorithm.SISO:
        return np.eye(ns)[[cfg.siso_sensor or 0]]
    if algorithm == Algorithm.PROJECTED:
        return np.eye(ns)[[1 if cfg.projected_virtual is None else cfg.projected_virtual]]
    if algorithm == Algorithm.MIXED:
        groups = [list(g) for g in (cfg.mix_groups or [list(range(ns))])]
        refs = list(cfg.mix_references) if cfg.mix_references is not None else [g[0] for g in groups]
        rows = []
        for g, ref in zip(groups, refs, strict=True):
            b = weights(g)
            row = np.zeros(ns)
            for s in g:
                sign = -1.0 if np.real(np.vdot(h[ref], h[s])) < 0 else 1.0
                row[s] = sign * b[s]
            rows.append(row)
        return np.array(rows)
    if algorithm == Algorithm.SWITCHED:
        members = list(cfg.switch_order) if cfg.switch_order is not None else list(range(ns))
        return np.eye(ns)[members]  # reference: the equal-weight sum over the list
    members = list(range(ns))
    return np.diag(np.sqrt(weights(members)))


def evaluation_window(scenario: Scenario, length_s: float) -> tuple[int, int, float]:
    """(start, stop, rpm) of the last window of length_s with steady, non-zero rpm (the
    end of the run when the speed is constant; the hold of a run-up), else around the top speed."""
    fs = scenario.fs_hz
    n = int(round(scenario.duration_s * fs))
    t = np.arange(n) / fs
    rpm = scenario.excitation.rpm.at(t)
    w = int(length_s * fs)
    for stop in range(n, w, -max(1, w // 4)):
        seg = rpm[stop - w : stop]
        if seg.min() > 0 and seg.max() - seg.min() < 1e-6 * max(1.0, seg.max()):
            return stop - w, stop, float(seg[0])
    top = int(np.argmax(rpm))
    start = int(np.clip(top - w // 2, 0, n - w))
    return start, start + w, float(rpm[start : start + w].mean())


def case_frequencies(scenario: Scenario, rpm: float | None = None, at_s: float | None = None) -> list[float]:
    """The controller's harmonics at a speed (default: the run's last) and the gear then."""
    cfg = scenario.controller
    assert cfg is not None
    if cfg.orders is not None:
        when = scenario.duration_s if at_s is None else at_s
        speed = rpm if rpm is not None else float(scenario.excitation.rpm.at(np.array([when]))[0])
        gear = int(gear_at(scenario.excitation, when)[0])
        return cfg.frequencies_hz(speed, gear)
    return [float(f) for f in (cfg.fixed_hz or [])]


def accel_scale(plant: Plant, fs_hz: float) -> AccelScale:
    """m/s^2 per sensor volt at each frequency: (2 pi f)^2 over the chain's gain there."""

    def scale(f_hz: np.ndarray) -> np.ndarray:
        f = np.asarray(f_hz, dtype=float)
        gain = np.abs(plant.chain.volts_per_m * plant.chain.response(f, fs_hz))
        return (2.0 * np.pi * f) ** 2 / np.maximum(gain, 1e-30)

    return scale


def plant_of(scenario: Scenario, result: SimResult) -> Plant:
    if result.plant is not None:
        return result.plant
    model = scenario.model if isinstance(scenario.model, ModalModel) else load_model(scenario.model)
    return build_plant(
        model, result.fs_hz, scenario.sensors, scenario.actuators, scenario.chain, scenario.amplifier, scenario.ima
    )


def follows_speed(scenario: Scenario) -> bool:
    return scenario.controller is not None and scenario.controller.orders is not None


def open_loop_twin(scenario: Scenario, progress: bool = False) -> SimResult:
    """The same run without the controller: the 'before' of a case whose speed changes."""
    return run(replace(scenario, controller=None), progress=progress)


def drive_limit_v(scenario: Scenario) -> float:
    """The largest drive amplitude around the operating voltage within the amplifier's rails."""
    amp = scenario.amplifier
    return float(min(amp.operating_v - amp.min_v, amp.max_v - amp.operating_v))


def tone_levels_over_time(
    x: np.ndarray, freqs: list[float], fs_hz: float, scale: AccelScale, block_s: float = 0.05
) -> tuple[np.ndarray, np.ndarray]:
    """(block centres, level (blocks, sensors)) of the power sum of the fixed tones freqs,
    dB re 1 um/s^2, in Hann blocks of block_s."""
    per_sample = np.broadcast_to(np.asarray(freqs, dtype=float), (x.shape[0], len(freqs)))
    levels = track(x, np.zeros(x.shape[0]), per_sample, fs_hz, scale, [], block_s, min_hz=0.0)
    return levels.times_s, power_sum_db(levels.levels_db, axis=1)


def configuration_toml(cfg: ControllerConfig, sensors: Sequence[str]) -> str:
    """The controller's settings as the [controller] table of a scenario or bench file."""
    return tomli_w.dumps({"controller": controller_settings.to_table(cfg, sensors)})


def evaluate(
    name: str,
    scenario: Scenario,
    result: SimResult,
    after_window_s: float = 0.5,
    reference: SimResult | None = None,
) -> dict[str, Any]:
    """The case's table. reference: the open-loop twin of a case that follows the speed
    (run here when not given); the 'before' window of a fixed-frequency case is the run's
    own time before control."""
    cfg = scenario.controller
    assert cfg is not None
    fs = result.fs_hz
    n = result.sensor_volts.shape[0]
    plant = plant_of(scenario, result)
    on = int(scenario.control_on_s * fs)
    if follows_speed(scenario):
        # The speed changes: compare with an open-loop twin over the same steady window.
        after_start, after_stop, rpm = evaluation_window(scenario, after_window_s)
        freqs = case_frequencies(scenario, rpm, 0.5 * (after_start + after_stop) / fs)
        twin = reference if reference is not None else open_loop_twin(scenario)
        before_signals = twin.sensor_volts
        before_start, before_stop = after_start, after_stop
        before_source = "the open-loop twin (the same run without control), same window"
    else:
        freqs = case_frequencies(scenario)
        before_signals = result.sensor_volts
        before_start, before_stop = min(int(0.1 * fs), on // 2), on
        after_start, after_stop = n - int(after_window_s * fs), n
        before_source = "this run before control started"
    chain_gain = plant.chain.volts_per_m * plant.chain.response(np.array(freqs), fs)
    before_db, after_db, optimum_db = [], [], []
    objective_signals = []
    for i, f in enumerate(freqs):
        d = tone_phasors(before_signals, f, fs, before_start, before_stop)
        e = tone_phasors(result.sensor_volts, f, fs, after_start, after_stop)
        h = plant.secondary(np.array([f]))[0]
        c = objective_matrix(cfg, h)
        residual = objective_optimum(h, d, c)
        before_db.append(accel_db(d, chain_gain[i], f))
        after_db.append(accel_db(e, chain_gain[i], f))
        # An exactly cancellable objective has no floor: show it at 0 dB re 1 um/s^2.
        optimum_db.append(np.maximum(accel_db(residual, chain_gain[i], f), 0.0))
        objective_signals.append(c)
    before = power_sum_db(np.array(before_db))
    after = power_sum_db(np.array(after_db))
    optimum = power_sum_db(np.array(optimum_db))
    c0 = objective_signals[0]
    convergence = None if follows_speed(scenario) else convergence_time(result.sensor_volts @ c0.T, freqs, fs, on)
    drive = result.actuator_volts[after_start:after_stop]
    algorithm = cfg.algorithm if isinstance(cfg.algorithm, str) else cfg.algorithm.name.lower()
    points = {
        p: {
            "before_db": round(float(before[s]), 2),
            "after_db": round(float(after[s]), 2),
            "change_db": round(float(after[s] - before[s]), 2),
            "optimum_db": round(float(optimum[s]), 2),
        }
        for s, p in enumerate(scenario.sensors)
    }
    return {
        "name": name,
        "algorithm": algorithm,
        "follows_speed": follows_speed(scenario),
        "configuration": configuration_toml(cfg, scenario.sensors),
        "frequencies_hz": [round(f, 3) for f in freqs],
        "actuators": list(scenario.actuators),
        "points": points,
        "convergence_s": None if convergence is None else round(convergence, 3),
        "multiplications_per_sample": result.multiplications_per_sample,
        "final_state": int(result.state[-1]),
        "evaluation_window_s": [round(after_start / fs, 3), round(after_stop / fs, 3)],
        "before_window_s": [round(before_start / fs, 3), round(before_stop / fs, 3)],
        "before_source": before_source,
        "actuator_peak_v": round(float(np.abs(drive).max()), 2),
        "drive": {
            a: {
                "peak_v": round(float(np.abs(drive[:, i]).max()), 2),
                "rms_v": round(float(np.sqrt(np.mean(drive[:, i] ** 2))), 2),
            }
            for i, a in enumerate(scenario.actuators)
        },
        "drive_limit_v": drive_limit_v(scenario),
        "chip_counters": result.counters,
    }
