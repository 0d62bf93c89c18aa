"""A closed-loop case evaluated the way the study reports it: tone level before and after
control at every mounting point (dB re 1 um/s^2), next to the least-squares optimum of
the case's own objective, with the convergence time and the controller's cost."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from avc_sim.excitation import gear_at
from avc_sim.model import ModalModel, load_model
from avc_sim.runner import Scenario, SimResult, build_plant, run

from .controller import Algorithm, ControllerConfig, _algorithm
from .levels import accel_db, convergence_time, objective_optimum, power_sum_db, tone_phasors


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


def evaluate(name: str, scenario: Scenario, result: SimResult, after_window_s: float = 0.5) -> dict[str, Any]:
    cfg = scenario.controller
    assert cfg is not None
    fs = result.fs_hz
    n = result.sensor_volts.shape[0]
    plant = result.plant
    if plant is None:
        model = scenario.model if isinstance(scenario.model, ModalModel) else load_model(scenario.model)
        plant = build_plant(
            model, fs, scenario.sensors, scenario.actuators, scenario.chain, scenario.amplifier, scenario.ima
        )
    on = int(scenario.control_on_s * fs)
    if cfg.orders is not None:
        # The speed changes: compare with an open-loop twin over the same steady window.
        after_start, after_stop, rpm = evaluation_window(scenario, after_window_s)
        freqs = case_frequencies(scenario, rpm, 0.5 * (after_start + after_stop) / fs)
        reference = run(replace(scenario, controller=None)).sensor_volts
        before_start, before_stop = after_start, after_stop
    else:
        freqs = case_frequencies(scenario)
        reference = result.sensor_volts
        before_start, before_stop = min(int(0.1 * fs), on // 2), on
        after_start, after_stop = n - int(after_window_s * fs), n
    chain_gain = plant.chain.volts_per_m * plant.chain.response(np.array(freqs), fs)
    before_db, after_db, optimum_db = [], [], []
    objective_signals = []
    for i, f in enumerate(freqs):
        d = tone_phasors(reference, f, fs, before_start, before_stop)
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
    convergence = None if cfg.orders is not None else convergence_time(result.sensor_volts @ c0.T, freqs, fs, on)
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
        "frequencies_hz": [round(f, 3) for f in freqs],
        "actuators": list(scenario.actuators),
        "points": points,
        "convergence_s": None if convergence is None else round(convergence, 3),
        "multiplications_per_sample": result.multiplications_per_sample,
        "final_state": int(result.state[-1]),
        "evaluation_window_s": [round(after_start / fs, 3), round(after_stop / fs, 3)],
        "actuator_peak_v": round(float(np.abs(result.actuator_volts[after_start:after_stop]).max()), 2),
        "chip_counters": result.counters,
    }
