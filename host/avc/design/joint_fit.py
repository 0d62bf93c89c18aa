"""Fit of an actuator joint's stiffness and damping (kj, cj) to a measured secondary path
(docs/TOOLS.md section 3, "Fitting the joint"): the joint between the actuator's base and
the housing is the least known part of the coupled plant (a bolted or glued face), and it
sets the path's level and phase above the joint's own resonance.

The model's path is the simulator's exact discrete one (sensor volts per actuator volt,
build_plant) with the candidate's joint replaced; the residual is the complex log ratio
log(H_model / H_measured) over the band's frequencies and the measured points (level in
nepers and phase in radians alike), minimised over log kj, log cj by
scipy.optimize.least_squares within physical bounds.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import optimize
from tqdm import tqdm

from avc_sim.actuator import JOINTS, Joint
from avc_sim.model import ModalModel
from avc_sim.runner import build_plant

STIFFNESS_RANGE_N_PER_M = (1e5, 1e12)
DAMPING_RANGE_NS_PER_M = (1.0, 1e5)


def fit_joint(
    model: ModalModel,
    freqs_hz: np.ndarray,
    measured: np.ndarray,
    points: list[str],
    candidate: str,
    fs_hz: float,
    progress: bool = False,
) -> dict[str, Any]:
    """measured: (F, P) sensor volts per actuator volt at `points` for `candidate` alone."""
    housing = model.housing(candidate)
    start = JOINTS[housing]
    sensors = tuple(points)

    bar = tqdm(desc=f"joint fit {candidate}", unit="plant", disable=not progress)

    def path(theta: np.ndarray) -> np.ndarray:
        joint = Joint(float(np.exp(theta[0])), float(np.exp(theta[1])))
        joints = dict(JOINTS) | {housing: joint}
        bar.update(1)
        return build_plant(model, fs_hz, sensors, (candidate,), joints=joints).secondary(freqs_hz)[:, :, 0]

    usable = np.abs(measured) > 0

    def residual(theta: np.ndarray) -> np.ndarray:
        ratio = np.log(path(theta)[usable] / measured[usable])
        phase = np.angle(np.exp(1j * ratio.imag))  # wrapped
        return np.concatenate([ratio.real, phase])

    theta0 = np.log([start.stiffness_n_per_m, start.damping_ns_per_m])
    lo = np.log([STIFFNESS_RANGE_N_PER_M[0], DAMPING_RANGE_NS_PER_M[0]])
    hi = np.log([STIFFNESS_RANGE_N_PER_M[1], DAMPING_RANGE_NS_PER_M[1]])
    theta0 = np.clip(theta0, lo + 1e-9, hi - 1e-9)
    before = residual(theta0)
    result = optimize.least_squares(residual, theta0, bounds=(lo, hi), x_scale=1.0, diff_step=1e-3)
    bar.close()
    after = result.fun
    # How well the data pins each parameter: the change of the rms residual for a factor
    # e (one neper) in it, from the Jacobian at the optimum.
    sensitivity = np.sqrt(np.mean(result.jac**2, axis=0))

    def rms_db(r: np.ndarray) -> float:
        n = r.size // 2
        return float(np.sqrt(np.mean((20 / np.log(10) * r[:n]) ** 2)))

    def rms_deg(r: np.ndarray) -> float:
        n = r.size // 2
        return float(np.degrees(np.sqrt(np.mean(r[n:] ** 2))))

    notes = []
    names = ("stiffness", "damping")
    for k in range(2):
        if sensitivity[k] < 0.01:
            notes.append(
                f"the {names[k]} is not identifiable from this path (a factor e changes the path by under 1 %): "
                "the joint is effectively rigid or its resonance lies outside the band"
            )
        if result.active_mask[k] != 0:
            notes.append(f"the {names[k]} ended at its bound")
    return {
        "candidate": candidate,
        "housing": housing,
        "initial": {"stiffness_n_per_m": start.stiffness_n_per_m, "damping_ns_per_m": start.damping_ns_per_m},
        "fitted": {"stiffness_n_per_m": float(np.exp(result.x[0])), "damping_ns_per_m": float(np.exp(result.x[1]))},
        "rms_db": {"before": rms_db(before), "after": rms_db(after)},
        "rms_deg": {"before": rms_deg(before), "after": rms_deg(after)},
        "sensitivity_per_neper": {"stiffness": float(sensitivity[0]), "damping": float(sensitivity[1])},
        "band_hz": [float(freqs_hz[0]), float(freqs_hz[-1])],
        "points": points,
        "notes": notes,
    }
