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
        model=load_model(), duration_s=2.5, control_on_s=0.3, actuators=("P4",),
        excitation=Excitation(tones=Tones(freqs_hz=(2500.0,), force_n=(3.0,)), broadband=Broadband(0.01)),
        controller=ControllerConfig(n_sensors=7, algorithm="simo", weights="path", fixed_hz=(2500.0,), tau_s=0.1),
    )  # fmt: skip
    freqs, h = identify(base, SWEEP)
    scenario = replace(base, table=(freqs, h))
    case = evaluate("identified", scenario, run(scenario))
    power = lambda key: 10 * np.log10(sum(10 ** (p[key] / 10) for p in case["points"].values()))  # noqa: E731
    assert power("after_db") - power("optimum_db") < 1.0
    assert power("before_db") - power("optimum_db") > 2.0  # there is something to gain


def test_with_pipelined_buses_the_identification_sees_two_samples_more_latency() -> None:
    # The board's pipelined buses latch a step's DAC words a sample later and hand it the
    # previous sample's ADC frames: the measured path is the polled one times e^{-j w 2 T}.
    scenario = Scenario(model=load_model(), actuators=("P10",), bus_pipeline=True)
    freqs, h = identify(scenario, SWEEP)
    plant = build_plant(scenario.model, 20000.0, scenario.sensors, scenario.actuators)
    polled = plant.secondary(freqs)
    turn = np.exp(-2j * np.pi * freqs * 2 / 20000.0)[:, None, None]  # two samples, written out here
    ratio = h / (polled * turn)
    assert np.median(np.abs(np.abs(ratio) - 1.0)) < 0.01
    assert np.median(np.abs(np.angle(ratio, deg=True))) < 1.0
    assert np.allclose(plant.secondary(freqs, bus_pipeline=True), polled * turn)
    # Against the polled path the phase is off by 36 degrees per kilohertz at 20 kHz.
    off = np.median(np.angle(h / polled, deg=True), axis=(1, 2))
    assert np.all(np.abs(off - np.angle(turn[:, 0, 0], deg=True)) < 2.0)


def test_a_pipelined_board_needs_the_latency_in_its_table() -> None:
    base = Scenario(
        model=load_model(), duration_s=2.0, control_on_s=0.3, actuators=("P2",), bus_pipeline=True,
        excitation=Excitation(tones=Tones(freqs_hz=(3300.0,), force_n=(3.0,))),
        controller=ControllerConfig(n_sensors=7, algorithm="simo", weights="path", fixed_hz=(3300.0,), tau_s=0.1),
    )  # fmt: skip
    power = lambda case, key: 10 * np.log10(sum(10 ** (p[key] / 10) for p in case["points"].values()))  # noqa: E731
    right = evaluate("pipelined", base, run(base))  # the exact table with the two samples in it
    assert power(right, "after_db") - power(right, "optimum_db") < 0.5
    # The polled table is 119 degrees off at 3300 Hz (2 x 3300 / 20000 of a turn), past the
    # 90 degrees within which the update still descends: the guard fades the controller out.
    freqs = np.linspace(2000.0, 4000.0, 64)
    polled = build_plant(base.model, 20000.0, base.sensors, base.actuators).secondary(freqs)
    wrong = evaluate("polled table", replace(base, table=(freqs, polled)), run(replace(base, table=(freqs, polled))))
    assert power(wrong, "after_db") - power(wrong, "optimum_db") > 3.0
    assert power(right, "before_db") - power(right, "optimum_db") > 3.0  # there was as much to gain
