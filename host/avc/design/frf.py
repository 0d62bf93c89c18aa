"""FRF and transmissibility estimation (docs/TOOLS.md section 1) from any recording.

H1 = G_xy / G_xx and H2 = G_yy / G_yx with coherence |G_xy|^2 / (G_xx G_yy), Welch
averaged (scipy.signal.csd/welch); one segment would make the coherence identically 1,
so at least two are required. Transmissibility of output i to a reference sensor p:
T_ip = G_pi / G_pp (no force measured). Stepped-sine tables (`avc identify`) convert to
the same file layout.

Output npz: the simulator export's layout (sim/avc_sim/export.py): freqs_hz, fs_hz,
point_names, point_housing, candidate_names, candidate_housing, secondary (F, P, C), plus
H (the same array, what `avc config set --secondary` reads), coherence, estimator,
segments and the timing convention. Placement and the controller read it like an export.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import signal

TIMING = (
    "secondary: input channel at sample k to output channels at sample k of the same recording; for an actuator "
    "command (amplifier volts around V_DC) and ADC sensor volts this is the controller's convention, one sample "
    "of loop latency included"
)


@dataclass
class Recording:
    fs_hz: float
    channels: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    source: str = ""
    bus_pipeline: bool = False  # recorded with the board's pipelined buses (2 samples more latency)

    def sensors(self) -> list[str]:
        """The sensor channels: volts as the controller sees them (ADC, bias removed)."""
        return [n for n in self.channels if self.units.get(n, "").startswith("V (ADC")]

    def get(self, name: str) -> np.ndarray:
        try:
            return self.channels[name]
        except KeyError:
            raise ValueError(f"{self.source}: no channel {name!r}; channels: {', '.join(self.channels)}") from None


def load_recording(path: str | Path) -> Recording:
    """Channels of a simulator run (timeseries.npz), a board log converted with
    `avc logs convert`, an `avc record` file or a calibration-campaign run."""
    from avc.inputs import open_npz

    path = Path(path)
    with open_npz(path, "a recording: a simulator timeseries.npz, an avc record file or a converted log") as z:
        keys = z.keys
        fs = z.scalar("fs_hz", 1.0, 1e7, "Hz")
        pipelined = bool(z.scalar("bus_pipeline", 0, 1)) if "bus_pipeline" in keys else False
        ch: dict[str, np.ndarray] = {}
        units: dict[str, str] = {}

        def columns(key: str, names: list[str]) -> np.ndarray:
            a = z.array(key, ndim=2)
            if a.shape[1] != len(names):
                raise z.fail(key, f"{a.shape[1]} columns for {len(names)} names")
            return a

        if "sensor_names" in keys and "sensor_volts" in keys:  # simulator run
            sensors = z.names("sensor_names")
            volts = columns("sensor_volts", sensors)
            for i, name in enumerate(sensors):
                ch[name] = volts[:, i].astype(float)
                units[name] = "V (ADC, bias removed)"
            if "actuator_names" in keys:
                actuators = z.names("actuator_names")
                drive = columns("actuator_volts", actuators)
                for i, name in enumerate(actuators):
                    ch[name] = drive[:, i].astype(float)
                    units[name] = "V (amplifier, around V_DC)"
            if "accel_volts" in keys:
                accel = columns("accel_volts", sensors)
                for i, name in enumerate(sensors):
                    ch[f"acc:{name}"] = accel[:, i].astype(float)
                    units[f"acc:{name}"] = "V (accelerometer)"
        elif "adc_volts" in keys and "metadata" in keys:  # board log
            try:
                meta = json.loads(z.text("metadata"))
            except json.JSONDecodeError as exc:
                raise z.fail("metadata", f"not JSON ({exc})") from None
            adc = z.array("adc_volts", ndim=2)
            dac = z.array("dac_volts", ndim=2)
            for c in range(adc.shape[1]):
                ch[f"adc{c}"] = adc[:, c].astype(float)
                units[f"adc{c}"] = "V at the ADC pin"
            header = meta.get("header") if isinstance(meta, dict) else None
            if header:
                board, ctrl = header["board"], header["controller"]
                for s, c in enumerate(board["sensor_channel"][: board["n_sensors"]]):
                    ch[f"sensor{s}"] = ch[f"adc{c}"] - board["bias_v"]
                    units[f"sensor{s}"] = "V (ADC, nominal bias removed)"
                for a in range(dac.shape[1]):
                    ch[f"actuator{a}"] = dac[:, a] * ctrl["amp_gain"] - ctrl["v_dc"]
                    units[f"actuator{a}"] = "V (amplifier, around V_DC)"
            for a in range(dac.shape[1]):
                ch[f"dac{a}"] = dac[:, a].astype(float)
                units[f"dac{a}"] = "V at the DAC output"
        elif "channel_names" in keys and "volts" in keys:  # avc record
            names = z.names("channel_names")
            volts = columns("volts", names)
            unit_names = z.names("units", len(names), unique=False) if "units" in keys else ["V"] * len(names)
            for i, name in enumerate(names):
                ch[name] = volts[:, i].astype(float)
                units[name] = unit_names[i]
        else:
            raise z.fail(None, f"not a recording this tool knows (keys: {', '.join(sorted(keys))})")
    return Recording(fs, ch, units, str(path), pipelined)


@dataclass
class FrfEstimate:
    freqs_hz: np.ndarray
    h: np.ndarray  # (F, O) complex
    coherence: np.ndarray  # (F, O)
    estimator: str
    segments: int
    nperseg: int


def estimate(
    x: np.ndarray, ys: np.ndarray, fs_hz: float, segments: int = 16, estimator: str = "h1", nperseg: int | None = None
) -> FrfEstimate:
    """x (n,), ys (n, O). segments: number of Welch segments (Hann, 50 % overlap); or give
    nperseg, the segment length, directly."""
    if estimator not in ("h1", "h2"):
        raise ValueError(f"estimator {estimator!r}: use h1 or h2")
    x = np.asarray(x, dtype=float)
    ys = np.asarray(ys, dtype=float).reshape(x.size, -1)
    if nperseg is None:
        nperseg = 2 * (x.size // (segments + 1))  # even: segments of half-overlap fit exactly
    segments = int((x.size - nperseg) // (nperseg - nperseg // 2)) + 1 if 0 < nperseg <= x.size else 0
    if segments < 2:
        raise ValueError("at least two segments are needed: with one the coherence is identically 1")
    if nperseg < 16:
        raise ValueError(f"{x.size} samples are too few for {segments} segments")
    noverlap = nperseg // 2
    kw = {"fs": fs_hz, "nperseg": nperseg, "noverlap": noverlap, "detrend": "constant"}
    f, gxx = signal.welch(x, **kw)
    h = np.empty((f.size, ys.shape[1]), dtype=complex)
    coh = np.empty((f.size, ys.shape[1]))
    for o in range(ys.shape[1]):
        _, gxy = signal.csd(x, ys[:, o], **kw)
        _, gyy = signal.welch(ys[:, o], **kw)
        with np.errstate(divide="ignore", invalid="ignore"):
            h[:, o] = gxy / gxx if estimator == "h1" else gyy / np.conj(gxy)
            coh[:, o] = np.abs(gxy) ** 2 / (gxx * gyy)
    return FrfEstimate(f, h, np.nan_to_num(coh), estimator, segments, nperseg)


def write_npz(
    path: str | Path,
    est: FrfEstimate,
    fs_hz: float,
    outputs: list[str],
    inputs: list[str],
    h: np.ndarray | None = None,
    coherence: np.ndarray | None = None,
    housing: dict[str, str] | None = None,
    extra: dict[str, Any] | None = None,
    bus_pipeline: bool = False,
) -> Path:
    """h: (F, P, C); by default the estimate's single input. bus_pipeline: the recording's
    buses were pipelined (its command-to-sensor paths hold two samples more)."""
    h = est.h[:, :, None] if h is None else h
    coh = est.coherence[:, :, None] if coherence is None else coherence
    housing = housing or {}
    np.savez_compressed(
        path,
        freqs_hz=est.freqs_hz,
        fs_hz=fs_hz,
        bus_pipeline=np.bool_(bus_pipeline),
        point_names=np.array(outputs),
        point_housing=np.array([housing.get(p, "transverse") for p in outputs]),
        candidate_names=np.array(inputs),
        candidate_housing=np.array([housing.get(c, "transverse") for c in inputs]),
        secondary=h,
        H=h,
        coherence=coh,
        estimator=est.estimator,
        segments=est.segments,
        timing=TIMING,
        **(extra or {}),
    )
    from avc.inputs import npz_path

    return npz_path(path)


def from_stepped_sine(path: str | Path) -> tuple[FrfEstimate, float, np.ndarray]:
    """An `avc identify` table as an estimate of its first actuator's column (coherence
    unknown: NaN), the sample rate, and the whole table (F, sensors, actuators)."""
    from avc.inputs import open_npz

    with open_npz(path, "an avc identify table") as z:
        freqs = z.array("freqs_hz", ndim=1).astype(float)
        h = z.array("H", ndim=3, complex_ok=True)
        fs = z.scalar("fs_hz", 1.0, 1e7, "Hz")
        if h.shape[0] != freqs.size:
            raise z.fail("H", f"{h.shape[0]} rows for {freqs.size} frequencies")
    est = FrfEstimate(freqs, h[:, :, 0], np.full(h.shape[:2], np.nan), "stepped-sine", 0, 0)
    return est, fs, h


def model_housing(names: list[str]) -> dict[str, str]:
    """Housing of names that are points of the demo model (for placement)."""
    from avc_sim.model import load_model

    model = load_model(None)
    return {n: model.housing(n) for n in names if n in model.point_names}


def plot(path: str | Path, est: FrfEstimate, outputs: list[str], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    band = est.freqs_hz > 0
    for o, name in enumerate(outputs):
        axes[0].semilogx(est.freqs_hz[band], 20 * np.log10(np.abs(est.h[band, o]) + 1e-30), label=name, lw=0.8)
        axes[1].semilogx(est.freqs_hz[band], np.degrees(np.angle(est.h[band, o])), lw=0.6)
        if np.isfinite(est.coherence).any():
            axes[2].semilogx(est.freqs_hz[band], est.coherence[band, o], lw=0.6)
    axes[0].set_ylabel("|H| (dB)")
    axes[1].set_ylabel("phase (deg)")
    axes[2].set_ylabel("coherence")
    axes[2].set_ylim(0, 1.05)
    axes[2].set_xlabel("frequency (Hz)")
    axes[0].set_title(title)
    axes[0].legend(fontsize=7, ncol=4)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
