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
from .binding import Algorithm, ControllerConfig, Fault, State, algorithm_code
from .levels import accel_db, convergence_time, objective_optimum, power_sum_db
from .order_tracks import AccelScale, order_frequencies, track


def objective_matrix(cfg: ControllerConfig, h: np.ndarray) -> np.ndarray:
    """C with the case's objective = ||C e||^2 at one frequency; h: (ns, na) paths there."""
    ns = h.shape[0]
    a = np.sqrt((np.abs(h) ** 2).sum(axis=1))
    algorithm = Algorithm(algorithm_code(cfg.algorithm))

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


def evaluation_window(scenario: Scenario, length_s: float, earliest_s: float = 0.0) -> tuple[int, int, float]:
    """(start, stop, mean rpm) of the last window of length_s after earliest_s with steady,
    non-zero rpm (the end of the run when the speed is constant; the hold of a run-up),
    else of the window after earliest_s over which the speed changes least."""
    fs = scenario.fs_hz
    n = int(round(scenario.duration_s * fs))
    t = np.arange(n) / fs
    rpm = scenario.excitation.rpm.at(t)
    w = max(1, int(length_s * fs))
    first = min(int(earliest_s * fs), n - w)
    best: tuple[float, int] | None = None
    for stop in range(n, first + w - 1, -max(1, w // 4)):
        seg = rpm[stop - w : stop]
        spread = float(seg.max() - seg.min()) / max(1.0, float(seg.max()))
        if seg.min() > 0 and spread < 1e-6:
            return stop - w, stop, float(seg.mean())
        if seg.min() > 0 and (best is None or spread < best[0]):
            best = (spread, stop)
    stop = best[1] if best is not None else n
    return stop - w, stop, float(rpm[stop - w : stop].mean())


def speed_changes(scenario: Scenario) -> bool:
    """Whether the controller follows a speed or gear that changes during the run."""
    if scenario.controller is None or scenario.controller.orders is None:
        return False
    exc = scenario.excitation
    rpm = exc.rpm.at(np.linspace(0.0, scenario.duration_s, 1001))
    return bool(rpm.max() - rpm.min() > 1e-6 * max(1.0, rpm.max())) or any(
        0.0 < at < scenario.duration_s for at, _ in exc.gear_changes
    )


def settle_s(scenario: Scenario) -> float:
    """Time after control starts that a report leaves to convergence: five time constants."""
    cfg = scenario.controller
    tau = cfg.tau_s if cfg is not None and cfg.tau_s else 0.02
    return 5.0 * float(tau)


def needs_twin(scenario: Scenario) -> bool:
    """An open-loop twin gives the 'before' when the speed changes, when the structure
    drifts (the window's own uncontrolled level), or no time before control is left."""
    return scenario.controller is not None and (
        speed_changes(scenario) or scenario.control_on_s < 0.1 or scenario.drift is not None
    )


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


def window_rpm(scenario: Scenario, start: int, stop: int) -> list[float] | None:
    """[lowest, highest] rpm in a window of a run that follows the speed, else None."""
    if scenario.controller is None or scenario.controller.orders is None:
        return None
    rpm = scenario.excitation.rpm.at(np.arange(start, stop) / scenario.fs_hz)
    return [round(float(rpm.min()), 1), round(float(rpm.max()), 1)]


def harmonic_phases(scenario: Scenario, n: int, freqs: list[float]) -> np.ndarray:
    """(n, harmonics) phase of every harmonic at every sample: 2 pi f k / fs for fixed tones,
    the running integral of each order's frequency when the controller follows orders."""
    cfg = scenario.controller
    if cfg is not None and cfg.orders is not None and speed_changes(scenario):
        _, per_sample, _ = order_frequencies(scenario, n)
        return 2.0 * np.pi * np.cumsum(per_sample, axis=0) / scenario.fs_hz
    k = np.arange(n)[:, None]
    return 2.0 * np.pi * np.asarray(freqs, dtype=float)[None, :] * k / scenario.fs_hz


def phase_phasors(x: np.ndarray, phase: np.ndarray, start: int, stop: int) -> np.ndarray:
    """Complex amplitude of the tone with this phase in samples [start, stop) of every column."""
    return 2.0 * (x[start:stop] * np.exp(-1j * phase[start:stop])[:, None]).mean(axis=0)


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
    """The case's table. reference: the open-loop twin (run here when needs_twin and not
    given). The 'after' window lies after control start plus settle_s: the run's end, or
    with a changing speed its last steady stretch (else where it changes least); tones
    are demodulated along each order's own phase, so a changing speed is followed."""
    cfg = scenario.controller
    assert cfg is not None
    fs = result.fs_hz
    n = result.sensor_volts.shape[0]
    plant = plant_of(scenario, result)
    on = int(scenario.control_on_s * fs)
    earliest = min(scenario.control_on_s + settle_s(scenario), 0.5 * (scenario.control_on_s + scenario.duration_s))
    length = min(after_window_s, scenario.duration_s - earliest)
    changing = speed_changes(scenario)
    if changing:
        after_start, after_stop, rpm = evaluation_window(scenario, length, earliest)
        freqs = case_frequencies(scenario, rpm, 0.5 * (after_start + after_stop) / fs)
    else:
        after_start, after_stop = n - int(length * fs), n
        freqs = case_frequencies(scenario)
    if needs_twin(scenario):
        twin = reference if reference is not None else open_loop_twin(scenario)
        before_signals = twin.sensor_volts
        before_start, before_stop = after_start, after_stop
        before_source = "the open-loop twin (the same run without control), same window"
    else:
        before_signals = result.sensor_volts
        before_start, before_stop = min(int(0.1 * fs), on // 2), on
        before_source = "this run before control started"
    # A sensor failed by the window's end is out of the objective, as the controller
    # drops it: the optimum is that of the sensors still there.
    failed_names = failed_sensors(scenario, after_stop)
    failed = [scenario.sensors.index(name) for name in failed_names]
    phases = harmonic_phases(scenario, n, freqs)
    chain_gain = plant.chain.volts_per_m * plant.chain.response(np.array(freqs), fs)
    before_db, after_db, optimum_db = [], [], []
    objective_signals = []
    for i, f in enumerate(freqs):
        d = phase_phasors(before_signals, phases[:, i], before_start, before_stop)
        e = phase_phasors(result.sensor_volts, phases[:, i], after_start, after_stop)
        # A drifting structure: the optimum for the paths as they are in the window.
        h = plant.secondary(np.array([f]), scenario.drift, 0.5 * (after_start + after_stop) / fs)[0]
        c = objective_matrix(cfg, h)
        if failed and np.any(np.delete(c, failed, axis=1)):
            c = c.copy()
            c[:, failed] = 0.0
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
    convergence = None if changing else convergence_time(result.sensor_volts @ c0.T, freqs, fs, on)
    drive = result.actuator_volts[after_start:after_stop]
    faulted = np.flatnonzero(result.state[on:] == State.FAULTED)
    fault_at = on + int(faulted[0]) if faulted.size else n
    # The controller's own drive: from control on to a fault (after it the output is off).
    controlled = result.actuator_volts[on:fault_at] if on < fault_at else result.actuator_volts[:0]
    limit = drive_limit_v(scenario)
    objective_change = float(np.sum(10 ** (after / 10)) / max(np.sum(10 ** (before / 10)), 1e-300))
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
    notes = sensor_notes(
        scenario,
        points,
        failed_names,
        result.sensor_volts,
        (after_start, after_stop),
        before_signals,
        (before_start, before_stop),
        (on, fault_at),
    )
    if fault_at < n:
        notes.insert(0, fault_note(scenario, result, fault_at))
    return {
        "name": name,
        "algorithm": algorithm,
        "speed_changes": changing,
        "configuration": configuration_toml(cfg, scenario.sensors),
        "frequencies_hz": [round(f, 3) for f in freqs],
        "actuators": list(scenario.actuators),
        "points": points,
        "convergence_s": None if convergence is None else round(convergence, 3),
        "convergence_note": (
            "the objective fell by less than 1 dB: no convergence to time"
            if convergence is None and not changing and objective_change > 10 ** (-1.0 / 10)
            else None
        ),
        "multiplications_per_sample": result.multiplications_per_sample,
        "final_state": int(result.state[-1]),
        "evaluation_window_s": [round(after_start / fs, 3), round(after_stop / fs, 3)],
        "window_rpm": window_rpm(scenario, after_start, after_stop),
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
        "drive_limit_v": limit,
        # Over the controlled run to a fault, not only the window: how close the drive came
        # to the limit, and how long it sat there (the core holds it at the limit, never past).
        "drive_run": {
            a: {
                "peak_v": round(float(np.abs(u).max()) if u.size else 0.0, 2),
                "seconds_at_limit": round(float(np.count_nonzero(np.abs(u) >= 0.99 * limit)) / fs, 4),
            }
            for a, u in zip(scenario.actuators, controlled.T, strict=True)
        },
        "chip_counters": result.counters,
        "faulted_at_s": round(fault_at / fs, 4) if fault_at < n else None,
        "notes": notes,
    }


def fault_note(scenario: Scenario, result: SimResult, fault_at: int) -> str:
    """What the output did after the controller latched a fault at sample fault_at."""
    fs = result.fs_hz
    latched = [bits for t, bits in result.fault_log if bits]
    names = [f.name.lower().replace("_", " ") for f in Fault if f.name and latched and latched[0] & f.value]
    after = result.actuator_volts[fault_at:]
    v_dc = scenario.amplifier.operating_v
    off = bool(after.size) and bool(np.all(np.abs(after + v_dc) < 1e-3 * max(v_dc, 1.0)))
    what = (
        f"shut its output down: from then the amplifier sits at 0 V, {v_dc:g} V below the operating point, and the "
        "drive figures of the after window are that, not the controller's"
        if off
        else "faded its output out"
    )
    return f"the controller faulted at {fault_at / fs:.3f} s ({', '.join(names) or 'a fault'}) and {what}"


def rail_samples(volts: np.ndarray, scenario: Scenario) -> np.ndarray:
    """Per sensor, which samples the ADC read at a rail (code 0 or 4095): volts as the
    kernel gives them, the mid-code value less the bias."""
    chain = scenario.chain
    lsb = chain.adc_vref_v / 4096.0
    low, high = 0.5 * lsb - chain.bias_v, 4095.5 * lsb - chain.bias_v
    return (np.abs(volts - low) < 0.25 * lsb) | (np.abs(volts - high) < 0.25 * lsb)


def failed_sensors(scenario: Scenario, stop: int) -> list[str]:
    """The sensors whose fault starts before sample stop."""
    return [name for name, (_, at) in scenario.sensor_faults.items() if at * scenario.fs_hz < stop]


def sensor_notes(
    scenario: Scenario,
    points: dict[str, dict[str, Any]],
    failed: list[str],
    volts: np.ndarray,
    after_span: tuple[int, int],
    before: np.ndarray,
    before_span: tuple[int, int],
    controlled: tuple[int, int],
) -> list[str]:
    """What a reader must know about a point's levels, marked on the point too: a sensor
    in failed (its fault starts before the after window ends: its level is the fault's,
    not a reduction); one that the ADC read at its rails in either window (volts: the
    run's sensor volts; its levels there are clipped); one read at its rails elsewhere
    in the run (adc_rail_s, on every point), with the part of it while the controller ran
    (controlled: control on to a fault)."""
    fs = scenario.fs_hz
    notes: list[str] = []
    elsewhere: list[tuple[str, float, float]] = []
    at_rails = rail_samples(volts, scenario)
    before_rails = rail_samples(before[before_span[0] : before_span[1]], scenario)
    for s, name in enumerate(scenario.sensors):
        p = points[name]
        p["adc_rail_s"] = round(float(np.count_nonzero(at_rails[:, s])) / fs, 4)
        if name in failed:
            fault = scenario.sensor_faults[name]
            p["failed"] = {"kind": fault[0], "at_s": fault[1]}
            which = "levels are" if fault[1] * fs < before_span[1] else "after level is"
            notes.append(
                f"{name} failed ({fault[0]}) at {fault[1]:g} s: its {which} the fault's, not the structure's, "
                "and the optimum leaves it out"
            )
            continue
        clipped_after = int(np.count_nonzero(at_rails[after_span[0] : after_span[1], s]))
        clipped_before = int(np.count_nonzero(before_rails[:, s]))
        if clipped_after or clipped_before:
            p["clipped"] = True
            spans = [
                f"{count / (stop - start):.0%} of the {which} window"
                for which, count, (start, stop) in (
                    ("before", clipped_before, before_span),
                    ("after", clipped_after, after_span),
                )
                if count
            ]
            notes.append(
                f"{name} at the ADC's rails for {' and '.join(spans)}: its level there is clipped "
                "(the sensor chain's gain is too high for this disturbance)"
            )
        elif p["adc_rail_s"] > 0:
            running = float(np.count_nonzero(at_rails[controlled[0] : controlled[1], s])) / fs
            elsewhere.append((name, p["adc_rail_s"], running))
    if elsewhere:
        all_running = all(abs(total - running) < 1e-4 + 0.5 / fs for _, total, running in elsewhere)  # total: rounded
        listed = ", ".join(
            f"{name} {total:.2f} s" + ("" if all_running else f" ({running:.2f} s with the controller running)")
            for name, total, running in elsewhere
        )
        notes.append(
            f"at the ADC's rails outside the windows: {listed} of the run"
            + (", all of it with the controller running" if all_running else "")
        )
    return notes
