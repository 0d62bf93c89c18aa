"""The disturbance with a candidate set mounted (FRF-based coupling of the actuators'
passive stiffness to the bare housing; docs/TOOLS.md section 6, "On the structure with
the set mounted").

A mounted actuator with its voltage at zero pushes on the housing with F = -Z x at its
point, Z its dynamic stiffness through the joint. With the set S mounted the housing's
motion at S is x_S = (I + G_SS Z)^-1 d_S, and the mounting points see

    d_P,mounted = d_P - R_PS Z (I + G_SS Z)^-1 d_S,

d the bare-housing primary, G_SS the bare receptances between the set's points and R_PS
the bare receptances from them to the mounting points (in sensor volts, as d_P).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

KEYS = ("primary_candidates", "receptance_points_candidates", "receptance_candidates", "mount_stiffness")


def complex_interp(f: np.ndarray, grid: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Linear interpolation of real and imaginary parts along the first axis."""
    flat = values.reshape(grid.size, -1)
    out = np.empty((f.size, flat.shape[1]), dtype=complex)
    for k in range(flat.shape[1]):
        out[:, k] = np.interp(f, grid, flat[:, k].real) + 1j * np.interp(f, grid, flat[:, k].imag)
    return out.reshape((f.size,) + values.shape[1:])


@dataclass(frozen=True)
class Mounting:
    freqs_hz: np.ndarray  # (F,)
    candidate_names: tuple[str, ...]
    primary_candidates: np.ndarray  # (F, C) m per N of mesh force, bare
    receptance_points: np.ndarray  # (F, K, C) sensor volts per N, bare, rows of the chosen points
    receptance_candidates: np.ndarray  # (F, C, C) m/N, bare
    stiffness: np.ndarray  # (F, C) N/m

    @staticmethod
    def from_npz(z: Any, point_rows: list[int]) -> Mounting | None:
        """From an open export (avc.inputs.open_npz); None if the file has no mounting
        data (an export older than this, or FRFs that were measured)."""
        present = [key for key in KEYS if key in z]
        if not present:
            return None
        if len(present) < len(KEYS):
            missing = [key for key in KEYS if key not in z]
            raise z.fail(missing[0], f"missing while {', '.join(present)} are there: the mounting data is partial")
        freqs = z.array("freqs_hz", ndim=1)
        names = z.names("candidate_names")
        n_points = len(z.names("point_names"))
        f, c = freqs.size, len(names)
        shapes = {
            "primary_candidates": (f, c),
            "receptance_points_candidates": (f, n_points, c),
            "receptance_candidates": (f, c, c),
            "mount_stiffness": (f, c),
        }
        arrays = {}
        for key, shape in shapes.items():
            a = z.array(key, ndim=len(shape), complex_ok=True)
            if a.shape != shape:
                raise z.fail(key, f"shape {a.shape} does not match {shape} (freqs_hz, points, candidates)")
            arrays[key] = a
        return Mounting(
            freqs.astype(float),
            tuple(names),
            arrays["primary_candidates"],
            arrays["receptance_points_candidates"][:, point_rows, :],
            arrays["receptance_candidates"],
            arrays["mount_stiffness"],
        )

    def disturbance(
        self, tones_hz: list[float], bare: np.ndarray, members: tuple[int, ...], force: float
    ) -> np.ndarray:
        """The mounting points' disturbance (T, K) with the candidates `members` mounted,
        from the bare one (T, K) of the same mesh force (newtons)."""
        f = np.asarray(tones_hz, dtype=float)
        idx = list(members)
        d_s = complex_interp(f, self.freqs_hz, self.primary_candidates[:, idx]) * force  # (T, S)
        r_ps = complex_interp(f, self.freqs_hz, self.receptance_points[:, :, idx])  # (T, K, S)
        g_ss = complex_interp(f, self.freqs_hz, self.receptance_candidates[:, idx][:, :, idx])  # (T, S, S)
        z = complex_interp(f, self.freqs_hz, self.stiffness[:, idx])  # (T, S)
        out = np.array(bare, dtype=complex)
        eye = np.eye(len(idx))
        for t in range(f.size):
            x_s = np.linalg.solve(eye + g_ss[t] * z[t][None, :], d_s[t])  # housing motion at the set
            out[t] = bare[t] - r_ps[t] @ (z[t] * x_s)
        return out

    def secondary(self, tones_hz: list[float], single: np.ndarray, members: tuple[int, ...]) -> np.ndarray:
        """The set's secondary paths (T, K, S) with all its members mounted, from the
        export's columns with each candidate mounted alone (single: (T, K, I)).

        Driving a with the others O of the set mounted and passive: a's own column H_Pa
        (its converter, loop delay and aliasing as exported) plus what the others' passive
        forces add. a's joint force per volt f_a is R_Pa's least-squares share of H_Pa; it
        moves the others' points by G_Oa f_a; on the structure with a mounted (receptances
        G^a = G - G_.a Z_a G_a. / (1 + Z_a G_aa)) their forces are
        F_O = -Z_O (I + G^a_OO Z_O)^-1 G_Oa f_a, and the points see H_Pa + R^a_PO F_O."""
        f = np.asarray(tones_hz, dtype=float)
        idx = list(members)
        r_ps = complex_interp(f, self.freqs_hz, self.receptance_points[:, :, idx])  # (T, K, S)
        g_ss = complex_interp(f, self.freqs_hz, self.receptance_candidates[:, idx][:, :, idx])
        z = complex_interp(f, self.freqs_hz, self.stiffness[:, idx])
        out = np.empty((f.size, r_ps.shape[1], len(idx)), dtype=complex)
        for t in range(f.size):
            for k, a in enumerate(idx):
                column = single[t][:, a]
                out[t][:, k] = column
                others = [o for o in range(len(idx)) if o != k]
                if not others:
                    continue
                r_pa = r_ps[t][:, k]
                joint_force = np.vdot(r_pa, column) / np.vdot(r_pa, r_pa)
                loaded = z[t][k] / (1.0 + z[t][k] * g_ss[t][k, k])  # a's mount on the bare housing
                g_oo = g_ss[t][np.ix_(others, others)] - loaded * np.outer(g_ss[t][others, k], g_ss[t][k, others])
                r_po = r_ps[t][:, others] - loaded * np.outer(r_pa, g_ss[t][k, others])
                z_o = z[t][others]
                x_o = np.linalg.solve(np.eye(len(others)) + g_oo * z_o[None, :], g_ss[t][others, k] * joint_force)
                out[t][:, k] = column - r_po @ (z_o * x_o)
        return out
