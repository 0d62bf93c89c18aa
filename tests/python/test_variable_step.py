"""The variable step size (docs/CONTROL.md section 5): at the optimum the step falls, and
with it the coefficients' noise, whose power LMS theory makes proportional to the step;
far from the optimum the full step is kept, so convergence is not slower."""

from __future__ import annotations

import numpy as np
import pytest

from avc import ControllerConfig
from avc.binding import ConfigError, Controller

FS = 20000.0
F_TONE = 2500.0


def run(
    step_size: str, noise_v: float = 0.05, seconds: float = 4.0, update_block: int = 1
) -> tuple[np.ndarray, np.ndarray, float]:
    """SISO on a two-tap plant with the exact path at the tone: (times, the residual tone
    power that the coefficients' distance from the optimum leaves, the final step share)."""
    h = 0.05 * np.exp(0.7j)
    d = 0.2 * np.exp(2.0j)
    w = 2 * np.pi * F_TONE / FS
    taps = np.linalg.solve([[np.cos(w), np.cos(2 * w)], [-np.sin(w), -np.sin(2 * w)]], [h.real, h.imag])
    cfg = ControllerConfig(fixed_hz=(F_TONE,), tau_s=0.02, step_size=step_size, update_block=update_block)
    c = Controller(cfg, (np.array([100.0, 9000.0]), np.full((2, 1, 1), h)), enabled=True)
    rng = np.random.default_rng(5)
    u1 = u2 = 0.0
    coefficients = []
    for k in range(int(seconds * FS)):
        e = (d * np.exp(1j * w * k)).real + taps[0] * u1 + taps[1] * u2 + noise_v * rng.standard_normal()
        u = float(c.step(np.array([e], dtype=np.float32))[0])
        u1, u2 = u, u1
        if k % 100 == 0:
            uc, us = c.coefficients.ravel()
            coefficients.append(uc - 1j * us)
    excess = np.abs(h * (np.array(coefficients) + d / h)) ** 2 / 2  # the optimum W* = -d / h
    return np.arange(len(coefficients)) * 100 / FS, excess, float(c.status.step_scale[0])


@pytest.mark.parametrize("update_block", [1, 16])
def test_variable_step_lowers_the_coefficient_noise_without_slowing_convergence(update_block: int) -> None:
    # With block adaptation the step's averages run once per update, on the same times.
    t, fixed, fixed_scale = run("fixed", update_block=update_block)
    _, variable, variable_scale = run("variable", update_block=update_block)
    assert fixed_scale == 1.0
    assert variable_scale < 0.3  # at the optimum the step has fallen
    tail = t > 2.0
    gain_db = 10 * np.log10(fixed[tail].mean() / variable[tail].mean())
    print(f"\ncoefficient noise {gain_db:.1f} dB lower with the variable step (step share {variable_scale:.2f})")
    assert gain_db > 3.0
    # Convergence: the time to bring the tone 30 dB below where it started.
    start = fixed[0]
    t_fixed = t[np.argmax(fixed < start * 1e-3)]
    t_variable = t[np.argmax(variable < start * 1e-3)]
    assert t_variable <= 1.5 * t_fixed + 0.01, (t_fixed, t_variable)


def test_step_size_floor_outside_its_range_is_refused_by_name() -> None:
    cfg = ControllerConfig(fixed_hz=(F_TONE,), step_size="variable", step_size_floor=0.0)
    with pytest.raises(ConfigError) as err:
        Controller(cfg, (np.array([100.0, 9000.0]), np.full((2, 1, 1), 0.05 + 0j)))
    assert "step_size_floor" in str(err.value)
