"""Seeded generator of the demonstration gearbox (``data/demo_gearbox.json``).

Regenerate with ``python -m avc_sim.generate [--seed N] [OUT.json]``. What it builds:

- 130 modes from 300 Hz to 8 kHz with modal density rising with frequency (the count
  below f grows as f^2, as for plate-like housings);
- damping drawn log-uniformly from 0.3-1 % below 2 kHz and 0.1-0.3 % above 3 kHz, with
  the bounds interpolated in between;
- mode shapes at every named point as sums of plane waves with random directions whose
  wavelength shrinks as 1/sqrt(f) (bending waves): 1.8 m at 300 Hz, 0.35 m at 8 kHz, so
  points on one housing half mostly move in phase at low frequency and their phases are
  unrelated at high frequency;
- two housing halves: the clutch case (bolted to the engine) responds with 0.45 times
  the amplitude of the transverse case; each mode also has its own share in each half;
- modal masses 1.5-6 kg (shapes are mass-normalised);
- a 7-speed gear set (1st gear pinion 12 teeth: 608 Hz at 3040 rpm) and, per gear, the
  share of the mesh force at each of the 8 bearing points (nearer bearings carry more).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .model import HOUSING_MODEL, Gears, ModalModel, Point

# name, kind, housing, x, y, z (m); x < 0 clutch case, x > 0 transverse case.
POINTS = [
    ("MPF1", "sensor", "clutch", -0.18, 0.12, 0.05),
    ("MPF2", "sensor", "clutch", -0.17, -0.12, 0.06),
    ("MPF3", "sensor", "clutch", -0.15, 0.00, -0.13),
    ("MPB1", "sensor", "transverse", 0.22, 0.12, 0.04),
    ("MPB2", "sensor", "transverse", 0.23, -0.11, 0.05),
    ("MPB3", "sensor", "transverse", 0.20, 0.05, -0.12),
    ("MPB4", "sensor", "transverse", 0.18, -0.06, -0.13),
    ("EOL", "reference", "transverse", 0.05, 0.14, 0.00),
    ("P1", "candidate", "clutch", -0.16, 0.08, 0.10),
    ("P2", "candidate", "clutch", -0.12, -0.10, 0.09),
    ("P3", "candidate", "transverse", 0.08, 0.10, 0.11),
    ("P4", "candidate", "transverse", 0.12, -0.12, 0.08),
    ("P5", "candidate", "clutch", -0.10, 0.04, -0.12),
    ("P6", "candidate", "transverse", 0.10, 0.00, -0.14),
    ("P7", "candidate", "transverse", 0.15, 0.13, -0.02),
    ("P8", "candidate", "transverse", 0.16, -0.13, -0.03),
    ("P9", "candidate", "transverse", 0.24, 0.02, 0.09),
    ("P10", "candidate", "transverse", 0.21, -0.02, -0.08),
    ("P11", "candidate", "transverse", 0.06, -0.05, 0.14),
    ("B1", "bearing", "clutch", -0.13, 0.03, 0.00),
    ("B2", "bearing", "transverse", 0.14, 0.03, 0.00),
    ("B3", "bearing", "clutch", -0.12, -0.06, 0.02),
    ("B4", "bearing", "transverse", 0.13, -0.06, 0.02),
    ("B5", "bearing", "clutch", -0.11, 0.05, -0.07),
    ("B6", "bearing", "transverse", 0.12, 0.05, -0.07),
    ("B7", "bearing", "clutch", -0.09, -0.02, -0.09),
    ("B8", "bearing", "transverse", 0.10, -0.02, -0.09),
]

PINION_TEETH = (12, 17, 23, 29, 34, 39, 43)
WHEEL_TEETH = (43, 40, 37, 33, 30, 27, 25)
FINAL_PINION_TEETH, FINAL_WHEEL_TEETH = 17, 71
GEAR_X_M = np.linspace(-0.12, 0.12, len(PINION_TEETH))  # each gear pair's plane along the shafts


def damping_bounds(f_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper damping ratio bounds at each frequency."""
    t = np.clip((f_hz - 2000.0) / 1000.0, 0.0, 1.0)
    lo = np.exp(np.log(0.003) * (1 - t) + np.log(0.001) * t)
    hi = np.exp(np.log(0.010) * (1 - t) + np.log(0.003) * t)
    return lo, hi


def wavelength_m(f_hz: np.ndarray) -> np.ndarray:
    return 1.8 * np.sqrt(300.0 / f_hz)


def generate(
    seed: int = 20240611,
    n_modes: int = 130,
    f_lo: float = 300.0,
    f_hi: float = 8000.0,
    named: list[tuple[str, str, str, float, float, float]] = POINTS,
) -> ModalModel:
    """named: the points (POINTS, or more: the draws do not depend on them, so the same
    seed gives the same modes at the points POINTS names)."""
    rng = np.random.default_rng(seed)
    points = [Point(n, k, h, (x, y, z)) for n, k, h, x, y, z in named]
    xyz = np.array([p.xyz_m for p in points])
    # Stratified draws of N(f) ~ f^2: density rising linearly with frequency.
    u = (np.arange(n_modes) + rng.uniform(0.05, 0.95, n_modes)) / n_modes
    freqs = np.sqrt(f_lo**2 + u * (f_hi**2 - f_lo**2))
    lo, hi = damping_bounds(freqs)
    damping = np.exp(rng.uniform(np.log(lo), np.log(hi)))
    modal_mass = rng.uniform(1.5, 6.0, n_modes)
    clutch = np.array([p.housing == "clutch" for p in points])
    n_waves = 6
    shapes = np.empty((n_modes, len(points)))
    for r in range(n_modes):
        k = 2 * np.pi / wavelength_m(freqs[r])
        directions = rng.standard_normal((n_waves, 3))
        directions /= np.linalg.norm(directions, axis=1, keepdims=True)
        phases = rng.uniform(0, 2 * np.pi, n_waves)
        amplitudes = rng.standard_normal(n_waves)
        field = (amplitudes[None, :] * np.cos(k * xyz @ directions.T + phases[None, :])).sum(axis=1)
        field /= np.sqrt(n_waves / 2.0)
        share = np.where(clutch, 0.45 * rng.uniform(0.3, 1.0), rng.uniform(0.3, 1.0))
        shapes[r] = field * share / np.sqrt(modal_mass[r])
    bearing_x = np.array([p.xyz_m[0] for p in points if p.kind == "bearing"])
    load = 0.3 + np.exp(-(((bearing_x[None, :] - GEAR_X_M[:, None]) / 0.12) ** 2))
    gears = Gears(PINION_TEETH, WHEEL_TEETH, FINAL_PINION_TEETH, FINAL_WHEEL_TEETH, load)
    return ModalModel(
        name="demonstration housing alone",
        points=points,
        freqs_hz=freqs,
        damping=damping,
        shapes=shapes,
        gears=gears,
        description="Seeded synthetic stand-in for the study's 7-speed DCT housing (see avc_sim.generate).",
        generator={"module": "avc_sim.generate", "seed": seed, "n_modes": n_modes, "f_lo_hz": f_lo, "f_hi_hz": f_hi},
    )


def main() -> None:
    parser = argparse.ArgumentParser(description="Write the seeded demonstration gearbox model.")
    parser.add_argument("out", nargs="?", default=str(HOUSING_MODEL), help="output JSON (default: the shipped file)")
    parser.add_argument("--seed", type=int, default=20240611)
    args = parser.parse_args()
    generate(args.seed).save(Path(args.out))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
