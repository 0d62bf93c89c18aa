"""`avc bench sim`: how much faster than real time the default closed loop runs.

Default case: demonstration gearbox, 8 sensors (7 mounting points and EOL), one actuator
at P4, SIMO on the study's 4 tones, 20 kHz, the firmware in the loop through its
drivers and the virtual chips. Reports the closed loop alone (the time in the per-sample
kernel, the disturbance made before the loop) and end to end (the run's wall time: plant,
tables, the disturbance synthesised on a second thread while the loop runs, the result
put together): the first run builds the plant, the later ones take it from the plant
cache. Beside the synthesis the loop runs slower where the two threads share a core's
caches or memory bandwidth; the report gives that figure too.

Where a closed-loop sample's time goes (us_per_sample): the plant alone (its modes and
conditioning filters, avc_sim_advance_plant); the board, the same case open loop (chips,
buses, the firmware's drivers and sample loop, no controller) less the plant; the
controller, the closed loop less the open loop. Differences of best times, each within
a few hundredths of a microsecond on a quiet machine; on a busy one they can be
meaningless, and the report says so (split_reliable).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np

from avc.binding import ControllerConfig

from .excitation import Excitation, Tones
from .kernel import KernelSession
from .runner import MOUNTING_POINTS, Plant, Scenario, run

TONES = (1958.0, 2500.0, 2936.0, 4056.0)
SPLIT_TURNS = 6


def default_scenario(seconds: float) -> Scenario:
    return Scenario(
        duration_s=seconds,
        sensors=MOUNTING_POINTS + ("EOL",),
        actuators=("P4",),
        excitation=Excitation(tones=Tones(freqs_hz=TONES)),
        controller=ControllerConfig(n_sensors=8, algorithm="simo", weights="path", fixed_hz=TONES, tau_s=0.1),
    )


def measure(seconds: float = 10.0, repeats: int = 3) -> dict[str, Any]:
    """End to end: the first repeat builds the plant (cold); the others find it in the
    plant cache (warm, as every run after the first of one set-up does), the best of them.
    The closed loop alone: the best of at least SPLIT_TURNS runs with the disturbance made
    before the loop, which then has the cores to itself (beside the synthesis it shares
    them); in turn with each, the same case open loop and its plant alone (us_per_sample)."""
    best: dict[str, float] = {}
    counters: dict[str, int] = {}
    cold: dict[str, float] = {}
    warm: dict[str, float] = {}
    for k in range(repeats):
        t = dict(run(default_scenario(seconds)).timing_s)
        if k == 0:
            cold = t
        elif not warm or t["total_s"] < warm["total_s"]:
            warm = t
    open_s, plant_s = float("inf"), float("inf")
    # The split takes differences of best times: more turns than the headline figures,
    # each closed loop, open loop and plant alone in turn, so that a slow spell of the
    # machine touches all three.
    for _ in range(max(repeats, SPLIT_TURNS)):
        result = run(default_scenario(seconds), disturbance_beside_loop=False)
        t = dict(result.timing_s)
        if not best or t["closed_loop_s"] < best["closed_loop_s"]:
            best = t
            counters = result.counters
        open_loop_s, plant = open_loop(seconds)
        open_s = min(open_s, open_loop_s)
        plant_s = min(plant_s, plant_alone_s(plant, seconds))
    warm = warm or cold
    samples = seconds * 20000.0
    closed_us = best["closed_loop_s"] / samples * 1e6
    open_us, plant_us = open_s / samples * 1e6, plant_s / samples * 1e6
    return {
        "simulated_s": seconds,
        "fs_hz": 20000.0,
        "sensors": 8,
        "actuators": 1,
        "harmonics": len(TONES),
        "realtime_factor": seconds / best["closed_loop_s"],
        "end_to_end_realtime_factor": seconds / warm["total_s"],
        "end_to_end_cold_realtime_factor": seconds / cold["total_s"],
        "closed_loop_us_per_sample": closed_us,
        # Where a closed-loop sample's time goes, each the best of the turns: the plant
        # alone; the board (chips, buses, drivers, sample loop) as the open loop less the
        # plant; the controller as the closed loop less the open loop.
        "us_per_sample": {
            "plant": plant_us,
            "board": open_us - plant_us,
            "controller": closed_us - open_us,
            "open_loop": open_us,
        },
        # A busy machine can make a difference of best times meaningless (negative).
        "split_reliable": plant_us > 0.0 and open_us > plant_us and closed_us > open_us,
        "closed_loop_beside_synthesis_realtime_factor": seconds / warm["closed_loop_s"],
        "timing_s": best,
        "end_to_end_s": {"cold": cold, "warm": warm},
        "warm_runs": max(repeats - 1, 0),
        "chip_counters": counters,
    }


def open_loop(seconds: float) -> tuple[float, Plant]:
    """The kernel's time for the default case with the controller off (the drive held at
    the operating point, as an open-loop run holds it): plant, chips, drivers, sample
    loop; and the run's plant."""
    scenario = replace(default_scenario(seconds), controller=None)
    n = int(round(seconds * scenario.fs_hz))
    result = run(scenario, drive=np.zeros((n, len(scenario.actuators))), disturbance_beside_loop=False)
    assert result.plant is not None  # a run always carries the plant it ran
    return float(result.timing_s["closed_loop_s"]), result.plant


def plant_alone_s(plant: Plant, seconds: float) -> float:
    """The plant (modes and conditioning filters) alone for as many samples."""
    session = KernelSession(plant.kernel)
    t = time.perf_counter()
    session.advance_plant(int(round(seconds * plant.fs_hz)), np.ones(len(plant.actuators)))
    return time.perf_counter() - t


def format_report(r: dict[str, Any]) -> str:
    t = r["timing_s"]
    w, c0 = r["end_to_end_s"]["warm"], r["end_to_end_s"]["cold"]
    c = r["chip_counters"]
    u = r["us_per_sample"]
    plant_source = "from the cache" if r["warm_runs"] else "built (one run only)"
    return "\n".join(
        [
            f"default closed loop: {r['sensors']} sensors, {r['actuators']} actuator, {r['harmonics']} harmonics, "
            f"{r['fs_hz'] / 1000:.0f} kHz, {r['simulated_s']:g} s simulated",
            f"  closed loop    {t['closed_loop_s']:.3f} s  -> {r['realtime_factor']:.0f}x real time "
            f"({r['closed_loop_us_per_sample']:.2f} us per sample; "
            f"{r['closed_loop_beside_synthesis_realtime_factor']:.0f}x beside the synthesis)",
            f"  end to end     {w['total_s']:.3f} s  -> {r['end_to_end_realtime_factor']:.0f}x real time "
            f"(plant {w['plant_s']:.3f} s {plant_source}; disturbance {w['primary_s']:.3f} s, its pieces beside "
            f"the loop, which waited {w['waiting_s']:.3f} s for them)",
            f"  first run      {c0['total_s']:.3f} s  -> {r['end_to_end_cold_realtime_factor']:.0f}x real time "
            f"(plant {c0['plant_s']:.3f} s built; disturbance {c0['primary_s']:.3f} s, waited {c0['waiting_s']:.3f} s)",
            f"  per sample     plant {u['plant']:.3f} us, board (chips, buses, drivers, sample loop) "
            f"{u['board']:.3f} us, controller {u['controller']:.3f} us"
            + ("" if r["split_reliable"] else " (unreliable: the machine was busy; run it again)"),
            f"  chips: {c['adc_frames']} ADC frames, {c['adc_protocol_errors']} protocol errors, "
            f"{c['adc_id_errors']} ID errors, {c['dac_latches']} DAC latches",
        ]
    )
