"""Substructure coupling (docs/TOOLS.md section 2, "Substructures"): two or more modal
models (a housing, a gear train, a test-rig frame) joined at named points by springs and
dampers (bearings, mounts) or rigid constraints (a locked flange), and points tied to the
ground the same ways.

Points are named "SUB:POINT". Two forms that agree to numerical precision:

- frequency domain, FRF-based substructuring with Lagrange multipliers (LM-FBS): with Y
  the uncoupled receptances (block diagonal) at the connected and the wanted points, B the
  signed Boolean map from the points to each connection's relative displacement and Y_j
  each connection's own flexibility (1 / (k + j w c); 0 when rigid),

      Y_coupled = Y - Y B^T (B Y B^T + Y_j)^-1 B Y;

- second order in the substructures' modal coordinates q (mass-normalised, so M = I,
  K = diag(w_r^2), C = diag(2 zeta_r w_r)): each spring or damper adds
  k psi^T psi and c psi^T psi (psi the connection's row of mode shapes, +phi at one
  end, -phi at the other), each rigid connection a constraint psi q = 0 removed by a null
  space basis T (q = T eta). That is `CoupledSystem`: its receptances by direct solution,
  and `modal_model()` for the simulator, whose modes are the assembly's undamped ones
  with the modal damping of diag(Phi^T C Phi) (exact for proportional damping; a joint
  damper's cross terms between modes are dropped, which the docs quantify).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

from .model import Gears, ModalModel, ModelError, Point


@dataclass(frozen=True)
class Connection:
    a: str  # "SUB:POINT"
    b: str | None = None  # None: to the ground
    stiffness_n_per_m: float | None = None  # None: rigid
    damping_ns_per_m: float = 0.0

    def flexibility(self, w: float) -> complex:
        if self.stiffness_n_per_m is None:
            return 0.0
        return 1.0 / (self.stiffness_n_per_m + 1j * w * self.damping_ns_per_m)


def split(name: str, subs: dict[str, ModalModel]) -> tuple[str, str]:
    sub, sep, point = name.partition(":")
    if not sep or sub not in subs:
        raise ModelError(f"{name!r}: expected SUB:POINT with SUB one of {', '.join(subs)}")
    subs[sub].index(point)  # names the point or raises
    return sub, point


def couple_frf(
    freqs_hz: np.ndarray,
    subs: dict[str, ModalModel],
    connections: list[Connection],
    outputs: list[str],
    inputs: list[str],
) -> np.ndarray:
    """Coupled receptances (F, O, I) in m/N between named points, by LM-FBS."""
    points: list[str] = []
    for c in connections:
        points += [c.a] + ([c.b] if c.b is not None else [])
    points += outputs + inputs
    points = list(dict.fromkeys(points))
    by_sub: dict[str, list[int]] = {}
    for i, p in enumerate(points):
        by_sub.setdefault(split(p, subs)[0], []).append(i)
    f = np.asarray(freqs_hz, dtype=float)
    n = len(points)
    y = np.zeros((f.size, n, n), dtype=complex)
    for sub, idx in by_sub.items():
        names = [split(points[i], subs)[1] for i in idx]
        y[np.ix_(range(f.size), idx, idx)] = subs[sub].receptance(f, names, names)
    b = np.zeros((len(connections), n))
    for k, c in enumerate(connections):
        b[k, points.index(c.a)] = 1.0
        if c.b is not None:
            b[k, points.index(c.b)] = -1.0
    out_idx = [points.index(p) for p in outputs]
    in_idx = [points.index(p) for p in inputs]
    result = np.empty((f.size, len(outputs), len(inputs)), dtype=complex)
    for m, fm in enumerate(f):
        w = 2 * np.pi * fm
        yj = np.diag([c.flexibility(w) for c in connections])
        yb = y[m] @ b.T
        coupled = y[m] - yb @ np.linalg.solve(b @ yb + yj, b @ y[m])
        result[m] = coupled[np.ix_(out_idx, in_idx)]
    return result


@dataclass
class CoupledSystem:
    """M eta'' + C eta' + K eta = T^T Phi^T f, displacements Phi T eta."""

    m: np.ndarray
    c: np.ndarray
    k: np.ndarray
    shapes: dict[str, np.ndarray]  # "SUB:POINT" -> row of Phi T (the point's displacement per eta)

    def receptance(self, freqs_hz: np.ndarray, outputs: list[str], inputs: list[str]) -> np.ndarray:
        out = np.array([self.shapes[p] for p in outputs])
        inp = np.array([self.shapes[p] for p in inputs])
        f = np.asarray(freqs_hz, dtype=float)
        result = np.empty((f.size, len(outputs), len(inputs)), dtype=complex)
        for i, fi in enumerate(f):
            w = 2 * np.pi * fi
            result[i] = out @ np.linalg.solve(self.k - w**2 * self.m + 1j * w * self.c, inp.T)
        return result

    def modal_model(self, name: str, points: list[Point], gears: Gears) -> ModalModel:
        """The assembly as a modal model at the given points (their names "SUB:POINT"
        or plain names that appear once), for every tool that takes --plant."""
        evals, vecs = linalg.eigh(self.k, self.m)  # mass-normalised: V^T M V = I
        keep = evals > 1e-9 * np.abs(evals).max()  # a substructure given rigid-body (0 Hz) modes
        if not np.all(keep):
            raise ModelError(f"{name}: the assembly has {int((~keep).sum())} rigid-body modes; tie it to the ground")
        wr = np.sqrt(evals)
        zeta = np.diag(vecs.T @ self.c @ vecs) / (2 * wr)
        rows = np.array([self.shapes[self.full_name(p.name)] for p in points])  # (P, n)
        return ModalModel(name, points, wr / (2 * np.pi), zeta, (rows @ vecs).T, gears)

    def full_name(self, name: str) -> str:
        if name in self.shapes:
            return name
        matches = [k for k in self.shapes if k.partition(":")[2] == name]
        if len(matches) != 1:
            raise ModelError(f"point {name!r}: {'not in' if not matches else 'ambiguous in'} the assembly")
        return matches[0]


def assemble(subs: dict[str, ModalModel], connections: list[Connection]) -> CoupledSystem:
    """The coupled second-order system in the substructures' modal coordinates."""
    offsets, n = {}, 0
    for sub, model in subs.items():
        offsets[sub] = n
        n += model.freqs_hz.size
    k = np.zeros((n, n))
    c = np.zeros((n, n))
    for sub, model in subs.items():
        o, r = offsets[sub], model.freqs_hz.size
        wr = 2 * np.pi * model.freqs_hz
        k[o : o + r, o : o + r] = np.diag(wr**2)
        c[o : o + r, o : o + r] = np.diag(2 * model.damping * wr)

    def row(name: str) -> np.ndarray:
        sub, point = split(name, subs)
        v = np.zeros(n)
        o, r = offsets[sub], subs[sub].freqs_hz.size
        v[o : o + r] = subs[sub].shapes[:, subs[sub].index(point)]
        return v

    constraints = []
    for conn in connections:
        psi = row(conn.a) - (row(conn.b) if conn.b is not None else 0.0)
        if conn.stiffness_n_per_m is None:
            constraints.append(psi)
        else:
            k += conn.stiffness_n_per_m * np.outer(psi, psi)
            c += conn.damping_ns_per_m * np.outer(psi, psi)
    t = linalg.null_space(np.array(constraints)) if constraints else np.eye(n)
    shapes = {}
    for sub, model in subs.items():
        for p in model.point_names:
            shapes[f"{sub}:{p}"] = row(f"{sub}:{p}") @ t
    return CoupledSystem(t.T @ t, t.T @ c @ t, t.T @ k @ t, shapes)
