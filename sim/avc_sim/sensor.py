"""MFC sensor chain (docs/TOOLS.md section 4): strain from the housing motion, charge
amplifier and gain stage, conditioning filters, bias, noise, ADC range.

The MFC measures strain; the housing's strain at a mounting point is modelled as
``strain_per_m`` times its normal displacement (curvature times half the wall thickness
for bending waves: about 1/m for a 4 mm wall and a 0.3 m wavelength). The electrical
sensitivity follows the study's design formulas: q = l b d31 Y1 per unit strain, the
charge amplifier gives q / Cf, the second stage 1 + Rg1 / Rg2. The three first-order
corners (input R-C, charge-amp R-C and anti-alias R-C) run as their bilinear,
pre-warped discrete equivalent at the loop rate: as filters on the secondary part in the
loop, and as their exact response at each frequency of the primary part.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import signal

from .kept import KeptGrids

MATCH_HZ = 2500.0  # the bilinear transform's pre-warp: the middle of the control band


@dataclass(frozen=True)
class SensorChain:
    length_m: float = 14e-3
    width_m: float = 7e-3
    d31_c_per_n: float = 170e-12
    youngs_pa: float = 30.3e9
    capacitance_f: float = 11e-9
    series_r_ohm: float = 1e3  # Rp
    feedback_c_f: float = 500e-12  # Cf
    feedback_r_ohm: float = 20e6  # Rf
    gain_r1_ohm: float = 10e3  # Rg1
    gain_r2_ohm: float = 30e3  # Rg2
    antialias_r_ohm: float = 3e3  # R2
    antialias_c_f: float = 4.7e-9  # C1
    strain_per_m: float = 1.0
    bias_v: float = 1.65
    noise_v_rms: float = 0.3e-3
    adc_vref_v: float = 2.5

    @property
    def charge_per_strain_c(self) -> float:
        return self.length_m * self.width_m * self.d31_c_per_n * self.youngs_pa

    @property
    def volts_per_strain(self) -> float:
        return self.charge_per_strain_c / self.feedback_c_f * (1.0 + self.gain_r1_ohm / self.gain_r2_ohm)

    @property
    def volts_per_m(self) -> float:
        return self.volts_per_strain * self.strain_per_m

    @property
    def corners_hz(self) -> dict[str, float]:
        return {
            "input_lowpass": 1.0 / (2 * np.pi * self.series_r_ohm * self.capacitance_f),
            "charge_amp_highpass": 1.0 / (2 * np.pi * self.feedback_r_ohm * self.feedback_c_f),
            "antialias_lowpass": 1.0 / (2 * np.pi * self.antialias_r_ohm * self.antialias_c_f),
        }

    def sos(self, fs_hz: float, match_hz: float = MATCH_HZ) -> np.ndarray:
        """Conditioning as second-order sections at fs (unity gain in the pass band); the
        design is kept per chain and rate (every run and table asks for it), the caller
        gets its own copy.

        Bilinear transform pre-warped at match_hz, the middle of the control band: the
        in-band response follows the analog chain (corners above Nyquist included). At a
        rate where match_hz is not well below Nyquist (5 kHz: it is Nyquist, where the
        warping diverges) the match moves to 0.4 fs."""
        return _conditioning_sos(self, float(fs_hz), float(match_hz)).copy()

    def response(self, freqs_hz: np.ndarray, fs_hz: float) -> np.ndarray:
        """Discrete response of the conditioning filters (without the strain gain). The
        answers for the last large grids are kept (read-only): every run on one set-up
        asks for the same ones."""
        freqs = np.asarray(freqs_hz, dtype=float)
        key = (self, float(fs_hz), freqs.shape, freqs.tobytes())
        sos = _conditioning_sos(self, float(fs_hz), MATCH_HZ)  # shared, read-only: sosfreqz only reads it
        return _kept_responses.get(key, freqs.size, lambda: _conditioning_response(sos, freqs, fs_hz))


def conditioning_filter(chain: SensorChain, fs_hz: float, n_outputs: int) -> Callable[[np.ndarray], np.ndarray]:
    """The chain as a synthesis' output filter: volts per metre at each frequency for every
    output, (F, n_outputs), from the conditioning filters' exact discrete response."""

    def volts_per_m(freqs_hz: np.ndarray) -> np.ndarray:
        gain = chain.volts_per_m * chain.response(freqs_hz, fs_hz)
        return np.repeat(gain[:, None], n_outputs, axis=1)

    return volts_per_m


_kept_responses = KeptGrids(16)  # the noise's grid, the tables', and a run-up's mesh orders


def _conditioning_response(sos: np.ndarray, freqs_hz: np.ndarray, fs_hz: float) -> np.ndarray:
    _, h = signal.sosfreqz(sos, worN=freqs_hz, fs=fs_hz)
    return h


@functools.lru_cache(maxsize=16)
def _conditioning_sos(chain: SensorChain, fs_hz: float, match_hz: float) -> np.ndarray:
    corners = chain.corners_hz
    w_lp1 = 2 * np.pi * corners["input_lowpass"]
    w_lp2 = 2 * np.pi * corners["antialias_lowpass"]
    w_hp = 2 * np.pi * corners["charge_amp_highpass"]
    zeros = np.array([0.0])
    poles = np.array([-w_lp1, -w_lp2, -w_hp])
    gain = w_lp1 * w_lp2
    match_hz = min(match_hz, 0.4 * fs_hz)
    fs_warped = np.pi * match_hz / np.tan(np.pi * match_hz / fs_hz)
    z, p, k = signal.bilinear_zpk(zeros, poles, gain, fs_warped)
    sos = signal.zpk2sos(z, p, k)
    sos.flags.writeable = False  # shared: sos() hands out copies
    return sos
