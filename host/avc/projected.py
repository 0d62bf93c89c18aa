"""The transmissibility a projected-error run needs, measured the way a bench measures it
before it switches projected error on: from an open-loop recording of the same running
condition, T_vp = the virtual sensor's disturbance over the measured sensor's.

Fixed harmonics: the ratio of the two sensors' phasors at each harmonic over the settled
recording (exact for a steady tone). Orders: H1 = G_pv / G_pp (docs/TOOLS.md section 1,
avc.design.frf) on the band the orders sweep, each frequency measured while an order
passes it. The table runs from 100 Hz to 0.45 fs, as the simulator's path table does,
held flat beyond the measured points (table()).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from avc_sim.runner import Scenario, SimResult

from .design.frf import estimate
from .levels import tone_phasors
from .order_tracks import order_frequencies


class MeasurementError(ValueError):
    """The recording cannot give the transmissibility; key: the [controller] key at fault."""

    def __init__(self, key: str, reason: str) -> None:
        super().__init__(f"{key}: {reason}")
        self.key = key
        self.reason = reason


MAX_POINTS = 1000  # within the core's table (AVC_MAX_TABLE_POINTS 1024)
SETTLE_S = 0.1  # the recording's start, left out: the structure's response builds up
SEGMENT_S = 0.2  # Welch segments for H1 (5 Hz resolution)
LOW_COHERENCE = 0.5  # the band's median below it: a report warns that the table is doubtful


def wanted(scenario: Scenario) -> bool:
    """Whether the scenario's controller is projected error (it needs the table)."""
    return scenario.controller is not None and str(scenario.controller.algorithm) == "projected"


@dataclass(frozen=True)
class Measured:
    freqs_hz: np.ndarray
    t_vp: np.ndarray
    coherence: float | None  # orders: the median over the swept band (None for tones)

    def warning(self) -> str | None:
        if self.coherence is None or self.coherence >= LOW_COHERENCE:
            return None
        return (
            f"the measured and virtual sensors' coherence over the band the orders sweep is {self.coherence:.3f} "
            f"(median, below {LOW_COHERENCE}): the transmissibility is doubtful there (orders that pass the same "
            "frequencies with different force patterns, or too little disturbance)"
        )


def transmissibility(scenario: Scenario, recording: SimResult) -> Measured:
    """T_vp at the frequencies measured, for scenario's projected controller from
    recording, an open-loop run of it (table() makes the controller's table).
    Raises MeasurementError (key projected_measured) when the measured sensor carries no
    disturbance at a harmonic, so the ratio has no meaning there."""
    cfg = scenario.controller
    assert cfg is not None
    c = cfg.to_c()
    measured, virtual = int(c.projected_measured), int(c.projected_virtual)
    fs = recording.fs_hz
    x = recording.sensor_volts.astype(float)
    first = min(int(SETTLE_S * fs), x.shape[0] // 2)
    lo_hz, hi_hz = 100.0, 0.45 * fs
    # Below one ADC step, or a thousandth of the virtual sensor's, the measured sensor
    # carries nothing the ratio could be taken from (a failed or misplaced sensor).
    lsb_v = scenario.chain.adc_vref_v / 4096.0
    if cfg.orders is None:
        freqs, ratios = [], []
        for f in sorted({float(f) for f in cfg.fixed_hz or []}):
            if not lo_hz <= f <= hi_hz:
                continue  # the core leaves a harmonic outside the table off
            d = tone_phasors(x, f, fs, first, x.shape[0])
            if not abs(d[measured]) > max(lsb_v, 1e-3 * abs(d[virtual])):
                raise MeasurementError(
                    "projected_measured",
                    f"{recording.sensor_names[measured]} carries no disturbance at {f:g} Hz in the open-loop "
                    "run: the transmissibility to the virtual sensor cannot be measured there",
                )
            freqs.append(f)
            ratios.append(complex(d[virtual] / d[measured]))
        if not freqs:
            raise MeasurementError("harmonics_hz", f"no harmonic lies within {lo_hz:g}-{hi_hz:g} Hz")
        return Measured(np.array(freqs), np.array(ratios), None)
    else:
        _, per_sample, _ = order_frequencies(scenario, x.shape[0])
        swept = per_sample[first:]
        swept = swept[(swept >= lo_hz) & (swept <= hi_hz)]
        if swept.size == 0:
            raise MeasurementError("orders", f"no order passes {lo_hz:g}-{hi_hz:g} Hz during the run")
        est = estimate(x[first:, measured], x[first:, [virtual]], fs, nperseg=int(SEGMENT_S * fs))
        keep = (est.freqs_hz >= swept.min()) & (est.freqs_hz <= swept.max())
        if np.count_nonzero(keep) < 2:  # a narrow sweep: the bins around it
            centre = int(np.argmin(np.abs(est.freqs_hz - swept.mean())))
            keep = np.zeros_like(keep)
            keep[max(centre - 1, 0) : centre + 2] = True
        f_arr, t_arr = est.freqs_hz[keep], est.h[keep, 0]
        coherence = float(np.median(est.coherence[keep, 0]))
        step = -(-f_arr.size // MAX_POINTS)
        f_arr, t_arr = f_arr[::step], t_arr[::step]
        if not np.all(np.isfinite(t_arr)):
            raise MeasurementError(
                "projected_measured",
                f"{recording.sensor_names[measured]} carries no disturbance on part of the band the orders "
                "sweep in the open-loop run: the transmissibility cannot be measured there",
            )
    return Measured(f_arr, t_arr, coherence)


def table(measured: Measured, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """The measured points held flat to the table's ends (100 Hz, 0.45 fs), so that every
    harmonic in range finds a value."""
    lo_hz, hi_hz = 100.0, 0.45 * fs_hz
    f_arr, t_arr = measured.freqs_hz, measured.t_vp
    if f_arr[0] > lo_hz:
        f_arr, t_arr = np.concatenate([[lo_hz], f_arr]), np.concatenate([[t_arr[0]], t_arr])
    if f_arr[-1] < hi_hz:
        f_arr, t_arr = np.concatenate([f_arr, [hi_hz]]), np.concatenate([t_arr, [t_arr[-1]]])
    return f_arr, t_arr


def describe(measured: Measured) -> dict[str, object]:
    """What a report says about the measured points (at most 16 of them listed)."""
    f, t = measured.freqs_hz, measured.t_vp
    return {
        "source": "measured from an open-loop run of the same scenario (virtual over measured sensor)",
        "points": int(f.size),
        "measured_hz": [float(f[0]), float(f[-1])],
        "coherence_median": measured.coherence,
        "warning": measured.warning(),
        "first_points": [
            {
                "hz": round(float(a), 3),
                "magnitude": round(float(abs(b)), 5),
                "phase_deg": round(float(np.degrees(np.angle(b))), 2),
            }
            for a, b in zip(f[:16], t[:16], strict=True)
        ],
    }
