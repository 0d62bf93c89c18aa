"""`avc bench robustness`: adaptation against a plant that is not what its table says.

Each case runs SIMO, switched and mixed error with path tracking off and on, on the
demonstration gearbox at one fixed tone, and reports the objective at the run's end and
its least-squares optimum for the plant as it is then (docs/CONTROL.md section 8):

- a table 150 degrees off: the controller's table rotated, the plant unchanged;
- 2 % modal drift over 60 s: every mode of the structure moves down by 2 %, which takes
  the 2513 Hz mode through the 2500 Hz tone and turns the paths there by about 180 deg;
- actuator gain x0.3: the stack gives 0.3 of the force per volt the table was measured with;
- two unequal actuators (P1 + P10, their paths about 20 dB apart at the tone).

Levels are the case's objective (the sum of the weighted tone powers the algorithm
minimises, with the weights of its own objective), in dB re its level without control
in the same window (the open-loop twin of the run, drift included).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from tqdm import tqdm

from avc.cases import harmonic_phases, objective_matrix, objective_optimum, phase_phasors
from avc.controller import ControllerConfig, Fault

from .drift import Drift
from .excitation import Broadband, Excitation, Tones
from .model import load_model
from .runner import Scenario, SimResult, run

TONE_HZ = 2500.0
TAU_S = 0.05
WINDOW_S = 1.0  # the evaluation window: the run's last second
ALGORITHMS = ("simo", "switched", "mixed")
MIX_GROUPS = {1: [[0, 1, 2], [3, 4, 5, 6]], 2: [[0, 1, 2], [3, 4], [5, 6]]}


@dataclass(frozen=True)
class Case:
    name: str
    actuators: tuple[str, ...] = ("P10",)
    duration_s: float = 10.0
    phase_error_deg: float = 0.0
    gain_error: float = 1.0  # the table's gain over the plant's
    drift: Drift | None = None


CASES = (
    Case("table 150 deg off", phase_error_deg=150.0),
    Case(
        "2 % modal drift over 60 s", duration_s=66.0, drift=Drift(start_s=5.0, duration_s=60.0, frequency_percent=-2.0)
    ),
    Case("actuator gain x0.3", gain_error=1.0 / 0.3),
    Case("two unequal actuators", actuators=("P1", "P10")),
)


def scenario_of(case: Case, algorithm: str, tracking: str) -> Scenario:
    cfg = ControllerConfig(
        n_sensors=7, n_actuators=len(case.actuators), algorithm=algorithm, weights="path", fixed_hz=(TONE_HZ,),
        tau_s=TAU_S, path_tracking=tracking,
        # Mixed: more groups than actuators (one group per actuator would be signals the
        # actuators cancel down to the noise): the front and the back mounting points, the
        # back split in two for two actuators.
        mix_groups=(MIX_GROUPS[len(case.actuators)] if algorithm == "mixed" else None),
    )  # fmt: skip
    return Scenario(
        model=load_model(None), duration_s=case.duration_s, control_on_s=0.3, actuators=case.actuators,
        excitation=Excitation(tones=Tones(freqs_hz=(TONE_HZ,), force_n=(3.0,)), broadband=Broadband(0.005)),
        controller=cfg if algorithm else None, path_phase_error_deg=case.phase_error_deg,
        path_gain_error=case.gain_error, drift=case.drift,
    )  # fmt: skip


def path_at_end(scenario: Scenario, result: SimResult) -> np.ndarray:
    """The plant's secondary path at the tone as it is in the evaluation window (ns, na)."""
    assert result.plant is not None
    return result.plant.secondary(np.array([TONE_HZ]), scenario.drift, scenario.duration_s - 0.5 * WINDOW_S)[0]


def measure_case(case: Case, scenario: Scenario, result: SimResult, twin: SimResult) -> dict[str, Any]:
    cfg = scenario.controller
    assert cfg is not None
    fs = result.fs_hz
    n = result.sensor_volts.shape[0]
    start = n - int(WINDOW_S * fs)
    phase = harmonic_phases(scenario, n, [TONE_HZ])[:, 0]
    d = phase_phasors(twin.sensor_volts, phase, start, n)
    e = phase_phasors(result.sensor_volts, phase, start, n)
    h = path_at_end(scenario, result)
    c = objective_matrix(cfg, h)
    before = float(np.sum(np.abs(c @ d) ** 2))
    final = float(np.sum(np.abs(c @ e) ** 2))
    optimum = float(np.sum(np.abs(c @ objective_optimum(h, d, c)) ** 2))
    latched = Fault(0)
    for _, bits in result.fault_log:
        latched |= Fault(bits)
    return {
        "name": case.name,
        "algorithm": str(cfg.algorithm),
        "tracking": cfg.path_tracking,
        "final_db": round(10.0 * np.log10(final / before), 2),
        "optimum_db": round(10.0 * np.log10(optimum / before), 2),
        "faults": [(f.name or "").lower() for f in Fault if f and f in latched],
        "multiplications_per_sample": result.multiplications_per_sample,
    }


def measure(progress: bool = True, cases: tuple[Case, ...] = CASES) -> dict[str, Any]:
    out = []
    runs = len(cases) * len(ALGORITHMS) * 2
    with tqdm(total=runs, desc="robustness", unit="run", disable=not progress) as bar:
        for case in cases:
            twin = run(replace(scenario_of(case, "simo", "off"), controller=None))
            for algorithm in ALGORITHMS:
                for tracking in ("off", "online"):
                    scenario = scenario_of(case, algorithm, tracking)
                    out.append(measure_case(case, scenario, run(scenario), twin))
                    bar.update(1)
    return {"tone_hz": TONE_HZ, "tau_s": TAU_S, "window_s": WINDOW_S, "cases": out}


def format_report(report: dict[str, Any]) -> str:
    lines = [
        f"tone {report['tone_hz']:g} Hz, tau_s {report['tau_s']:g} s; objective in the last {report['window_s']:g} s, "
        "dB re the same window without control",
        f"{'case':28s} {'algorithm':9s} {'tracking':8s} {'final':>7s} {'optimum':>8s} {'above':>6s}  faults",
    ]
    for c in report["cases"]:
        above = c["final_db"] - c["optimum_db"]
        lines.append(
            f"{c['name']:28s} {c['algorithm']:9s} {c['tracking']:8s} {c['final_db']:7.2f} {c['optimum_db']:8.2f} "
            f"{above:6.2f}  {', '.join(c['faults']) or '-'}"
        )
    return "\n".join(lines)
