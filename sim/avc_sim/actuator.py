"""Piezo inertial-mass actuator (IMA) and its joint to the housing (docs/TOOLS.md section 3).

    m_a xa'' + c_p (xa' - xb') + k_p (xa - xb) = F_p,                F_p = Ke V
    m_b xb'' + c_j (xb' - xg') + k_j (xb - xg) = -F_p + c_p (xa' - xb') + k_p (xa - xb)

Sign convention: positive displacements and forces point away from the housing surface;
the force the actuator puts on the housing is F_a = c_j (xb' - xg') + k_j (xb - xg).
Masses: the study gives only the total (59.6 g); the split below is an assumption.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ImaParams:
    moving_mass_kg: float = 0.040
    base_mass_kg: float = 0.0196
    stack_stiffness_n_per_m: float = 1.8e8
    stack_damping_ns_per_m: float = 170.0  # about 3 % of critical for the stack mode
    force_constant_n_per_v: float = 5.0


@dataclass(frozen=True)
class Joint:
    stiffness_n_per_m: float
    damping_ns_per_m: float


# Joint stiffness and damping for the two mounts (docs/TOOLS.md section 3).
JOINTS = {"clutch": Joint(3e7, 500.0), "transverse": Joint(3e10, 750.0)}


def _base_motion(freqs_hz: np.ndarray, ima: ImaParams, joint: Joint) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The joint's impedance zj and the base displacement xb of the 2-DOF actuator, per volt
    on a rigid base and per metre of the housing's displacement with the voltage at zero,
    each (F,): one 2x2 solve per frequency with both right-hand sides."""
    w = 2 * np.pi * np.asarray(freqs_hz, dtype=float)
    zp = ima.stack_stiffness_n_per_m + 1j * w * ima.stack_damping_ns_per_m
    zj = joint.stiffness_n_per_m + 1j * w * joint.damping_ns_per_m
    m = np.empty((w.size, 2, 2), dtype=complex)
    m[:, 0, 0] = -(w**2) * ima.moving_mass_kg + zp
    m[:, 0, 1] = m[:, 1, 0] = -zp
    m[:, 1, 1] = -(w**2) * ima.base_mass_kg + zp + zj
    rhs = np.zeros((w.size, 2, 2), dtype=complex)
    rhs[:, 0, 0], rhs[:, 1, 0] = ima.force_constant_n_per_v, -ima.force_constant_n_per_v  # a volt, xg = 0
    rhs[:, 1, 1] = zj  # a metre of xg, no voltage
    x = np.linalg.solve(m, rhs)
    return zj, x[:, 1, 0], x[:, 1, 1]


def rigid_base_force(
    freqs_hz: np.ndarray, ima: ImaParams = ImaParams(), joint: Joint = JOINTS["transverse"]
) -> np.ndarray:
    """Force on a rigid base per actuator volt (N/V): the actuator's own 2-DOF response."""
    zj, xb_per_volt, _ = _base_motion(freqs_hz, ima or ImaParams(), joint or JOINTS["transverse"])
    return zj * xb_per_volt  # xg = 0


def mount_stiffness(
    freqs_hz: np.ndarray, ima: ImaParams = ImaParams(), joint: Joint = JOINTS["transverse"]
) -> np.ndarray:
    """Passive dynamic stiffness the mounted actuator (voltage held at zero) adds at its
    point (N/m): the joint force on the housing is F = T V - Z x_g, with T the blocked
    force per volt (rigid_base_force) and x_g the housing's displacement there. Mounting
    it turns a bare receptance G into G (1 + Z G)^-1 at its point."""
    zj, _, xb_per_metre = _base_motion(freqs_hz, ima, joint)
    return -zj * (xb_per_metre - 1.0)
