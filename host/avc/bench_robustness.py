"""`avc bench robustness`: adaptation against a plant that is not what its table says.

Each case runs SIMO, switched and mixed error with path tracking off and on, on the
demonstration housing alone (``housing-demo``: the cases are built around its 2513 Hz
mode and its paths) at one fixed tone, and reports the objective at the run's end and
its least-squares optimum for the plant as it is then (docs/CONTROL.md section 8):

- a table 150 degrees off: the controller's table rotated, the plant unchanged;
- 2 % modal drift over 60 s: every mode of the structure moves down by 2 %, which takes
  the 2513 Hz mode through the 2500 Hz tone and turns the paths there by about 180 deg;
- actuator gain x0.3: the stack gives 0.3 of the force per volt the table was measured with;
- two unequal actuators (P1 + P10, their paths about 20 dB apart at the tone).

The cases that need tracking (without it a run latched a fault: the table 150 degrees
off and the drift) run again with it for several excitation seeds (SEEDS), since one
seed's figure is one draw of the disturbance pattern and the noise.

Levels are the case's objective (the sum of the weighted tone powers the algorithm
minimises, with the weights of its own objective), in dB re its level without control
in the same window (the open-loop twin of the run, drift included).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from tqdm import tqdm

from avc_sim.drift import Drift
from avc_sim.excitation import Broadband, Excitation, Tones
from avc_sim.model import load_model
from avc_sim.runner import Scenario, SimResult, run

from .binding import Controller, ControllerConfig, Fault
from .cases import harmonic_phases, objective_matrix, phase_phasors
from .levels import objective_optimum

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
        model=load_model("housing-demo"), duration_s=case.duration_s, control_on_s=0.3, actuators=case.actuators,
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


CONVERGENCE_TAUS = (3, 4, 6, 8, 12)
CONVERGENCE_WINDOW_S = 0.02


def convergence(step: str) -> dict[str, Any]:
    """The two unequal actuators from rest, SIMO with path weights: the objective above its
    optimum in a 20 ms window ending k tau_s after control on, and the share of the tau_s
    step the core adapts with (status mu over 2 / (tau_s fs sum_s b_s A_s^2), below 1 where
    the out-of-band loop bound cut it)."""
    case = CASES[3]
    base = scenario_of(case, "simo", "off")
    assert base.controller is not None
    scenario = replace(
        base, duration_s=base.control_on_s + max(CONVERGENCE_TAUS) * TAU_S,
        controller=replace(base.controller, step_normalisation=step),
    )  # fmt: skip
    cfg = scenario.controller
    assert cfg is not None
    result = run(scenario)
    twin = run(replace(scenario, controller=None))
    fs = result.fs_hz
    n = result.sensor_volts.shape[0]
    phase = harmonic_phases(scenario, n, [TONE_HZ])[:, 0]
    h = path_at_end(scenario, result)
    c = objective_matrix(cfg, h)
    above = {}
    for k in CONVERGENCE_TAUS:
        stop = min(n, int(round((scenario.control_on_s + k * TAU_S) * fs)))
        start = stop - int(CONVERGENCE_WINDOW_S * fs)
        d = phase_phasors(twin.sensor_volts, phase, start, stop)
        e = phase_phasors(result.sensor_volts, phase, start, stop)
        final = float(np.sum(np.abs(c @ e) ** 2))
        optimum = float(np.sum(np.abs(c @ objective_optimum(h, d, c)) ** 2))
        above[str(k)] = round(10.0 * np.log10(final / optimum), 2)
    a2 = np.sum(np.abs(h) ** 2, axis=1)
    b = np.sqrt(a2) / np.sum(a2)  # path weights
    nominal_mu = 2.0 / (TAU_S * fs * float(np.sum(b * a2)))
    assert result.plant is not None
    table = (result.table_freqs_hz, result.secondary)
    mu = float(Controller(cfg, table, enabled=False).status.mu[0])
    return {"step_normalisation": step, "above_optimum_db_at_tau": above, "step_share": round(mu / nominal_mu, 3)}


# The excitation's seed draws the tone's phase at each bearing and the noise: another
# seed is another disturbance pattern over the sensors, as another gearbox or load gives.
# The cases that need tracking (a run without it latched a fault) run for each.
SEEDS = (1, 2, 3, 4, 5, 6)


def seeded(scenario: Scenario, seed: int) -> Scenario:
    return replace(scenario, excitation=replace(scenario.excitation, seed=seed))


def seed_spread(case: Case, rows: list[dict[str, Any]], bar: Any) -> list[dict[str, Any]]:
    """The case with tracking for every seed in SEEDS, per algorithm: the objective above
    its optimum at the end (dB) and the faults, the scenario's own seed taken from rows
    (the cases' results). One seed's figure is one draw; this is how far the draws spread."""
    own = scenario_of(case, "simo", "online").excitation.seed
    above: dict[str, list[float]] = {a: [] for a in ALGORITHMS}
    faults: dict[str, list[list[str]]] = {a: [] for a in ALGORITHMS}
    for seed in SEEDS:
        if seed == own:
            for row in rows:
                if row["name"] == case.name and row["tracking"] == "online":
                    above[row["algorithm"]].append(round(row["final_db"] - row["optimum_db"], 2))
                    faults[row["algorithm"]].append(row["faults"])
            continue
        twin = run(replace(seeded(scenario_of(case, "simo", "off"), seed), controller=None))
        for algorithm in ALGORITHMS:
            scenario = seeded(scenario_of(case, algorithm, "online"), seed)
            m = measure_case(case, scenario, run(scenario), twin)
            above[algorithm].append(round(m["final_db"] - m["optimum_db"], 2))
            faults[algorithm].append(m["faults"])
            bar.update(1)
    return [
        {"name": case.name, "algorithm": a, "seeds": list(SEEDS), "above_optimum_db": above[a], "faults": faults[a]}
        for a in ALGORITHMS
    ]


def measure(progress: bool = True, cases: tuple[Case, ...] = CASES) -> dict[str, Any]:
    out = []
    with tqdm(total=len(cases) * 2 * len(ALGORITHMS), desc="robustness", unit="run", disable=not progress) as bar:
        for case in cases:
            twin = run(replace(scenario_of(case, "simo", "off"), controller=None))
            for algorithm in ALGORITHMS:
                for tracking in ("off", "online"):
                    scenario = scenario_of(case, algorithm, tracking)
                    out.append(measure_case(case, scenario, run(scenario), twin))
                    bar.update(1)
        # The cases that need tracking: those where a run without it latched a fault.
        swept = [c for c in cases if any(r["faults"] for r in out if r["name"] == c.name and r["tracking"] == "off")]
        bar.total += len(swept) * (len(SEEDS) - 1) * len(ALGORITHMS)
        bar.refresh()
        spread = [row for case in swept for row in seed_spread(case, out, bar)]
    steps = [convergence(step) for step in ("matrix", "scalar")]
    return {
        "tone_hz": TONE_HZ, "tau_s": TAU_S, "window_s": WINDOW_S, "cases": out, "seeds": spread,
        "convergence": steps,
    }  # fmt: skip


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
    for c in report.get("seeds", []):
        values = ", ".join(
            f"{v:.2f}" + (f" ({', '.join(f)})" if f else "")
            for v, f in zip(c["above_optimum_db"], c["faults"], strict=True)
        )
        lines.append(
            f"{c['name']:28s} {c['algorithm']:9s} with tracking, seeds {c['seeds'][0]}-{c['seeds'][-1]}: "
            f"above the optimum {values} dB"
        )
    lines.append(
        f"two unequal actuators from rest, SIMO path weights: the objective above its optimum in "
        f"{CONVERGENCE_WINDOW_S * 1000:g} ms ending k tau_s after control on (dB), and the step share"
    )
    for c in report.get("convergence", []):
        at = ", ".join(f"{k} tau {v:.2f}" for k, v in c["above_optimum_db_at_tau"].items())
        lines.append(f"  {c['step_normalisation']:7s} {at}; step share {c['step_share']:.3f}")
    return "\n".join(lines)
