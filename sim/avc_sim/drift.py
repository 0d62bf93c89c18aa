"""Slow change of the structure while it runs: the housing warms up (its modes move down
in frequency as the modulus falls), damping changes, the piezo stack's force per volt
falls with DC bias or age. Applied to the plant the controller drives (the kernel's
modes, chunk by chunk) and to the primary vibration (the tones' response), so that both
paths drift together as they do on a bench.

Every mode of the coupled plant moves by the same fraction: a uniform change of
stiffness (temperature) scales all natural frequencies alike. Damping ratios change by
damping_percent; the actuators' input vectors scale by actuator_gain. The change is
linear in time from start_s over duration_s, then held. Broadband noise is not drifted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plant import ContinuousModal, zero_order_hold

LEVELS = 41  # drift levels the primary response is computed at, interpolated between


@dataclass(frozen=True)
class Drift:
    start_s: float = 0.0
    duration_s: float = 60.0
    frequency_percent: float = 0.0
    damping_percent: float = 0.0
    actuator_gain: float = 1.0  # force per volt at the end, times the start's

    def progress(self, t_s: np.ndarray | float) -> np.ndarray:
        """0 before start_s, 1 after start_s + duration_s, linear between."""
        t = np.asarray(t_s, dtype=float)
        return np.clip((t - self.start_s) / max(self.duration_s, 1e-9), 0.0, 1.0)

    @property
    def moves_modes(self) -> bool:
        return self.frequency_percent != 0.0 or self.damping_percent != 0.0

    def evals(self, evals: np.ndarray, level: float) -> np.ndarray:
        """Continuous eigenvalues at a drift level: w (1 + f), zeta (1 + d)."""
        f = 1.0 + level * self.frequency_percent / 100.0
        d = 1.0 + level * self.damping_percent / 100.0
        return evals.real * f * d + 1j * evals.imag * f

    def gain(self, level: float) -> float:
        return 1.0 + level * (self.actuator_gain - 1.0)

    def discrete(
        self, evals: np.ndarray, beta: np.ndarray, fs_hz: float, level: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's (lam, beta) at a level from the continuous eigenvalues of its modes
        and their input vectors at level 0 (zero-order hold: beta = (lam - 1) / s V^-1 B)."""
        moved = self.evals(evals, level)
        lam = np.exp(moved / fs_hz)
        hold0 = zero_order_hold(evals, fs_hz)
        hold1 = zero_order_hold(moved, fs_hz)
        return lam, beta * (hold1 / hold0)[:, None] * self.gain(level)

    def response(self, response: ContinuousModal, level: float) -> ContinuousModal:
        return ContinuousModal(self.evals(response.evals, level), response.c, response.b)


def tone_response(
    drift: Drift | None, response: ContinuousModal, grid_hz: np.ndarray, pattern: np.ndarray
) -> np.ndarray:
    """Response to a force pattern on a frequency grid, (G, out), or (LEVELS, G, out) at
    the drift levels when the modes move."""
    if drift is None or not drift.moves_modes:
        return response.frf(grid_hz) @ pattern
    levels = np.linspace(0.0, 1.0, LEVELS)
    return np.stack([drift.response(response, float(x)).frf(grid_hz) @ pattern for x in levels])


def interpolate(p: np.ndarray, grid_hz: np.ndarray, f_hz: np.ndarray, level: np.ndarray | None) -> np.ndarray:
    """p (G, out) or (LEVELS, G, out) at each sample's frequency (and drift level): (n, out)."""
    f_hz = np.broadcast_to(np.asarray(f_hz, dtype=float), (len(level),) if level is not None else np.shape(f_hz))
    if p.ndim == 2:
        return np.stack([np.interp(f_hz, grid_hz, p[:, o].real) + 1j * np.interp(f_hz, grid_hz, p[:, o].imag)
                         for o in range(p.shape[1])], axis=1)  # fmt: skip
    assert level is not None
    x = level * (LEVELS - 1)
    i = np.minimum(np.floor(x).astype(int), LEVELS - 2)
    w = (x - i)[:, None]
    out = np.empty((f_hz.size, p.shape[2]), dtype=complex)
    for k in np.unique(i):
        rows = np.flatnonzero(i == k)
        lo = interpolate(p[k], grid_hz, f_hz[rows], None)
        hi = interpolate(p[k + 1], grid_hz, f_hz[rows], None)
        out[rows] = (1.0 - w[rows]) * lo + w[rows] * hi
    return out
