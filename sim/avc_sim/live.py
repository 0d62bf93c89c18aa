"""Primary vibration generated block by block at whatever speed and gear the host sets
(the virtual board's disturbance), phase-continuous across blocks.

The same physics as excitation.DisplacementSynthesis for a steady speed: each mesh order
is a tone through the coupled plant's response to its bearing-force pattern, then the
sensor chain's response at that frequency (an LTI chain applied exactly to a tone);
broadband noise is a looped, pre-filtered record. Volts at the ADC input, no bias.
"""

from __future__ import annotations

import numpy as np

from .excitation import BroadbandNoise, GearMesh, mesh_orders
from .sensor import conditioning_filter


class LivePrimary:
    def __init__(
        self,
        plant: object,
        torque_nm: float = 100.0,
        broadband_n_rms: float = 0.02,
        seed: int = 1,
        noise_seconds: float = 6.5536,
    ) -> None:
        self.plant = plant
        self.torque_nm = torque_nm
        self.seed = seed
        self._phase: dict[tuple[int, int], float] = {}  # (gear, order) -> cycles
        self._cache: dict[tuple[int, float], list[tuple[float, np.ndarray]]] = {}
        fs = plant.fs_hz  # type: ignore[attr-defined]
        n_noise = int(noise_seconds * fs)
        chain = plant.chain  # type: ignore[attr-defined]
        rng = np.random.default_rng(seed + 5)
        n_sensors = len(plant.sensors)  # type: ignore[attr-defined]
        noise = np.zeros((n_noise, n_sensors), dtype=np.float32)
        if broadband_n_rms > 0:
            # Conditioned in the frequency domain like a run's disturbance: no start from rest.
            conditioning = conditioning_filter(chain, fs, n_sensors)
            response = plant.primary_response  # type: ignore[attr-defined]
            noise = BroadbandNoise(response, broadband_n_rms, fs, seed + 2, output_filter=conditioning).next(n_noise)
        self._noise = noise + chain.noise_v_rms * rng.standard_normal(noise.shape, dtype=np.float32)
        self._noise_at = 0

    def _orders(self, gear: int, rpm: float) -> list[tuple[float, np.ndarray]]:
        """(frequency, complex volts per sensor) of every mesh order at this speed."""
        key = (gear, round(rpm, 1))
        if key in self._cache:
            return self._cache[key]
        p = self.plant
        mesh = GearMesh(gear=gear, torque_nm=self.torque_nm)
        fs = p.fs_hz  # type: ignore[attr-defined]
        chain = p.chain  # type: ignore[attr-defined]
        out: list[tuple[float, np.ndarray]] = []
        for order in mesh_orders(p.model, mesh, self.seed):  # type: ignore[attr-defined]
            f = float(order.frequency_hz(rpm))
            if not 0 < f < 0.5 * fs:
                out.append((f, np.zeros(len(p.sensors), dtype=complex)))  # type: ignore[attr-defined]
                continue
            response = p.primary_response.frf(np.array([f]))[0] @ order.pattern  # type: ignore[attr-defined]
            volts = response * order.amplitude_n(mesh, rpm) * chain.volts_per_m * chain.response(np.array([f]), fs)[0]
            out.append((f, volts))
        if len(self._cache) > 4096:
            self._cache.clear()
        self._cache[key] = out
        return out

    def block(self, n: int, rpm: float, gear: int) -> np.ndarray:
        fs = self.plant.fs_hz  # type: ignore[attr-defined]
        idx = (self._noise_at + np.arange(n)) % self._noise.shape[0]
        y = self._noise[idx].astype(np.float64)
        self._noise_at = int((self._noise_at + n) % self._noise.shape[0])
        # A gear the gearbox does not have meshes nothing (the board refuses gears beyond
        # AVC_MAX_GEARS; a model may have fewer).
        if rpm > 0 and 0 < gear <= len(self.plant.model.gears.pinion_teeth):  # type: ignore[attr-defined]
            t = np.arange(n) / fs
            for k, (f, volts) in enumerate(self._orders(gear, rpm)):
                start = self._phase.get((gear, k), 0.0)
                theta = 2 * np.pi * (start + f * t)
                y += np.real(volts[None, :] * np.exp(1j * theta)[:, None])
                self._phase[(gear, k)] = (start + f * n / fs) % 1.0
        return y.astype(np.float32)
