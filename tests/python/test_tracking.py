"""Online secondary-path tracking (docs/CONTROL.md section 8) and the drifting plant.

Expectations are independent of the tracker: the rotation the table was given, the
least-squares optimum of the objective for the plant as it is at the run's end, and the
issue's budget of at most twice the variant's multiplications."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from avc import ControllerConfig
from avc import bench_robustness as robustness
from avc.binding import ConfigError, Controller, Fault
from avc_sim.drift import Drift
from avc_sim.runner import run

FS = 20000.0
F_TONE = 2500.0


def synthetic_loop(table_rotation_deg: float, tracking: str, seconds: float = 4.0) -> Controller:
    """One sensor, one actuator: a two-tap FIR plant with exactly the response H at the
    tone (a one-sample delay first, as the board's), a tone disturbance and white noise."""
    h = 0.05 * np.exp(0.7j)
    d = 0.2 * np.exp(2.0j)
    w = 2 * np.pi * F_TONE / FS
    taps = np.linalg.solve([[np.cos(w), np.cos(2 * w)], [-np.sin(w), -np.sin(2 * w)]], [h.real, h.imag])
    cfg = ControllerConfig(fixed_hz=(F_TONE,), tau_s=0.05, path_tracking=tracking, guard_time_s=0.1)
    table = np.full((2, 1, 1), h * np.exp(1j * np.deg2rad(table_rotation_deg)))
    c = Controller(cfg, (np.array([100.0, 9000.0]), table), enabled=True)
    rng = np.random.default_rng(3)
    u1 = u2 = 0.0
    for k in range(int(seconds * FS)):
        e = (d * np.exp(1j * w * k)).real + taps[0] * u1 + taps[1] * u2 + 1e-3 * rng.standard_normal()
        u = float(c.step(np.array([e], dtype=np.float32))[0])
        u1, u2 = u, u1
    return c


def test_tracking_finds_the_rotation_of_a_table_150_degrees_off() -> None:
    tracked = synthetic_loop(150.0, "online")
    # The estimate against the table: the plant is the table turned back by 150 degrees.
    assert tracked.status.path_phase_error_deg[0] == pytest.approx(-150.0, abs=3.0)
    assert tracked.status.tracking_blocks >= 35  # 4 s of 0.1 s blocks
    assert tracked.faults == Fault.NONE
    assert Fault.DIVERGENCE in synthetic_loop(150.0, "off").faults


@pytest.mark.parametrize("algorithm", ["simo", "switched", "mixed"])
def test_tracking_keeps_the_optimum_through_a_mode_that_drifts_across_the_tone(algorithm) -> None:
    # Every mode falls 2 % over 20 s (three times the rate of the robustness bench's case):
    # the 2513 Hz mode crosses the 2500 Hz tone and the paths turn by about 180 degrees.
    # With the default 1 s memory tracking rides it out without a fault; without it the
    # guard trips. Where the lagging estimate leaves the level at the end is a matter of
    # the draw (the excitation's seed: the tone's phases over the bearings, the noise), so
    # three draws are judged together: each keeps at least a third of the optimum's
    # reduction, and their median ends within 1 dB of the optimum. (Seed 2 is left out:
    # its pattern leaves little to reduce here, 0.2 dB with mixed error.)
    case = robustness.Case("drift", duration_s=24.0, drift=Drift(start_s=2.0, duration_s=20.0, frequency_percent=-2.0))
    above = []
    for seed in (1, 3, 4):
        scenarios = {t: robustness.seeded(robustness.scenario_of(case, algorithm, t), seed) for t in ("online", "off")}
        twin = run(replace(scenarios["off"], controller=None))
        on, off = (robustness.measure_case(case, scenarios[t], run(scenarios[t]), twin) for t in ("online", "off"))
        assert on["faults"] == [], (seed, on)
        assert "divergence" in off["faults"], (seed, off)
        assert on["optimum_db"] < -2.0  # there is something to lose
        assert on["final_db"] < on["optimum_db"] / 3.0, (seed, on)
        above.append(on["final_db"] - on["optimum_db"])
    print(f"\n{algorithm} through the drift, seeds 1, 3, 4: " + ", ".join(f"{a:.2f}" for a in above) + " dB above")
    assert float(np.median(above)) < 1.0, above


@pytest.mark.parametrize(("sensors", "actuators", "harmonics"), [(1, 1, 1), (7, 1, 1), (7, 2, 1), (7, 2, 4)])
def test_tracking_at_most_doubles_the_multiplications(sensors, actuators, harmonics) -> None:
    table = (np.array([100.0, 9000.0]), np.full((2, sensors, actuators), 0.05 + 0.01j))
    ratio = (np.array([100.0, 9000.0]), np.ones((2, 1, 1), complex))
    tones = (1000.0, 2000.0, 3000.0, 4000.0)[:harmonics]
    for algorithm in ("siso", "simo", "switched", "mixed", "projected"):
        if algorithm == "projected" and sensors < 2:
            continue
        counts = {}
        for tracking in ("off", "online"):
            cfg = ControllerConfig(
                n_sensors=sensors, n_actuators=actuators, algorithm=algorithm, fixed_hz=tones, path_tracking=tracking
            )
            extra = ratio if algorithm == "projected" else None
            counts[tracking] = Controller(cfg, table, extra, enabled=False).multiplications_per_sample
        assert counts["off"] < counts["online"] <= 2 * counts["off"], (algorithm, counts)


@pytest.mark.parametrize(
    ("setting", "value"),
    [("tracking_dither_v", 0.0), ("tracking_dither_v", 7.0), ("tracking_block_s", 0.001), ("tracking_memory_s", 0.1)],
)
def test_tracking_settings_outside_their_range_are_refused_by_name(setting, value) -> None:
    # v_max 120 V around v_dc 60 V: the dither may take at most a tenth of the 60 V room.
    cfg = ControllerConfig(fixed_hz=(F_TONE,), path_tracking="online", **{setting: value})
    with pytest.raises(ConfigError) as err:
        Controller(cfg, (np.array([100.0, 9000.0]), np.full((2, 1, 1), 0.05 + 0j)))
    assert setting in str(err.value)
