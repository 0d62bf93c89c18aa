"""`avc demo`: the study's controller case on the simulated demonstration gearbox.

3rd gear rig excitation with the study's tones (1958, 2500, 2936, 4056 Hz) on the
coupled gearbox (housing and gear train, the excitation inside the train), control at
2500 Hz with one actuator at P4, every multi-point strategy of the study in closed loop
through the firmware; then all four tones at once, and two actuators (clutch-case P5
plus transverse-case P4). P4 and P5 + P4 are `avc place attenuation`'s single and pair
for the four tones on this gearbox (the study's P10 suits its own housing). Each case is reported
next to the least-squares optimum of its own objective (docs/CONTROL.md section 7).

With bench=True the same cases run as a bench would see them (docs/CONTROL.md section 9):
the controller's table from the simulated stepped-sine identification instead of the
exact path, more sensor and broadband noise, and the structure a little softer and the
actuator a little weaker than when the table was measured.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from avc_sim.drift import Drift
from avc_sim.excitation import Broadband, Excitation, Tones
from avc_sim.identification import SteppedSine, identify
from avc_sim.model import load_model
from avc_sim.runner import MOUNTING_POINTS, Scenario, run

from .binding import ControllerConfig
from .cases import evaluate
from .levels import tone_phasors
from .report import case_table, clear_previous, write_case, write_report

STUDY_TONES = (1958.0, 2500.0, 2936.0, 4056.0)
CONTROL_HZ = 2500.0
CLUTCH = [0, 1, 2]  # MPF1-3
TRANSVERSE = [3, 4, 5, 6]  # MPB1-4

# The bench-realistic set (docs/CONTROL.md section 9): assumptions, not the study's figures.
BENCH_BROADBAND_N_RMS = 0.05  # per excitation point, white to Nyquist: five times the ideal set's
BENCH_SENSOR_NOISE_V_RMS = 1e-3  # at the ADC input: three times the ideal chain's 0.3 mV
# Since the identification the housing warmed up (every mode 0.3 % lower) and the stack
# gives 10 % less force per volt (d33 falls with DC bias and temperature).
BENCH_CHANGE = Drift(start_s=0.0, duration_s=1e-3, frequency_percent=-0.3, actuator_gain=0.9)
BENCH_IDENTIFICATION = SteppedSine()  # the defaults of `avc identify`


def base_scenario(seconds: float) -> Scenario:
    return Scenario(
        model=load_model(),
        duration_s=seconds,
        control_on_s=0.3,
        sensors=MOUNTING_POINTS,
        actuators=("P4",),
        excitation=Excitation(
            tones=Tones(freqs_hz=STUDY_TONES, force_n=(3.0, 3.0, 3.0, 3.0)), broadband=Broadband(0.01)
        ),
    )


def bench_scenario(ideal: Scenario) -> Scenario:
    """The ideal case as a bench sees it: its table identified on the quiet structure, then
    run with more noise on a structure that has changed since."""
    _, table = identify(ideal, BENCH_IDENTIFICATION)
    return replace(
        ideal,
        table=(BENCH_IDENTIFICATION.freqs_hz(), table),
        excitation=replace(ideal.excitation, broadband=Broadband(BENCH_BROADBAND_N_RMS)),
        chain=replace(ideal.chain, noise_v_rms=BENCH_SENSOR_NOISE_V_RMS),
        drift=BENCH_CHANGE,
    )


def transmissibility(scenario: Scenario, measured: int, virtual: int) -> complex:
    """T_vp at the control frequency from an open-loop recording (docs/TOOLS.md 1: G_pv / G_pp)."""
    open_loop = run(replace(scenario, duration_s=0.6, controller=None))
    fs = open_loop.fs_hz
    d = tone_phasors(open_loop.sensor_volts, CONTROL_HZ, fs, int(0.1 * fs), open_loop.sensor_volts.shape[0])
    return complex(d[virtual] / d[measured])


def cases(seconds: float) -> list[tuple[str, Scenario, Any]]:
    """(name, scenario, transmissibility) per case. Two actuators: with path weights the two
    directions of the update can differ many-fold in rate; the matrix step (the default)
    gives both tau_s."""
    base = base_scenario(seconds)
    one = ControllerConfig(n_sensors=7, fixed_hz=(CONTROL_HZ,), tau_s=0.1)
    t_vp = transmissibility(base, measured=6, virtual=0)
    ratio = (np.array([100.0, 9000.0]), np.array([t_vp, t_vp]))
    return [
        ("SIMO equal weights", replace(base, controller=replace(one, algorithm="simo")), None),
        ("SIMO path weights", replace(base, controller=replace(one, algorithm="simo", weights="path")), None),
        (
            "switched 1 ms",
            replace(base, controller=replace(one, algorithm="switched", switch_period_s=0.001, tau_s=0.3)),
            None,
        ),
        (
            "switched 0.1 s",
            replace(
                base,
                duration_s=seconds + 1.5,
                controller=replace(one, algorithm="switched", switch_period_s=0.1, tau_s=0.3),
            ),
            None,
        ),
        ("mixed clutch case", replace(base, controller=replace(one, algorithm="mixed", mix_groups=[CLUTCH])), None),
        (
            "mixed transverse case",
            replace(base, controller=replace(one, algorithm="mixed", mix_groups=[TRANSVERSE])),
            None,
        ),
        (
            "projected MPB4 -> MPF1",
            replace(base, controller=replace(one, algorithm="projected", projected_measured=6, projected_virtual=0)),
            ratio,
        ),
        (
            "SIMO all four tones",
            replace(base, controller=replace(one, algorithm="simo", weights="path", fixed_hz=STUDY_TONES)),
            None,
        ),
        (
            "two actuators P5 + P4",
            replace(
                base,
                actuators=("P5", "P4"),
                duration_s=seconds + 5.0,
                controller=replace(one, n_actuators=2, algorithm="simo", weights="path", tau_s=0.02),
            ),
            None,
        ),
    ]


def bench_cases(seconds: float) -> list[tuple[str, Scenario, Any]]:
    """The ideal cases on the bench, and SIMO path weights once more with path tracking.
    The projected case's transmissibility comes from the bench's own open-loop recording."""
    out = []
    for name, ideal, ratio in cases(seconds):
        scenario = bench_scenario(ideal)
        if ratio is not None:
            t_vp = transmissibility(replace(scenario, controller=None), measured=6, virtual=0)
            ratio = (np.array([100.0, 9000.0]), np.array([t_vp, t_vp]))
        out.append((name, scenario, ratio))
        if name == "SIMO path weights":
            assert scenario.controller is not None
            tracked = replace(scenario, controller=replace(scenario.controller, path_tracking="online"))
            out.append(("SIMO path weights, path tracking", tracked, None))
    return out


def run_demo(out: Path, seconds: float = 2.5, progress: bool = True, bench: bool = False) -> dict[str, Any]:
    out.mkdir(parents=True, exist_ok=True)
    clear_previous(out)
    reports = []
    chosen = bench_cases(seconds) if bench else cases(seconds)
    for name, scenario, ratio in tqdm(chosen, desc="cases", disable=not progress):
        result = run(scenario, transmissibility=ratio)
        case = evaluate(name, scenario, result)
        write_case(out, case, scenario, result)
        reports.append(case)
    title = (
        "AVC demo: the study's 2500 Hz case on the simulated demonstration gearbox "
        "(3rd gear rig tones, actuator at P4, firmware in the loop)"
    )
    settings: dict[str, Any] = {"tones_hz": list(STUDY_TONES), "control_hz": CONTROL_HZ}
    if bench:
        title += ", as a bench sees it: identified table, noise, a changed structure"
        settings["bench"] = {
            "table": "simulated stepped-sine identification (avc identify defaults: 1024 points 300-6000 Hz, "
            "20 V, 0.1 s settle, 0.1 s measure), gearbox at rest",
            "broadband_n_rms_per_excitation_point": BENCH_BROADBAND_N_RMS,
            "sensor_noise_v_rms": BENCH_SENSOR_NOISE_V_RMS,
            "modes_since_identification_percent": BENCH_CHANGE.frequency_percent,
            "actuator_gain_since_identification": BENCH_CHANGE.actuator_gain,
        }
    write_report(out, 20000.0, reports, title, settings)
    return {"fs_hz": 20000.0, "bench": bench, "cases": reports}


def format_results(results: dict[str, Any]) -> str:
    return "\n\n".join(case_table(c) for c in results["cases"])
