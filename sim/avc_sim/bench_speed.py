"""`avc bench speed`: attenuation of the mesh orders through a run-up with the speed taken
from each of the board's sources, against the same run with the exact speed.

The run-up: 3rd gear, 1000 to 5000 1/min in 90 s, the first two orders of the engaged
gear's mesh, SIMO on every mounting point, the firmware in the loop (drivers, chips,
speed tracker). Each order's level is measured by order tracking: the sensor signal
demodulated with the exact shaft phase (2 pi x order x teeth x revolutions), averaged
over 0.1 s windows; residual_db is the controlled level over the uncontrolled one (the
same primary without control) in the steady middle of the ramp, summed over sensors.
It runs on the demonstration housing alone (``housing-demo``), where its targets and
the stale-reference case were set.

Cases:
- exact: the profile's rpm given to the controller (as a host in the loop would, with
  no latency): ideal_residual_db of the others;
- can: the bench's CAN frames, 100 Hz, 0.25 1/min resolution, 2 ms old, through the
  firmware's CAN tracker; target within 3 dB of exact, no fault;
- tach: 1 pulse per revolution, 1 us rms edge jitter, through the tachometer tracker;
  target within 1 dB of exact, no fault;
- can-silent: the bench falls silent for 0.5 s; SPEED_LOST within the configured
  timeout, no divergence, control restarted (clear, start) once frames are back, and
  the residual after the restart;
- can-gear-change: 3rd to 4th gear mid-ramp, the gear in the CAN frames; followed
  without a fault, the residual measured in 4th gear.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from avc.binding import ControllerConfig, Fault, bench_source

from .excitation import Excitation, GearMesh, RpmProfile, gear_at
from .model import load_model
from .runner import Scenario, SimResult, model_gearbox, run
from .speed import CanBench, SpeedSignals, Tachometer, bench_dbc

# Times as fractions of the run (90 s for the study's run-up; tests run a shorter, steeper one).
WINDOW = (1.0 / 3.0, 2.0 / 3.0)  # the steady middle of the ramp
SILENCE = (40.0 / 90.0, 0.5)  # start as a fraction, length in s
RESTART = 41.0 / 90.0
GEAR_CHANGE = 0.5
TARGETS_DB = {"can": 3.0, "tach": 1.0}


def ramp(duration_s: float) -> RpmProfile:
    return RpmProfile((0.0, duration_s), (1000.0, 5000.0))


@dataclass(frozen=True)
class Case:
    name: str
    source: str  # the board's: exact (rpm array), can, tach
    gear_change: bool = False
    silent: bool = False
    slow: bool = False

    def gear_change_s(self, duration_s: float) -> float | None:
        return GEAR_CHANGE * duration_s if self.gear_change else None

    def silences(self, duration_s: float) -> tuple[tuple[float, float], ...]:
        start = SILENCE[0] * duration_s
        return ((start, start + SILENCE[1]),) if self.silent else ()

    def restart_s(self, duration_s: float) -> tuple[float, ...]:
        return (RESTART * duration_s,) if self.silent else ()


CASES = (
    Case("exact", "exact"),
    Case("can", "can"),
    Case("tach", "tach"),
    Case("can-silent", "can", silent=True),
    Case("exact-gear-change", "exact", gear_change=True),
    Case("can-gear-change", "can", gear_change=True),
    # What the tracking is for: frames at 10 Hz, 50 ms old, taken as they come (no
    # latency compensation, a slow estimate): shows the measure sees a poor reference.
    Case("can-10hz-stale", "can", slow=True),
)


def controller(n_sensors: int, gearbox: Any) -> ControllerConfig:
    return ControllerConfig(
        n_sensors=n_sensors,
        algorithm="simo",
        weights="path",
        orders=(1.0, 2.0),
        mesh="gear",
        gearbox=gearbox,
        gear=3,
        tau_s=0.05,
    )


def scenario_of(case: Case, duration_s: float, fs_hz: float = 20000.0) -> Scenario:
    model = load_model("housing-demo")
    base = Scenario(model=model, fs_hz=fs_hz, duration_s=duration_s, control_on_s=1.0)
    change = case.gear_change_s(duration_s)
    changes = ((change, 4),) if change is not None else ()
    exc = Excitation(mesh=GearMesh(gear=3, torque_nm=150.0), rpm=ramp(duration_s), gear_changes=changes)
    signals = SpeedSignals(
        tachometer=Tachometer(pulses_per_rev=1.0, jitter_s=1e-6),
        can=CanBench(period_s=0.1 if case.slow else 0.01, latency_s=0.05 if case.slow else 0.002),
        silences=case.silences(duration_s),
    )
    board = None
    if case.source in ("can", "tach"):
        board = bench_source(
            case.source,
            bench_dbc(),
            "BenchSpeed.InputShaftSpeed",
            "BenchSpeed.EngagedGear",
            can_latency_s=0.0 if case.slow else 0.002,
            tracking_s=1.0 if case.slow else 0.02,
            timeout_s=0.25,
            tach_pulses_per_rev=1.0,
        )
    return replace(
        base,
        excitation=exc,
        controller=controller(len(base.sensors), model_gearbox(model)),
        board_speed=board,
        bench_signals=signals,
        restart_s=case.restart_s(duration_s),
    )


def order_levels(
    result: SimResult, exc: Excitation, teeth: list[int], order: float, window: tuple[float, float]
) -> tuple[float, float]:
    """Mean square of an order's amplitude over sensors and 0.1 s windows, controlled and
    uncontrolled, in V^2: demodulated with the exact shaft phase of the engaged gear."""
    fs = result.fs_hz
    n0, n1 = int(window[0] * fs), int(window[1] * fs)
    t = np.arange(n0, n1) / fs
    revs = exc.rpm.revolutions_at(t)
    z = np.asarray(teeth, dtype=float)[gear_at(exc, t) - 1]
    carrier = np.exp(-2j * np.pi * order * z * revs)
    block = int(0.1 * fs)
    out = []
    for y in (result.sensor_volts[n0:n1], result.primary_volts[n0:n1]):
        demod = y * carrier[:, None]
        m = (demod.shape[0] // block) * block
        amp = 2.0 * demod[:m].reshape(-1, block, demod.shape[1]).mean(axis=1)
        out.append(float(np.mean(np.abs(amp) ** 2)))
    return out[0], out[1]


def _fault_names(bits: int) -> list[str]:
    return [f.name for f in Fault if f.name and bits & f.value]


def measure(duration_s: float = 90.0, progress: bool = False) -> dict[str, Any]:
    from tqdm import tqdm

    model = load_model("housing-demo")
    teeth = list(model.gears.pinion_teeth)
    results: dict[str, tuple[Case, Scenario, SimResult]] = {}
    for case in tqdm(CASES, desc="bench speed", unit="run", disable=not progress):
        sc = scenario_of(case, duration_s)
        results[case.name] = (case, sc, run(sc))
    window = (WINDOW[0] * duration_s, WINDOW[1] * duration_s)
    rows: list[dict[str, Any]] = []

    def residual(name: str, order: float, span: tuple[float, float]) -> float:
        _, sc, res = results[name]
        controlled, open_loop = order_levels(res, sc.excitation, teeth, order, span)
        return 10.0 * np.log10(controlled / open_loop)

    for name, (case, _sc, res) in results.items():
        if case.source == "exact":
            continue
        faults = sorted({f for _, bits in res.fault_log for f in _fault_names(bits)})
        ideal_name = "exact-gear-change" if case.gear_change else "exact"
        change = case.gear_change_s(duration_s)
        restart = case.restart_s(duration_s)
        for order in (1.0, 2.0):
            row: dict[str, Any] = {"case": name, "source": case.source, "order": int(order)}
            if change is not None:
                span = (change + 2.0, min(change + 15.0, duration_s))
                row["gear"] = 4
            elif restart:
                span = (restart[0] + 2.0, min(restart[0] + 15.0, duration_s))
            else:
                span = window
            row["window_s"] = [round(span[0], 3), round(span[1], 3)]
            row["residual_db"] = round(residual(name, order, span), 3)
            row["ideal_residual_db"] = round(residual(ideal_name, order, span), 3)
            row["faults"] = faults
            plain = not case.silent and not case.gear_change and not case.slow
            target = TARGETS_DB.get(case.source) if plain else None
            if target is not None:
                row["target_db"] = target
                row["met"] = row["residual_db"] - row["ideal_residual_db"] <= target and not faults
            rows.append(row)
        if case.silent:
            lost_span = (case.silences(duration_s)[0][0], restart[0])
            while_lost = [residual(name, order, lost_span) for order in (1.0, 2.0)]
            for row, level in zip(rows[-2:], while_lost, strict=True):
                row["residual_while_lost_db"] = round(level, 3)
            rows[-1].update(_silence_figures(case, res, duration_s))
    return {
        "runup": {"gear": 3, "rpm": [1000.0, 5000.0], "seconds": duration_s, "window_s": list(window)},
        "cases": rows,
    }


def _silence_figures(case: Case, res: SimResult, duration_s: float) -> dict[str, Any]:
    """When the loss was seen (the controller starts to fade) and whether control runs
    again after the restart."""
    fs = res.fs_hz
    silence = case.silences(duration_s)[0]
    restart = case.restart_s(duration_s)[0]
    start = silence[0]
    state = res.state
    fading = np.flatnonzero((state[int(start * fs) :] == 3) | (state[int(start * fs) :] == 4))
    lost_after = float(fading[0] / fs) if fading.size else None
    running_after = bool(np.any(state[int((restart + 1.0) * fs) :] == 2))
    return {
        "silence_s": [round(silence[0], 3), round(silence[1], 3)],
        "restart_s": round(restart, 3),
        "speed_lost_after_s": None if lost_after is None else round(lost_after, 4),
        "running_after_restart": running_after,
    }


def format_report(report: dict[str, Any]) -> str:
    r = report["runup"]
    lines = [
        f"run-up in gear {r['gear']}, {r['rpm'][0]:.0f} to {r['rpm'][1]:.0f} 1/min in {r['seconds']:.0f} s; "
        "residual: controlled / uncontrolled order level, summed over sensors",
        f"{'case':<18}{'order':>6}{'window s':>14}{'residual dB':>13}{'exact dB':>10}{'diff':>7}  faults / notes",
    ]
    for row in report["cases"]:
        diff = row["residual_db"] - row["ideal_residual_db"]
        notes = ",".join(row["faults"]) or "none"
        if "target_db" in row:
            notes += f"; target {row['target_db']:.0f} dB: {'met' if row['met'] else 'NOT MET'}"
        if "residual_while_lost_db" in row:
            notes += f"; {row['residual_while_lost_db']:+.2f} dB from the silence to the restart"
        if "speed_lost_after_s" in row:
            notes += (
                f"; SPEED_LOST {row['speed_lost_after_s']} s into the silence, "
                f"{'running' if row['running_after_restart'] else 'NOT running'} after the restart"
            )
        w = row["window_s"]
        lines.append(
            f"{row['case']:<18}{row['order']:>6}{w[0]:>7.1f}-{w[1]:<6.1f}{row['residual_db']:>13.2f}"
            f"{row['ideal_residual_db']:>10.2f}{diff:>7.2f}  {notes}"
        )
    return "\n".join(lines)
