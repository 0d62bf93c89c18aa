"""The transmissibility a projected-error run needs, measured the way a bench measures it
before it switches projected error on: from an open-loop recording of the same running
condition, T_vp = the virtual sensor's disturbance over the measured sensor's.

Fixed harmonics: the ratio of the two sensors' phasors at each harmonic over the settled
recording (exact for a steady tone). Orders: H1 = G_pv / G_pp (docs/TOOLS.md section 1,
avc.design.frf, Welch over the whole recording) read at the bins the orders pass. The
recording ends at the first fault of either sensor. The table runs from 100 Hz to
0.45 fs, as the simulator's path table does, held flat beyond the measured points
(table()).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from avc_sim.runner import Scenario, SimResult

from .design.frf import estimate
from .levels import tone_phasors
from .order_tracks import order_frequencies


class MeasurementError(ValueError):
    """The recording cannot give the transmissibility; section and key: the scenario's
    setting at fault."""

    def __init__(self, key: str, reason: str, section: str = "controller") -> None:
        super().__init__(f"[{section}] {key}: {reason}")
        self.section = section
        self.key = key
        self.reason = reason


MAX_POINTS = 1000  # within the core's table (AVC_MAX_TABLE_POINTS 1024)
MIN_SAMPLES = 64  # the shortest healthy stretch measured (3.2 ms at 20 kHz)
PHASOR_STANDARD_ERRORS = 20  # a phasor this far clear of zero gives T within about 5 %
STEADY_CHANGE = 0.1  # the two halves' T apart by more than this share: a warning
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
    coherence: float | None  # orders: the median over the bins the orders pass (None for tones)
    span_s: tuple[float, float]  # the stretch of the recording measured
    sensors: tuple[str, str]  # measured, virtual
    warnings: tuple[str, ...] = ()

    def warning(self) -> str | None:
        return "; ".join(self.warnings) or None


def transmissibility(scenario: Scenario, recording: SimResult) -> Measured:
    """T_vp at the frequencies measured, for scenario's projected controller from
    recording, an open-loop run of it (table() makes the controller's table), over the
    recording's healthy stretch: from 0.1 s to the first fault of either sensor.
    Raises MeasurementError, with the [controller] or [run] key at fault, when the
    recording cannot give the ratio: a sensor without the disturbance, a fault before
    anything could be measured, too short a run for an order sweep's H1."""
    cfg = scenario.controller
    assert cfg is not None
    c = cfg.to_c()
    measured, virtual = int(c.projected_measured), int(c.projected_virtual)
    names = recording.sensor_names
    fs = recording.fs_hz
    x = recording.sensor_volts.astype(float)
    first = min(int(SETTLE_S * fs), x.shape[0] // 2)
    # A bench measures the table on healthy sensors: a fault ends the usable recording.
    stop = x.shape[0]
    for k in (measured, virtual):
        fault = scenario.sensor_faults.get(names[k])
        if fault is not None:
            stop = min(stop, int(fault[1] * fs))
    if stop - first < MIN_SAMPLES:
        failing = [names[k] for k in (measured, virtual) if names[k] in scenario.sensor_faults]
        if not failing:
            raise MeasurementError(
                "duration_s",
                f"{x.shape[0] / fs:g} s is too short to measure the transmissibility from an open-loop run "
                f"of it: at least {(2 * MIN_SAMPLES) / fs:g} s",
                section="run",
            )
        raise MeasurementError(
            "projected_measured" if names[measured] in failing else "projected_virtual",
            f"{' and '.join(failing)} fail{'s' if len(failing) == 1 else ''} at "
            f"{stop / fs:g} s ([faults]): the open-loop run has no healthy stretch after its first "
            f"{first / fs:g} s to measure the transmissibility from",
        )
    stretch = _Stretch(x[first:stop], fs, first, measured, virtual, (names[measured], names[virtual]))
    if cfg.orders is None:
        return _at_fixed_harmonics(sorted({float(f) for f in cfg.fixed_hz or []}), stretch)
    return _over_order_sweeps(scenario, stretch)


@dataclass(frozen=True)
class _Stretch:
    """The healthy stretch of the recording and the two sensors' columns in it."""

    x: np.ndarray  # (samples, sensors) volts from sample `first` of the recording on
    fs: float
    first: int
    measured: int
    virtual: int
    sensors: tuple[str, str]  # their names

    def measured_as(
        self, freqs_hz: np.ndarray, t_vp: np.ndarray, coherence: float | None, warnings: list[str]
    ) -> Measured:
        span = (self.first / self.fs, (self.first + self.x.shape[0]) / self.fs)
        return Measured(freqs_hz, t_vp, coherence, span, self.sensors, tuple(warnings))


def _at_fixed_harmonics(freqs: list[float], stretch: _Stretch) -> Measured:
    """The two sensors' phasor ratio at each harmonic over the stretch. A phasor must
    stand 20 standard errors clear of zero for T to be within about 5 %, the standard
    error from the noise density beside the harmonic (another tone in the recording is
    not noise). The first and second half must give T within 10 %, else the structure
    changed during the recording (a warning)."""
    fs, measured, virtual = stretch.fs, stretch.measured, stretch.virtual
    measured_name, virtual_name = stretch.sensors
    x = stretch.x - stretch.x.mean(axis=0)  # a sensor stuck at a rail has no phasor, not a leak of its offset
    n = x.shape[0]
    psd_f, psd = signal.welch(x, fs, nperseg=min(n, 4096), axis=0)
    bin_hz = psd_f[1] - psd_f[0]
    ratios, warnings = [], []
    for f in freqs:
        d = tone_phasors(x, f, fs, 0, n)
        # The noise density beside the harmonic (the median of the bins 2 to 12 away, so
        # another tone or a drifting one's spread does not count as noise); for white
        # noise of one-sided density S the phasor's standard error is sqrt(2 S fs / N).
        offset = np.abs(psd_f - f) / bin_hz
        beside = (offset >= 2) & (offset <= 12)
        density = np.median(psd[beside], axis=0) if np.any(beside) else psd.mean(axis=0)
        standard_error = np.sqrt(2.0 * density * fs / n)
        heard = np.abs(d) > PHASOR_STANDARD_ERRORS * standard_error
        if not heard[measured]:
            if not heard[virtual]:
                raise MeasurementError(
                    "harmonics_hz",
                    f"neither {measured_name} nor {virtual_name} carries a measurable disturbance at {f:g} Hz "
                    "in the open-loop run (a frequency the excitation has, above the sensors' noise and the "
                    "ADC's step?)",
                )
            raise MeasurementError(
                "projected_measured",
                f"{measured_name} carries no measurable disturbance at {f:g} Hz in the open-loop run (its "
                f"phasor is within {PHASOR_STANDARD_ERRORS} standard errors of zero): the transmissibility to "
                "the virtual sensor cannot be measured there",
            )
        ratio = complex(d[virtual] / d[measured])
        halves = [tone_phasors(x, f, fs, a, b) for a, b in ((0, n // 2), (n // 2, n))]
        change = abs(halves[1][virtual] / halves[1][measured] - halves[0][virtual] / halves[0][measured])
        if change > STEADY_CHANGE * abs(ratio):
            warnings.append(
                f"the transmissibility at {f:g} Hz changes by {change / abs(ratio):.0%} between the open-loop "
                "run's halves: the structure changes during the recording, and the table holds its average"
            )
        ratios.append(ratio)
    return stretch.measured_as(np.array(freqs), np.array(ratios), None, warnings)


def _over_order_sweeps(scenario: Scenario, stretch: _Stretch) -> Measured:
    """H1 over the recording (Welch: every segment averaged), read at the bins the
    orders pass; between orders that never pass a bin the core interpolates."""
    x, fs, first = stretch.x, stretch.fs, stretch.first
    lo_hz, hi_hz = 100.0, 0.45 * fs
    _, per_sample, _ = order_frequencies(scenario, first + x.shape[0])
    swept = per_sample[first:]
    swept = swept[(swept >= lo_hz) & (swept <= hi_hz)]
    if swept.size == 0:
        raise MeasurementError("orders", f"no order passes {lo_hz:g}-{hi_hz:g} Hz in the open-loop run")
    # Segments of 0.2 s where the run allows, shorter in a short one: at least two.
    nperseg = min(int(SEGMENT_S * fs), 2 * (x.shape[0] // 3))
    est = estimate(x[:, stretch.measured], x[:, [stretch.virtual]], fs, nperseg=nperseg)
    df = est.freqs_hz[1] - est.freqs_hz[0]
    passed = np.zeros(est.freqs_hz.size, dtype=bool)
    passed[np.clip(np.round(swept / df).astype(int), 0, passed.size - 1)] = True
    passed |= np.roll(passed, 1) | np.roll(passed, -1)  # the Hann window's main lobe
    keep = passed & (est.freqs_hz >= lo_hz) & (est.freqs_hz <= hi_hz)
    f_arr, t_arr = est.freqs_hz[keep], est.h[keep, 0]
    if f_arr.size == 0 or not np.all(np.isfinite(t_arr)):
        raise MeasurementError(
            "projected_measured",
            f"{stretch.sensors[0]} carries no disturbance on the bins the orders pass in the open-loop run: the "
            "transmissibility cannot be measured there",
        )
    coherence = float(np.median(est.coherence[keep, 0]))
    step = -(-f_arr.size // MAX_POINTS)  # at most MAX_POINTS: every step-th bin
    warnings = []
    if coherence < LOW_COHERENCE:
        warnings.append(
            f"the measured and virtual sensors' coherence on the bins the orders pass is {coherence:.3f} "
            f"(median, below {LOW_COHERENCE}): the transmissibility is doubtful there (orders that pass the same "
            "frequencies with different force patterns, or too little disturbance)"
        )
    return stretch.measured_as(f_arr[::step], t_arr[::step], coherence, warnings)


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
        "recording_s": [round(v, 4) for v in measured.span_s],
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


def note(measured: Measured) -> str:
    """The report's line on the table: where it came from, and any warning."""
    f, t = measured.freqs_hz, measured.t_vp
    what = (
        f"|T| {abs(t[0]):.3g} at {np.degrees(np.angle(t[0])):.0f} degrees at {f[0]:g} Hz"
        if f.size == 1
        else f"{f.size} points over {f[0]:g}-{f[-1]:g} Hz"
    )
    text = (
        f"transmissibility {measured.sensors[0]} -> {measured.sensors[1]} measured "
        f"from the open-loop run's {measured.span_s[0]:g}-{measured.span_s[1]:g} s: {what}"
    )
    return text + (f" (warning: {measured.warning()})" if measured.warning() else "")
