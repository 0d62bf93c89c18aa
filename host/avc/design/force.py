"""Actuator force requirement (docs/TOOLS.md section 2): the force an actuator
at a candidate point must apply to cancel the gear-mesh vibration at a mounting point,

    F_required(f) = a_primary(f) / A_ic(f),

a_primary the primary acceleration at mounting point i (the mesh forces of the gear at
the model's excitation points, its bearings or its mesh points, through the structure
without the actuator), A_ic = -w^2 H_ic the transfer accelerance from
candidate c to point i. Evaluated along a speed range for every mesh harmonic, with the
worst case over points and candidates, against what the actuator delivers: its force on
the housing from the coupled IMA model (plant.joint_forces) at its amplitude limit.

F_required is the joint force on the housing, the study's figure. Its voltage has to drive
less or more than that: mounted, the actuator already pushes on the moving housing with
its passive stiffness, F_passive = -Z d_c / (1 + Z G_cc) (d_c the primary displacement at
its point, Z its dynamic stiffness, G_cc the bare receptance there; docs/TOOLS.md
section 2). The margins compare the force at the limit with |F_required - F_passive|,
the part the voltage must supply on the structure with the actuator mounted.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from avc_sim.actuator import JOINTS, mount_stiffness
from avc_sim.excitation import GearMesh, mesh_orders
from avc_sim.model import ModalModel
from avc_sim.plant import joint_forces

STUDY_FORCE_N = 100.0  # the study's design figure over 500-5000 Hz


@dataclass(frozen=True)
class OperatingRange:
    gear: int = 3
    torque_nm: float = 100.0
    rpm_lo: float = 1000.0
    rpm_hi: float = 5000.0
    rpm_step: float = 25.0


def primary_acceleration(model: ModalModel, op: OperatingRange, points: list[str], seed: int = 1) -> dict[str, Any]:
    """Acceleration amplitude (m/s^2) at each point for each mesh tone (engaged pair and
    final drive) over the speed range: {'freqs_hz': (K, H), 'accel': (K, H, P) complex,
    'rpm': (K,)}. The simulator's force model (avc_sim.excitation.mesh_orders)."""
    mesh = GearMesh(gear=op.gear, torque_nm=op.torque_nm)
    rpm = np.arange(op.rpm_lo, op.rpm_hi + 1e-9, op.rpm_step)
    orders = mesh_orders(model, mesh, seed)
    freqs = np.empty((rpm.size, len(orders)))
    accel = np.empty((rpm.size, len(orders), len(points)), dtype=complex)
    for k, order in enumerate(orders):
        f = order.frequency_hz(rpm)
        force = order.amplitude_n(mesh, rpm)[:, None] * order.pattern[None, :]  # (K, B)
        g = model.receptance(f, points, model.excitation_points)  # (K, P, B)
        accel[:, k, :] = -((2 * np.pi * f) ** 2)[:, None] * np.einsum("kpb,kb->kp", g, force)
        freqs[:, k] = f
    return {"rpm": rpm, "freqs_hz": freqs, "accel": accel}


def requirement(
    model: ModalModel,
    op: OperatingRange,
    points: list[str],
    candidates: list[str],
    amplitude_v: float = 60.0,
    band_hz: tuple[float, float] = (500.0, 5000.0),
) -> dict[str, Any]:
    model.need(model.excitation_kind, "the force requirement (the mesh forces act there)")
    if not points or not candidates:
        raise ValueError("the force requirement needs mounting points and actuator candidates")
    prim = primary_acceleration(model, op, points + candidates)
    f = prim["freqs_hz"].ravel()
    both = prim["accel"].reshape(f.size, len(points) + len(candidates))
    inside = (f >= band_hz[0]) & (f <= band_hz[1])
    f, both = f[inside], both[inside]
    order = np.argsort(f)
    f, both = f[order], both[order]
    a, a_c = both[:, : len(points)], both[:, len(points) :]
    w2 = (2 * np.pi * f) ** 2
    accelerance = -w2[:, None, None] * model.receptance(f, points, candidates)  # (F, P, C)
    total = -a[:, :, None] / accelerance  # joint force that cancels point p, (F, P, C)
    required = np.abs(total)
    # The mounted actuator's passive push on the moving housing, which the voltage need not supply.
    passive = np.empty((f.size, len(candidates)), dtype=complex)
    available = np.empty((f.size, len(candidates)))
    for c, name in enumerate(candidates):
        z = mount_stiffness(f, joint=JOINTS[model.housing(name)])
        g_cc = model.receptance(f, [name], [name])[:, 0, 0]
        passive[:, c] = -z * (a_c[:, c] / -w2) / (1.0 + z * g_cc)
        available[:, c] = np.abs(joint_forces(model, f, [name])[:, 0, 0]) * amplitude_v
    active = np.abs(total - passive[:, None, :])
    worst_point = active.max(axis=1)  # (F, C)
    per_candidate: list[dict[str, Any]] = []
    for c, name in enumerate(candidates):
        idx = int(np.argmax(worst_point[:, c]))
        margin_db = 20 * np.log10(available[:, c] / worst_point[:, c])
        per_candidate.append(
            {
                "candidate": name,
                "max_required_n": float(required[:, :, c].max()),
                "max_required_active_n": float(worst_point[idx, c]),
                "at_hz": float(f[idx]),
                "at_point": points[int(np.argmax(active[idx, :, c]))],
                "min_available_n": float(available[:, c].min()),
                "worst_margin_db": float(margin_db.min()),
                "share_of_band_short_percent": float(100 * np.mean(margin_db < 0)),
            }
        )
    best = max(per_candidate, key=lambda r: r["worst_margin_db"])
    return {
        "operating": op.__dict__,
        "points": points,
        "candidates": candidates,
        "amplitude_v": amplitude_v,
        "band_hz": band_hz,
        "freqs_hz": f,
        "required_n": required,
        "required_active_n": active,
        "available_n": available,
        "per_candidate": per_candidate,
        "worst_case_n": float(required.max()),
        "worst_case_active_n": float(worst_point.max()),
        "best_candidate": best["candidate"],
        "study_force_n": STUDY_FORCE_N,
    }


def format_report(r: dict[str, Any]) -> str:
    op = r["operating"]
    lines = [
        f"gear {op['gear']}, {op['torque_nm']:.0f} Nm, {op['rpm_lo']:.0f}-{op['rpm_hi']:.0f} rpm, mesh harmonics in "
        f"{r['band_hz'][0]:.0f}-{r['band_hz'][1]:.0f} Hz; actuator at {r['amplitude_v']:.0f} V amplitude"
    ]
    lines.append(
        "candidate  max required (N)  by the voltage, mounted (N)  at Hz  at point  worst margin (dB)  band short (%)",
    )
    lines.append(
        "  (max required: the joint force anywhere in the band; at Hz, at point: where the voltage's force peaks)"
    )
    for c in r["per_candidate"]:
        lines.append(
            f"{c['candidate']:>9} {c['max_required_n']:>17.1f} {c['max_required_active_n']:>28.1f} "
            f"{c['at_hz']:>6.0f} {c['at_point']:>9} {c['worst_margin_db']:>18.1f} "
            f"{c['share_of_band_short_percent']:>15.1f}"
        )
    lines.append(
        f"worst case over points and candidates: {r['worst_case_n']:.1f} N of joint force (study's design figure: "
        f"{r['study_force_n']:.0f} N), {r['worst_case_active_n']:.1f} N of it from the voltage with the actuator "
        f"mounted (the margins); best candidate: {r['best_candidate']}"
    )
    return "\n".join(lines)


def plot(r: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    f = r["freqs_hz"]
    for c, name in enumerate(r["candidates"]):
        line = ax.semilogy(
            f, r["required_active_n"][:, :, c].max(axis=1), lw=0.8, label=f"{name} required (worst point)"
        )
        ax.semilogy(f, r["available_n"][:, c], "--", lw=0.8, color=line[0].get_color())
    ax.axhline(r["study_force_n"], color="k", lw=0.8, ls=":", label="study: 100 N")
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("force amplitude (N)")
    ax.set_title(
        "force the voltage must drive to cancel the mesh harmonics, actuator mounted (solid),\n"
        "and available at the voltage limit (dashed)",
        fontsize=9,
    )
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
