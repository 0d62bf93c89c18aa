"""MFC calibration from runs recorded separately (docs/TOOLS.md section 5, "Separate
runs"): the MFC on one acquisition system and the reference accelerometer on another,
each at its own sample rate (the study: 20 kHz and 25.6 kHz), at the same operating
points (gear, torque, the same run-up).

Without a common time base there is no cross-spectrum, no coherence and no common phase.
What the two runs share is the gear mesh: each file's mesh orders are tracked along its
own speed channel (demodulated along the running integral of k z rpm / 60, Hann blocks),
and the ratio of the order amplitudes at equal speed gives |Vacc / Vmfc| at the order's
frequency. Blocks count where the order stands 10 dB above the file's level beside it.
The magnitudes are fitted with the model of `calibration` constrained to minimum phase
and stable poles,

    G(s) = Gs (s + a)(s^2 + b s + c) / (s^2 + p s + q),   a, b, c, p, q > 0,

whose phase then follows from its magnitude (Bode's gain-phase relation); the stored
calibration says `"phase": "minimum phase (separate runs)"`. Levels converted with it are
right; a waveform's phase is not checked, and an MFC chain whose ratio to the
accelerometer is not minimum phase (a delay between the two electronics) is reported by
its magnitude only.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import optimize

from avc_sim.model import ModalModel

from .calibration import PARAMS, Calibration, fit_warnings, model_response
from .frf import load_recording

ORDERS = (1, 2, 3)  # mesh harmonics of the engaged pair
BLOCK_S = 0.1
MIN_SNR_DB = 10.0


@dataclass(frozen=True)
class Run:
    path: Path
    fs_hz: float
    gear: int
    torque_nm: float
    rpm: np.ndarray  # (n,)
    channels: dict[str, np.ndarray]


def read_run(path: str | Path) -> Run:
    from avc.inputs import open_npz

    rec = load_recording(path)
    with open_npz(path, "a calibration run") as z:
        for key in ("gear", "torque_nm"):
            if key not in z:
                raise z.fail(key, "missing: separate runs are matched by their operating point (gear and torque_nm)")
        gear = int(z.scalar("gear", 1, 10))
        torque = z.scalar("torque_nm", 0.0, 1e5, "N m")
        if "rpm" in rec.channels:
            rpm = rec.channels["rpm"]
        elif "rpm" in z:
            rpm = z.array("rpm", ndim=1).astype(float)
        else:
            raise z.fail("rpm", "missing: separate runs need their own speed (an rpm channel or key)")
    n = next(iter(rec.channels.values())).shape[0]
    if rpm.shape[0] != n:
        raise ValueError(f"{path}: rpm has {rpm.shape[0]} samples, the channels {n}")
    return Run(Path(path), rec.fs_hz, gear, torque, rpm, rec.channels)


def order_amplitudes(
    x: np.ndarray, rpm: np.ndarray, fs_hz: float, per_rev: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per block: rpm, |amplitude| of the order (per_rev tones per revolution), and the
    level beside it (the same demodulation 7 % off the order), (blocks,) each."""
    n = int(BLOCK_S * fs_hz)
    blocks = x.size // n
    window = np.hanning(n)
    out_rpm, amp, beside = np.empty(blocks), np.empty(blocks), np.empty(blocks)
    for offset, target in ((1.0, amp), (1.07, beside)):
        phase = 2 * np.pi * np.cumsum(per_rev * offset * rpm / 60.0) / fs_hz
        z = x[: blocks * n] * np.exp(-1j * phase[: blocks * n])
        target[:] = 2 * np.abs((z.reshape(blocks, n) * window).sum(axis=1)) / window.sum()
    out_rpm[:] = rpm[: blocks * n].reshape(blocks, n).mean(axis=1)
    return out_rpm, amp, beside


def ratio_points(
    mfc: Run, acc: Run, point: str, teeth: int, band_hz: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """|Vacc / Vmfc| at the mesh orders' frequencies where both runs have the order clear."""
    acc_name = f"acc:{point}" if f"acc:{point}" in acc.channels else point
    if point not in mfc.channels:
        raise ValueError(f"{mfc.path}: no MFC channel {point!r}; channels: {', '.join(mfc.channels)}")
    if acc_name not in acc.channels:
        raise ValueError(f"{acc.path}: no accelerometer channel acc:{point} or {point}")
    freqs, ratios = [], []
    for k in ORDERS:
        r_m, a_m, n_m = order_amplitudes(mfc.channels[point], mfc.rpm, mfc.fs_hz, k * teeth)
        r_a, a_a, n_a = order_amplitudes(acc.channels[acc_name], acc.rpm, acc.fs_hz, k * teeth)
        order = np.argsort(r_a)
        a_at = np.interp(r_m, r_a[order], a_a[order], left=np.nan, right=np.nan)
        n_at = np.interp(r_m, r_a[order], n_a[order], left=np.nan, right=np.nan)
        f = k * teeth * r_m / 60.0
        clear = (
            (a_m > n_m * 10 ** (MIN_SNR_DB / 20))
            & (a_at > n_at * 10 ** (MIN_SNR_DB / 20))
            & (f >= band_hz[0])
            & (f <= band_hz[1])
        )
        freqs.append(f[clear])
        ratios.append(a_at[clear] / a_m[clear])
    return np.concatenate(freqs), np.concatenate(ratios)


def fit_minimum_phase(freqs_hz: np.ndarray, magnitude: np.ndarray, w0: float) -> np.ndarray:
    """(Gs, Lm, Mm, Nm, Pa, Qa) of the minimum-phase model whose |G| fits the magnitudes:
    G = Gs (s + a)(s^2 + 2 zb wb s + wb^2) / (s^2 + 2 zp wp s + wp^2), fitted on log |G|
    with a, wb, wp in 1e-3 .. 1e3 (scaled frequency) and damping ratios 0.01 .. 100, which
    keeps a magnitude-only fit from parking a pole on the axis outside the band."""
    s = 2j * np.pi * freqs_hz / w0

    def coefficients(t: np.ndarray) -> tuple[float, float, float, float, float, float]:
        gs, a, zb, wb, zp, wp = np.exp(t)
        return gs, a, 2 * zb * wb, wb**2, 2 * zp * wp, wp**2

    def residual(t: np.ndarray) -> np.ndarray:
        gs, a, b, c, p, q = coefficients(t)
        return np.log(np.abs(gs * (s + a) * (s**2 + b * s + c) / (s**2 + p * s + q))) - np.log(magnitude)

    lo = np.log([1e-12, 1e-3, 0.01, 1e-3, 0.01, 1e-3])
    hi = np.log([1e12, 1e3, 100.0, 1e3, 100.0, 1e3])
    best = None
    # A few starts over where the zeros and poles sit (scaled frequency 0.3 .. 10).
    for start in (0.3, 1.0, 3.0, 10.0):
        t0 = np.log([1.0, start, 0.5, start, 0.5, start])
        t0[0] = float(np.median(-residual(t0)))
        t0 = np.clip(t0, lo + 1e-9, hi - 1e-9)
        result = optimize.least_squares(residual, t0, bounds=(lo, hi))
        if best is None or result.cost < best.cost:
            best = result
    assert best is not None
    gs, a, b, c, p, q = coefficients(best.x)
    return np.array([gs, a + b, a * b + c, a * c, p, q])


def calibrate_separate(
    mfc_paths: list[str | Path],
    acc_paths: list[str | Path],
    points: list[str],
    model: ModalModel,
    band_hz: tuple[float, float] = (300.0, 5000.0),
    w0: float = 2 * np.pi * 1000.0,
    sensitivity_v_per_ms2: float | None = None,
) -> Calibration:
    mfc_runs = [read_run(p) for p in mfc_paths]
    acc_runs = [read_run(p) for p in acc_paths]
    pairs = []
    for m in mfc_runs:
        match = [
            a for a in acc_runs if a.gear == m.gear and abs(a.torque_nm - m.torque_nm) <= 0.01 * max(m.torque_nm, 1)
        ]
        if not match:
            raise ValueError(
                f"{m.path}: no accelerometer run at gear {m.gear}, {m.torque_nm:g} N m "
                f"(there: {', '.join(f'{a.path.name} gear {a.gear} {a.torque_nm:g} N m' for a in acc_runs)})"
            )
        pairs.append((m, match[0]))
    if sensitivity_v_per_ms2 is None:
        from avc.inputs import open_npz

        with open_npz(acc_runs[0].path, "an accelerometer run") as z:
            if "accel_sensitivity_v_per_ms2" not in z:
                raise z.fail(None, "no accel_sensitivity_v_per_ms2: give it with --accel-sensitivity")
            sensitivity_v_per_ms2 = z.scalar("accel_sensitivity_v_per_ms2", 1e-9, 1e6, "V/(m/s^2)")
    freqs, mags, errors_in = [], [], []
    for m, a in pairs:
        if m.gear > len(model.gears.pinion_teeth):
            raise ValueError(
                f"{m.path}: gear {m.gear}, but the model {model.name!r} has {len(model.gears.pinion_teeth)} gears "
                "(give --plant with the gearbox the runs were made on)"
            )
        teeth = model.gears.pinion_teeth[m.gear - 1]
        for point in points:
            f, r = ratio_points(m, a, point, teeth, band_hz)
            if f.size < 12:
                raise ValueError(
                    f"{m.path} + {a.path} {point}: only {f.size} order blocks clear by {MIN_SNR_DB:g} dB in "
                    f"{band_hz[0]:g}-{band_hz[1]:g} Hz"
                )
            freqs.append(f)
            mags.append(r)
            errors_in.append((m.path.name, a.path.name, point))
    theta = fit_minimum_phase(np.concatenate(freqs), np.concatenate(mags), w0)
    errors = []
    for (mname, aname, point), f, r in zip(errors_in, freqs, mags, strict=True):
        ratio = np.abs(model_response(theta, f, w0)) / r
        errors.append(
            {
                "run": f"{mname} + {aname}",
                "point": point,
                "rms_db": float(np.sqrt(np.mean((20 * np.log10(ratio)) ** 2))),
                "rms_deg": None,
                "frequencies": int(f.size),
            }
        )
    used = (float(min(f.min() for f in freqs)), float(max(f.max() for f in freqs)))
    warnings = fit_warnings(theta, band_hz, used, f"mesh orders not {MIN_SNR_DB:g} dB clear")
    warnings.append(
        "separate runs: the magnitude is fitted, the phase is the minimum-phase one with that magnitude and the "
        "polarity is taken as positive (no common time base)"
    )
    return Calibration(
        dict(zip(PARAMS, map(float, theta), strict=True)),
        w0,
        used,
        float(sensitivity_v_per_ms2),
        errors,
        (float(band_hz[0]), float(band_hz[1])),
        warnings,
        "minimum phase (separate runs)",
    )


def plot(cal: Calibration, path: str | Path) -> None:
    """The fitted |G| over its band (the separate runs carry no phase to show)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.logspace(np.log10(cal.band_hz[0]), np.log10(cal.band_hz[1]), 400)
    fig, ax = plt.subplots(figsize=(8, 4.5))
    ax.semilogx(f, 20 * np.log10(np.abs(cal.response(f)) / cal.sensitivity_v_per_ms2), color="k", lw=1.2)
    ax.set_xlabel("frequency (Hz)")
    ax.set_ylabel("dB re 1 (m/s^2) per MFC volt")
    ax.set_title("MFC calibration from separate runs: fitted magnitude (phase: minimum phase, assumed)", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
