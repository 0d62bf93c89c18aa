"""The coupled linear plant: housing modes plus inertial-mass actuators at candidate
points, as a continuous state-space model and its exact discrete-time modal form.

States: modal q (R), q' (R), then per actuator xa, xb, xa', xb'. Inputs: actuator
voltages (one per actuator) then forces at every named point. Outputs: displacement at
every named point. The discrete form holds the inputs constant over a sample (zero-order
hold, the DAC) and is diagonal: z[k+1] = lam z[k] + beta u[k], y[k] = Re(C z[k]), which is
exact for any stiffness (the 3e10 N/m joint included) and cheap per sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .actuator import JOINTS, ImaParams, Joint
from .kept import KeptGrids
from .model import ModalModel


@dataclass
class StateSpace:
    a: np.ndarray
    b: np.ndarray  # (n, na + P)
    c: np.ndarray  # (P, n) displacement at every point
    n_actuators: int
    point_names: list[str]


def coupled_state_space(
    model: ModalModel, actuator_points: list[str], ima: ImaParams | None = None, joints: dict[str, Joint] | None = None
) -> StateSpace:
    joints = joints or JOINTS
    ima = ima or ImaParams()
    r = model.freqs_hz.size
    na = len(actuator_points)
    p = len(model.points)
    n = 2 * r + 4 * na
    wr = 2 * np.pi * model.freqs_hz
    phi = model.shapes  # (R, P)
    a = np.zeros((n, n))
    b = np.zeros((n, na + p))
    iq, iv = slice(0, r), slice(r, 2 * r)
    a[iq, iv] = np.eye(r)
    a[iv, iq] = -np.diag(wr**2)
    a[iv, iv] = -np.diag(2 * model.damping * wr)
    b[iv, na:] = phi  # point forces project onto the modes
    for k, name in enumerate(actuator_points):
        j = joints[model.housing(name)]
        g = phi[:, model.index(name)]  # mode shape at the attachment point
        xa, xb, va, vb = 2 * r + k, 2 * r + na + k, 2 * r + 2 * na + k, 2 * r + 3 * na + k
        a[xa, va] = 1.0
        a[xb, vb] = 1.0
        kp, cp, kj, cj = (
            ima.stack_stiffness_n_per_m,
            ima.stack_damping_ns_per_m,
            j.stiffness_n_per_m,
            j.damping_ns_per_m,
        )
        ma, mb, ke = ima.moving_mass_kg, ima.base_mass_kg, ima.force_constant_n_per_v
        # Moving mass.
        a[va, xa] += -kp / ma
        a[va, xb] += kp / ma
        a[va, va] += -cp / ma
        a[va, vb] += cp / ma
        b[va, k] = ke / ma
        # Base: stack, then the joint to the housing point xg = g . q.
        a[vb, xa] += kp / mb
        a[vb, xb] += -(kp + kj) / mb
        a[vb, va] += cp / mb
        a[vb, vb] += -(cp + cj) / mb
        a[vb, iq] += kj * g / mb
        a[vb, iv] += cj * g / mb
        b[vb, k] = -ke / mb
        # Joint force on the housing, F = kj (xb - xg) + cj (xb' - xg'), onto the modes.
        a[iv, xb] += kj * g
        a[iv, vb] += cj * g
        a[iv, iq] += -kj * np.outer(g, g)
        a[iv, iv] += -cj * np.outer(g, g)
    c = np.zeros((p, n))
    c[:, iq] = phi.T
    return StateSpace(a, b, c, na, model.point_names)


@dataclass
class DiscreteModal:
    """z[k+1] = lam * z[k] + beta @ u[k];  y[k] = Re(c @ z[k])  (conjugate pairs folded)."""

    lam: np.ndarray  # (M,) complex
    beta: np.ndarray  # (M, n_inputs) complex
    c: np.ndarray  # (n_outputs, M) complex, factor 2 of a folded pair included
    fs_hz: float
    evals: np.ndarray | None = None  # (M,) the continuous eigenvalues lam came from

    _kept: KeptGrids = field(default_factory=lambda: KeptGrids(4), init=False, repr=False, compare=False)

    def frf(self, freqs_hz: np.ndarray, inputs: slice | list[int] | None = None) -> np.ndarray:
        """Exact discrete-time response (n_freqs, n_outputs, n_inputs) from u[k] to y[k].

        The real part of the folded form is not analytic in z, so the response to a tone
        is built from its two exponentials: y = Re(c diag(1/(z - lam)) beta) for real u.
        The answers for the last few large grids of all inputs are kept (read-only): every
        run on a cached plant asks for its controller table's. Kept answers assume lam,
        beta and c are not changed after the first call (a drift makes a new model)."""
        freqs = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
        if inputs is not None:
            return self._frf(freqs, inputs)
        return self._kept.get(freqs.tobytes(), freqs.size, lambda: self._frf(freqs, None))

    def _frf(self, freqs_hz: np.ndarray, inputs: slice | list[int] | None) -> np.ndarray:
        beta = self.beta if inputs is None else self.beta[:, inputs]
        z = np.exp(2j * np.pi * np.asarray(freqs_hz, dtype=float) / self.fs_hz)
        # u[k] = Re(U z^k) = (U z^k + conj(U) conj(z)^k) / 2 -> y = Re(...) of both parts.
        g_pos = 1.0 / (z[:, None] - self.lam[None, :])  # (F, M)
        g_neg = 1.0 / (np.conj(z)[:, None] - self.lam[None, :])
        pos = np.einsum("om,fm,mi->foi", self.c, g_pos, beta, optimize=True)
        neg = np.einsum("om,fm,mi->foi", self.c, g_neg, beta, optimize=True)
        # Re(c z) with z = pos-part + neg-part: response phasor = (pos + conj(neg)) / 2.
        return 0.5 * (pos + np.conj(neg))


def zero_order_hold(evals: np.ndarray, fs_hz: float) -> np.ndarray:
    """Integral of e^{s tau} over one sample, (e^{s T} - 1) / s (T for s = 0): the input gain
    of a diagonal mode under the DAC's zero-order hold."""
    t = 1.0 / fs_hz
    lam = np.exp(evals * t)
    return np.where(np.abs(evals) > 0, (lam - 1.0) / np.where(evals == 0, 1.0, evals), t)


Eigen = tuple[np.ndarray, np.ndarray, np.ndarray]  # eigenvalues, eigenvectors and their inverse


def eigen(ss: StateSpace) -> Eigen:
    """The coupled system's eigendecomposition, once for every form built from it."""
    evals, vecs = np.linalg.eig(ss.a)
    return evals, vecs, np.linalg.inv(vecs)


def discretise(
    ss: StateSpace, fs_hz: float, outputs: list[int] | None = None, decomposed: Eigen | None = None
) -> DiscreteModal:
    """Exact zero-order-hold discretisation in modal coordinates."""
    evals, vecs, vinv = decomposed or eigen(ss)
    t = 1.0 / fs_hz
    lam = np.exp(evals * t)
    # Exact ZOH for a diagonal system: integral of e^{s tau} over one sample.
    hold = zero_order_hold(evals, fs_hz)
    beta = hold[:, None] * (vinv @ ss.b)
    c = (ss.c if outputs is None else ss.c[outputs]) @ vecs
    # Fold conjugate pairs: keep Im > 0 (twice their real part), and real modes once.
    scale = np.abs(evals) + 1e-30
    upper = evals.imag > 1e-9 * scale
    real = np.abs(evals.imag) <= 1e-9 * scale
    keep = upper | real
    weight = np.where(upper, 2.0, 1.0)[keep]
    return DiscreteModal(lam[keep], beta[keep], c[:, keep] * weight[None, :], fs_hz, evals[keep])


def coupled_receptance(
    model: ModalModel,
    freqs_hz: np.ndarray,
    actuator_points: list[str],
    outputs: list[str],
    ima: ImaParams | None = None,
    joints: dict[str, Joint] | None = None,
) -> np.ndarray:
    """Displacement per actuator volt (m/V), (n_freqs, n_outputs, n_actuators), by impedance
    coupling in the frequency domain: an independent check of the state-space model."""
    forces = joint_forces(model, freqs_hz, actuator_points, ima, joints)
    g_oa = model.receptance(freqs_hz, outputs, actuator_points)  # (F, O, na)
    return np.einsum("foa,fab->fob", g_oa, forces)


def joint_forces(
    model: ModalModel,
    freqs_hz: np.ndarray,
    actuator_points: list[str],
    ima: ImaParams | None = None,
    joints: dict[str, Joint] | None = None,
) -> np.ndarray:
    """Force each joint puts on the housing per volt of each actuator, (n_freqs, na, na)."""
    joints = joints or JOINTS
    ima = ima or ImaParams()
    na = len(actuator_points)
    w = 2 * np.pi * np.asarray(freqs_hz, dtype=float)
    g_aa = model.receptance(freqs_hz, actuator_points, actuator_points)  # (F, na, na)
    out = np.empty((w.size, na, na), dtype=complex)
    for f, wi in enumerate(w):
        # Unknowns per actuator: xa, xb, and the joint force F on the housing.
        n = 3 * na
        m = np.zeros((n, n), dtype=complex)
        rhs = np.zeros((n, na), dtype=complex)
        for k, name in enumerate(actuator_points):
            j = joints[model.housing(name)]
            zp = ima.stack_stiffness_n_per_m + 1j * wi * ima.stack_damping_ns_per_m
            zj = j.stiffness_n_per_m + 1j * wi * j.damping_ns_per_m
            ia, ib, i_f = k, na + k, 2 * na + k
            m[ia, ia] = -(wi**2) * ima.moving_mass_kg + zp
            m[ia, ib] = -zp
            rhs[ia, k] = ima.force_constant_n_per_v
            m[ib, ia] = -zp
            m[ib, ib] = -(wi**2) * ima.base_mass_kg + zp
            m[ib, i_f] = 1.0  # the joint force pulls the base back: -F
            rhs[ib, k] = -ima.force_constant_n_per_v
            # F = zj (xb - xg), xg = sum_l G_kl F_l  ->  F - zj xb + zj sum_l G_kl F_l = 0
            m[i_f, i_f] += 1.0
            m[i_f, ib] = -zj
            for other in range(na):
                m[i_f, 2 * na + other] += zj * g_aa[f, k, other]
        sol = np.linalg.solve(m, rhs)  # (n, na)
        out[f] = sol[2 * na :, :]  # joint forces per volt of each actuator
    return out


@dataclass
class ContinuousModal:
    """H(w) = C V diag(1 / (j w - s)) V^-1 B of the coupled plant: tonal steady state."""

    evals: np.ndarray
    c: np.ndarray  # (n_outputs, n)
    b: np.ndarray  # (n, n_inputs)

    _kept: KeptGrids = field(default_factory=lambda: KeptGrids(4), init=False, repr=False, compare=False)

    def frf(self, freqs_hz: np.ndarray, chunk: int = 4096) -> np.ndarray:
        """(n_freqs, n_outputs, n_inputs), as a sum of residues / (j w - s): one matmul.
        The answers for the last few large grids are kept (read-only): the broadband noise
        of every run on a cached plant asks for the same one."""
        freqs = np.atleast_1d(np.asarray(freqs_hz, dtype=float))
        return self._kept.get(freqs.tobytes(), freqs.size, lambda: self._frf(freqs, chunk))

    def _frf(self, freqs: np.ndarray, chunk: int) -> np.ndarray:
        n_out, n_in = self.c.shape[0], self.b.shape[1]
        residues = (self.c.T[:, :, None] * self.b[:, None, :]).reshape(self.evals.size, n_out * n_in)
        out = np.empty((freqs.size, n_out * n_in), dtype=complex)
        for start in range(0, freqs.size, chunk):
            jw = 2j * np.pi * freqs[start : start + chunk]
            out[start : start + chunk] = (1.0 / (jw[:, None] - self.evals[None, :])) @ residues
        return out.reshape(freqs.size, n_out, n_in)


def continuous_modal(
    ss: StateSpace, outputs: list[int], inputs: list[int], decomposed: Eigen | None = None
) -> ContinuousModal:
    evals, vecs, vinv = decomposed or eigen(ss)
    return ContinuousModal(evals, ss.c[outputs] @ vecs, vinv @ ss.b[:, inputs])
