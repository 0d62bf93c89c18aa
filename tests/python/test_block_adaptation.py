"""Block adaptation (update_block, docs/CONTROL.md section 5) through the host's layers:
the simulator's closed loop reaches the least-squares optimum with one update per block
as it does per sample, and every way to set the block refuses what the core refuses, in
one line naming the setting."""

from __future__ import annotations

import numpy as np
import pytest

from avc import ControllerConfig
from avc.binding import ConfigError, Controller
from avc.controller_settings import check_keys
from avc_sim import load_model
from avc_sim.excitation import Broadband, Excitation, Tones
from avc_sim.runner import MOUNTING_POINTS, Scenario, build_plant, run

FS = 20000.0
TONE = 2500.0


def phasor(x: np.ndarray, f: float, start: int) -> np.ndarray:
    """Each sensor's phasor at f from sample `start` to the end (whole periods here)."""
    k = np.arange(start, x.shape[0])
    return 2.0 * (np.exp(-2j * np.pi * f * k / FS) @ x[start:]) / k.size


@pytest.mark.parametrize("update_block", [1, 16])
def test_two_actuators_reach_the_least_squares_optimum_with_blocks(update_block: int) -> None:
    model = load_model()
    scenario = Scenario(
        model=model,
        duration_s=3.0,
        control_on_s=0.3,
        actuators=("P2", "P4"),
        excitation=Excitation(tones=Tones(freqs_hz=(TONE,), force_n=(2.0,)), broadband=Broadband(0.005)),
        controller=ControllerConfig(
            n_sensors=7, n_actuators=2, algorithm="simo", fixed_hz=(TONE,), tau_s=0.05, update_block=update_block
        ),
    )
    result = run(scenario)
    h = build_plant(model, FS, MOUNTING_POINTS, ("P2", "P4")).secondary(np.array([TONE]))[0]
    d = phasor(result.sensor_volts[: int(0.3 * FS)], TONE, int(0.1 * FS))  # before control
    u, *_ = np.linalg.lstsq(h, -d, rcond=None)
    optimum = np.sum(np.abs(d + h @ u) ** 2)
    after = np.sum(np.abs(phasor(result.sensor_volts, TONE, result.sensor_volts.shape[0] - int(0.5 * FS))) ** 2)
    print(f"\nupdate_block {update_block}: {10 * np.log10(after / optimum):+.2f} dB from the optimum")
    assert 10 * np.log10(optimum / np.sum(np.abs(d) ** 2)) < -3.0
    assert abs(10 * np.log10(after / optimum)) < 0.5


@pytest.mark.parametrize(
    ("value", "tau_s", "expected"),
    [
        (0, 0.1, "1 .. 32"),
        (33, 0.1, "1 .. 32"),
        (6, 0.005, "1 .. 5"),
        (2, 0.0, "1 .. 1"),  # the raw mu: no time constant to bound a block by
        (2.5, 0.1, "integer"),
        ("8", 0.1, "integer"),
    ],
)
def test_a_block_the_core_refuses_is_named(value: object, tau_s: float, expected: str) -> None:
    cfg = ControllerConfig(fixed_hz=(TONE,), tau_s=tau_s, mu=0.01 if tau_s == 0 else None, update_block=value)  # type: ignore[arg-type]
    with pytest.raises(ConfigError) as err:
        Controller(cfg, (np.array([100.0, 9000.0]), np.full((2, 1, 1), 0.05 + 0j)))
    text = str(err.value)
    assert "update_block" in text and expected in text, text
    assert "\n" not in text


@pytest.mark.parametrize("value", [0, 40, 1.5, "8", True])
def test_a_controller_section_checks_the_block_before_the_core(value: object) -> None:
    def fail(section: str, key: str | None, problem: str) -> Exception:
        return ValueError(f"[{section}] {key}: {problem}")

    with pytest.raises(ValueError) as err:
        check_keys({"update_block": value}, fail)
    assert "update_block" in str(err.value) and "whole number in 1 .. 32" in str(err.value)
    check_keys({"update_block": 32}, fail)  # the longest block passes
