"""`avc bench sim`: how much faster than real time the default closed loop runs.

Default case: demonstration gearbox, 8 sensors (7 mounting points and EOL), one actuator
at P10, SIMO on the study's 4 tones, 20 kHz, the firmware in the loop through its
drivers and the virtual chips. Reports the closed loop alone (the per-sample kernel) and
end to end (plant build and disturbance synthesis included); best of the repeats.
"""

from __future__ import annotations

from typing import Any

from avc.controller import ControllerConfig

from .excitation import Excitation, Tones
from .runner import MOUNTING_POINTS, Scenario, run

TONES = (1958.0, 2500.0, 2936.0, 4056.0)


def default_scenario(seconds: float) -> Scenario:
    return Scenario(
        duration_s=seconds,
        sensors=MOUNTING_POINTS + ("EOL",),
        actuators=("P10",),
        excitation=Excitation(tones=Tones(freqs_hz=TONES)),
        controller=ControllerConfig(n_sensors=8, algorithm="simo", weights="path", fixed_hz=TONES, tau_s=0.1),
    )


def measure(seconds: float = 10.0, repeats: int = 3) -> dict[str, Any]:
    best: dict[str, float] = {}
    counters: dict[str, int] = {}
    for _ in range(repeats):
        result = run(default_scenario(seconds))
        t = result.timing_s
        total = t["plant_s"] + t["primary_s"] + t["closed_loop_s"]
        if not best or t["closed_loop_s"] < best["closed_loop_s"]:
            best = {**t, "total_s": total}
            counters = result.counters
    return {
        "simulated_s": seconds,
        "fs_hz": 20000.0,
        "sensors": 8,
        "actuators": 1,
        "harmonics": len(TONES),
        "realtime_factor": seconds / best["closed_loop_s"],
        "end_to_end_realtime_factor": seconds / best["total_s"],
        "closed_loop_us_per_sample": best["closed_loop_s"] / (seconds * 20000.0) * 1e6,
        "timing_s": best,
        "chip_counters": counters,
    }


def format_report(r: dict[str, Any]) -> str:
    t = r["timing_s"]
    c = r["chip_counters"]
    return "\n".join(
        [
            f"default closed loop: {r['sensors']} sensors, {r['actuators']} actuator, {r['harmonics']} harmonics, "
            f"{r['fs_hz'] / 1000:.0f} kHz, {r['simulated_s']:.0f} s simulated",
            f"  closed loop    {t['closed_loop_s']:.3f} s  -> {r['realtime_factor']:.0f}x real time "
            f"({r['closed_loop_us_per_sample']:.2f} us per sample)",
            f"  end to end     {t['total_s']:.3f} s  -> {r['end_to_end_realtime_factor']:.0f}x real time "
            f"(plant {t['plant_s']:.3f} s, disturbance {t['primary_s']:.3f} s)",
            f"  chips: {c['adc_frames']} ADC frames, {c['adc_protocol_errors']} protocol errors, "
            f"{c['adc_id_errors']} ID errors, {c['dac_latches']} DAC latches",
        ]
    )
