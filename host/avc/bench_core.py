"""`avc bench core`: multiplications and native time per controller step.

A benchmark, not a test: it prints figures. Time per step comes from the block call
(one C loop over many samples), best of several repeats, so Python overhead is out.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .binding import Controller, ControllerConfig

FS_HZ = 20000.0
# Per-sample multiplications for the study's own implementation (as the study reports them), where
# it gives them: one actuator, one harmonic, 7 sensors, 4 in the mix.
STUDY_COUNTS = {"siso-1": 6, "simo-7x1": 30, "switched-7": 6, "mixed-7": 10}


@dataclass(frozen=True)
class BenchCase:
    name: str
    config: ControllerConfig


def synthetic_path(n_sensors: int, n_actuators: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """A smooth random secondary path over 500-5000 Hz (gain, delay and a resonance)."""
    rng = np.random.default_rng(seed)
    f = np.linspace(500.0, 5000.0, 226)
    gain = rng.uniform(0.05, 0.5, (n_sensors, n_actuators))
    delay = rng.uniform(1.0, 4.0, (n_sensors, n_actuators)) / FS_HZ
    h = gain[None] * np.exp(-2j * np.pi * f[:, None, None] * delay[None])
    return f, h


def cases() -> list[BenchCase]:
    four = (1000.0, 2000.0, 2500.0, 3000.0)
    return [
        BenchCase("siso-1", ControllerConfig(n_sensors=1, algorithm="siso")),
        BenchCase("simo-7x1", ControllerConfig(n_sensors=7, algorithm="simo", weights="path")),
        BenchCase(
            "simo-7x4x2", ControllerConfig(n_sensors=7, n_actuators=2, algorithm="simo", weights="path", fixed_hz=four)
        ),
        BenchCase("switched-7", ControllerConfig(n_sensors=7, algorithm="switched", switch_period_s=0.001)),
        BenchCase(
            "mixed-7", ControllerConfig(n_sensors=7, algorithm="mixed", mix_groups=[[3, 4, 5, 6]], weights="path")
        ),
        BenchCase(
            "projected-7",
            ControllerConfig(n_sensors=7, algorithm="projected", projected_measured=6, projected_virtual=0),
        ),
    ]


def measure(case: BenchCase, samples: int = 200_000, repeats: int = 3) -> dict[str, Any]:
    cfg = case.config
    freqs, h = synthetic_path(cfg.n_sensors, cfg.n_actuators)
    ratio = (freqs, np.full(freqs.size, 0.8 - 0.3j)) if str(cfg.algorithm) == "projected" else None
    controller = Controller(cfg, (freqs, h), ratio)
    rng = np.random.default_rng(0)
    # Small broadband input: the controller arms and adapts without faults.
    e = (0.01 * rng.standard_normal((samples, cfg.n_sensors))).astype(np.float32)
    controller.process(e[:2000])
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        controller.process(e)
        best = min(best, time.perf_counter() - start)
    if controller.faults:
        raise RuntimeError(f"{case.name}: controller faulted during the benchmark ({controller.faults!r})")
    algorithm = cfg.algorithm if isinstance(cfg.algorithm, str) else cfg.algorithm.name.lower()
    return {
        "name": case.name,
        "algorithm": algorithm,
        "sensors": cfg.n_sensors,
        "actuators": cfg.n_actuators,
        "harmonics": cfg.n_harmonics,
        "multiplications_per_sample": controller.multiplications_per_sample,
        "native_ns_per_step": best / samples * 1e9,
        "study_multiplications_per_sample": STUDY_COUNTS.get(case.name),
    }


def run(samples: int = 200_000) -> dict[str, Any]:
    results = [measure(case, samples) for case in cases()]
    base = results[0]["native_ns_per_step"]
    for r in results:
        r["time_ratio_to_siso"] = r["native_ns_per_step"] / base
    return {"fs_hz": FS_HZ, "samples_per_repeat": samples, "configs": results}


def format_table(report: dict[str, Any]) -> str:
    head = (
        f"{'config':<13}{'algorithm':<11}{'ns':>3}{'na':>3}{'nh':>3}"
        f"{'mults':>7}{'study':>7}{'ns/step':>10}{'x SISO':>8}"
    )
    lines = [head, "-" * len(head)]
    for r in report["configs"]:
        study = r["study_multiplications_per_sample"]
        lines.append(
            f"{r['name']:<13}{r['algorithm']:<11}{r['sensors']:>3}{r['actuators']:>3}{r['harmonics']:>3}"
            f"{r['multiplications_per_sample']:>7}{'-' if study is None else study:>7}"
            f"{r['native_ns_per_step']:>10.1f}{r['time_ratio_to_siso']:>8.2f}"
        )
    lines.append("mults: the core's own count (error mixing, gradient, update, output); study: as the study reports.")
    lines.append("ns/step: native x86-64 time per sample of the whole step (guard, limits, reference included).")
    return "\n".join(lines)
