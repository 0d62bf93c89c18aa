"""The simulator's changing bench: a drifting structure (avc_sim.drift) and a fluctuating
drive-line speed (FluctuatingRpm), against their definitions."""

from __future__ import annotations

import numpy as np

from avc_sim.drift import Drift
from avc_sim.excitation import FluctuatingRpm, RpmProfile
from avc_sim.model import load_model
from avc_sim.runner import MOUNTING_POINTS, build_plant

FS = 20000.0


def test_drift_at_level_zero_is_the_plant_and_moves_a_mode_by_its_percent() -> None:
    model = load_model()
    plant = build_plant(model, FS, MOUNTING_POINTS, ("P10",))
    disc = plant.discrete
    drift = Drift(start_s=1.0, duration_s=10.0, frequency_percent=-2.0, actuator_gain=0.5)
    lam, beta = drift.discrete(disc.evals, disc.beta, FS, 0.0)
    assert np.allclose(lam, disc.lam, rtol=1e-12, atol=1e-14)
    assert np.allclose(beta, disc.beta, rtol=1e-9)
    # The housing mode at 2512.7 Hz, found as the peak of |H| on a fine grid, moves to
    # 2512.7 x 0.98 at the end; the actuator's force per volt halves.
    f = np.arange(2400.0, 2560.0, 0.05)
    start = np.abs(plant.secondary(f, drift, 0.0)[:, 4, 0])
    end = np.abs(plant.secondary(f, drift, 11.0)[:, 4, 0])
    near = (f > 2505) & (f < 2520)
    peak0 = f[near][np.argmax(start[near])]
    moved = (f > 0.98 * 2505) & (f < 0.98 * 2520)
    peak1 = f[moved][np.argmax(end[moved])]
    assert abs(peak1 / peak0 - 0.98) < 1e-4
    assert drift.progress(0.5) == 0.0 and drift.progress(6.0) == 0.5 and drift.progress(20.0) == 1.0
    weaker = Drift(start_s=0.0, duration_s=1.0, actuator_gain=0.5)
    ratio = plant.secondary(f, weaker, 2.0) / plant.secondary(f, None)
    assert np.allclose(ratio, 0.5, rtol=1e-9)


def test_fluctuating_speed_has_its_rms_and_consistent_revolutions() -> None:
    rpm = FluctuatingRpm.of(RpmProfile.steady(3000.0), 1.0, 2.0, 3, 20.0)
    t = np.arange(0.0, 20.0, 1e-3)
    speed = rpm.at(t)
    assert abs(np.std(speed) / 3000.0 * 100.0 - 1.0) < 0.2
    # Revolutions are the integral of the speed: their slope is rpm / 60.
    turned = rpm.revolutions_at(t)
    slope = np.gradient(turned, t) * 60.0
    assert np.max(np.abs(slope[10:-10] - speed[10:-10])) < 0.05
    # The tachometer's edge times invert the revolutions.
    k = np.arange(1.0, 900.0)
    assert np.max(np.abs(rpm.revolutions_at(rpm.times_at_revolutions(k)) - k)) < 1e-9
