"""Placement by achievable attenuation (which the study did not do): for given tones and
their primary disturbance at the mounting points, the least-squares optimum of every
candidate set (docs/CONTROL.md section 7), its reduction per point and in sum, and the
actuator voltage it needs against what the amplifier can give around V_DC. Mounting a
set changes the disturbance it must cancel (its actuators' passive stiffness on the
housing); with an export's mounting data each set is judged on the structure with it
mounted (mounting.py)."""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np

from .frfset import FrfSet
from .mounting import Mounting


def optimum(h: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """U* = -(H^H H)^-1 H^H d and the residual d + H U* (equal weights)."""
    u, *_ = np.linalg.lstsq(h, -d, rcond=None)
    return u, d + h @ u


def evaluate_sets(
    frf: FrfSet,
    tones_hz: list[float],
    disturbance: np.ndarray,
    sets: Sequence[tuple[int, ...]],
    amplitude_limit_v: float = 60.0,
    mounting: Mounting | None = None,
    force_n: float = 1.0,
) -> list[dict[str, Any]]:
    """disturbance: (n_tones, K) complex sensor-volt phasors at the mounting points, of the
    structure without the candidates (bare housing). With `mounting` each set is judged on
    the structure with it mounted: the optimum, its voltage and the residual start from
    that set's own disturbance (force_n: the mesh force the bare one is for) and paths
    (each member's with the others mounted too). Levels are in
    dB re the disturbance given (the structure as it is today), mounting included;
    mounting_db is the passive change alone."""
    g = frf.at(np.asarray(tones_hz))  # (T, K, I)
    before = np.sum(np.abs(disturbance) ** 2)
    before_per_point = np.sum(np.abs(disturbance) ** 2, axis=0)
    rows = []
    for c in sets:
        if mounting is None:
            d, paths = disturbance, g[:, :, list(c)]
        else:
            d = mounting.disturbance(tones_hz, disturbance, c, force_n)
            paths = mounting.secondary(tones_hz, g, c)
        residual = np.empty_like(d)
        optima = []
        peak = np.zeros(len(c))
        for t in range(len(tones_hz)):
            u, residual[t] = optimum(paths[t], d[t])
            optima.append(u)
            peak += np.abs(u)  # tones add up in the worst case
        after = np.sum(np.abs(residual) ** 2)
        scale = min(1.0, amplitude_limit_v / peak.max()) if peak.max() > 0 else 1.0
        limited = np.empty_like(d)
        for t in range(len(tones_hz)):
            limited[t] = d[t] + paths[t] @ (optima[t] * scale)
        per_point = 10 * np.log10(np.sum(np.abs(residual) ** 2, axis=0) / before_per_point)
        rows.append(
            {
                "set": [frf.candidate_names[i] for i in c],
                "reduction_db": float(10 * np.log10(after / before)),
                "reduction_at_limit_db": float(10 * np.log10(np.sum(np.abs(limited) ** 2) / before)),
                "mounting_db": float(10 * np.log10(np.sum(np.abs(d) ** 2) / before)),
                "peak_volts": [float(v) for v in peak],
                "feasible": bool(peak.max() <= amplitude_limit_v),
                "per_point_db": {p: float(v) for p, v in zip(frf.point_names, per_point, strict=True)},
            }
        )
    # Feasible sets first, each group by its reduction within the voltage limit.
    return sorted(rows, key=lambda r: (not r["feasible"], r["reduction_at_limit_db"]))


def singles_and_pairs(
    frf: FrfSet,
    tones_hz: list[float],
    disturbance: np.ndarray,
    amplitude_limit_v: float = 60.0,
    mounting: Mounting | None = None,
    force_n: float = 1.0,
) -> dict[str, Any]:
    n = len(frf.candidate_names)
    singles = evaluate_sets(frf, tones_hz, disturbance, [(i,) for i in range(n)], amplitude_limit_v, mounting, force_n)
    pairs = [
        c for c in itertools.combinations(range(n), 2) if frf.candidate_housing[c[0]] != frf.candidate_housing[c[1]]
    ]
    return {
        "singles": singles,
        "pairs": evaluate_sets(frf, tones_hz, disturbance, pairs, amplitude_limit_v, mounting, force_n),
    }


def disagreements(energy_order: list[str], attenuation_order: list[str]) -> dict[str, Any]:
    rank_e = {name: i for i, name in enumerate(energy_order)}
    rank_a = {name: i for i, name in enumerate(attenuation_order)}
    moved = [
        {"name": n, "energy_rank": rank_e[n] + 1, "attenuation_rank": rank_a[n] + 1}
        for n in energy_order
        if abs(rank_e[n] - rank_a[n]) >= 2
    ]
    return {
        "same_choice": energy_order[0] == attenuation_order[0],
        "energy_choice": energy_order[0],
        "attenuation_choice": attenuation_order[0],
        "moved_two_or_more": moved,
    }
