"""Shared helpers for the Python tests: an independent narrowband plant."""

from __future__ import annotations

import numpy as np
import pytest

FS = 20000.0


class FirPlant:
    """Per (sensor, actuator) FIR taps behind a one-sample latency; tonal disturbance."""

    def __init__(self, taps: np.ndarray, tones: dict[float, np.ndarray]) -> None:
        self.taps = taps  # (ns, na, m)
        self.tones = tones  # f -> complex phasors (ns,)
        self.history = np.zeros((taps.shape[1], taps.shape[2]))

    def response(self, f: float) -> np.ndarray:
        m = np.arange(self.taps.shape[2])
        return (self.taps * np.exp(-2j * np.pi * f * (1 + m) / FS)).sum(axis=2)

    def disturbance(self, n: int) -> np.ndarray:
        k = np.arange(n)
        return sum(np.real(d[None, :] * np.exp(2j * np.pi * f * k / FS)[:, None]) for f, d in self.tones.items())

    def run(self, controller, n: int) -> np.ndarray:
        d = self.disturbance(n)
        e_log = np.empty_like(d)
        for k in range(n):
            e = d[k] + np.einsum("sam,am->s", self.taps, self.history)
            e_log[k] = e
            u = controller.step(e)
            self.history = np.roll(self.history, 1, axis=1)
            self.history[:, 0] = u
        return e_log


def phasors(x: np.ndarray, f: float, start: int) -> np.ndarray:
    """2/N sum x e^{-j w k} over samples start..end (whole periods), per column."""
    k = np.arange(start, x.shape[0])
    return 2.0 * (x[start:] * np.exp(-2j * np.pi * f * k / FS)[:, None]).mean(axis=0)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
