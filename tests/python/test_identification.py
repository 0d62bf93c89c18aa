"""The simulated stepped-sine identification (avc_sim.identification) against the exact
discrete path of the plant (an independent computation: the modal form's response), and
a controller running on the table it measured."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from avc import ControllerConfig
from avc.cases import evaluate
from avc_sim.excitation import Broadband, Excitation, Tones
from avc_sim.identification import SteppedSine, drive, identify
from avc_sim.model import load_model
from avc_sim.runner import Scenario, build_plant, run

SWEEP = SteppedSine(points=96, f_start_hz=2000.0, f_stop_hz=3000.0)


def test_stepped_sine_drive_holds_each_frequency_with_a_continuous_phase() -> None:
    u, phase, windows = drive(SWEEP, 20000.0)
    per_point = int(0.2 * 20000.0)
    assert u.size == SWEEP.points * per_point
    assert np.max(np.abs(u)) <= SWEEP.amplitude_v
    steps = np.diff(phase)
    f = SWEEP.freqs_hz()
    assert np.allclose(steps[: per_point - 1], 2 * np.pi * f[0] / 20000.0)
    assert windows[0] == (int(0.1 * 20000.0), per_point)


def test_identified_path_matches_the_exact_discrete_path() -> None:
    scenario = Scenario(model=load_model(), actuators=("P10",))
    freqs, h = identify(scenario, SWEEP)
    exact = build_plant(scenario.model, 20000.0, scenario.sensors, scenario.actuators).secondary(freqs)
    ratio = h / exact
    # Noise and the previous point's decay only: the median point within 1 % and 1 degree.
    assert np.median(np.abs(np.abs(ratio) - 1.0)) < 0.01
    assert np.median(np.abs(np.angle(ratio, deg=True))) < 1.0


def test_a_controller_on_the_identified_table_reaches_the_optimum() -> None:
    base = Scenario(
        model=load_model(), duration_s=2.5, control_on_s=0.3, actuators=("P10",),
        excitation=Excitation(tones=Tones(freqs_hz=(2500.0,), force_n=(3.0,)), broadband=Broadband(0.01)),
        controller=ControllerConfig(n_sensors=7, algorithm="simo", weights="path", fixed_hz=(2500.0,), tau_s=0.1),
    )  # fmt: skip
    freqs, h = identify(base, SWEEP)
    scenario = replace(base, table=(freqs, h))
    case = evaluate("identified", scenario, run(scenario))
    power = lambda key: 10 * np.log10(sum(10 ** (p[key] / 10) for p in case["points"].values()))  # noqa: E731
    assert power("after_db") - power("optimum_db") < 1.0
    assert power("before_db") - power("optimum_db") > 2.0  # there is something to gain
