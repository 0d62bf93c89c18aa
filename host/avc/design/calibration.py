"""MFC calibration against a reference accelerometer (docs/TOOLS.md section 5): fit

    Vacc(s) = Gs (s^3 + Lm s^2 + Mm s + Nm) / (s^2 + Pa s + Qa) Vmfc(s)

to the measured ratio H = Vacc / Vmfc of many runs at once, with s scaled by a reference
frequency (s = j w / w0) so the unknowns are of similar size:

1. linear least squares (Levy): H (s^2 + Pa s + Qa) = b3 s^3 + b2 s^2 + b1 s + b0, linear
   in (b3, b2, b1, b0, Pa, Qa), solved with numpy.linalg.lstsq on stacked real and
   imaginary rows, coherence-weighted;
2. Sanathanan-Koerner iterations: the same with rows divided by |s^2 + Pa s + Qa| of the
   previous solution, which turns Levy's equation error into the output error;
3. nonlinear refinement of the relative error (model - H) / |H| with
   scipy.optimize.least_squares (Levenberg-Marquardt).

Gs = b3, Lm = b2 / b3, Mm = b1 / b3, Nm = b0 / b3. `apply` turns MFC volts into
acceleration: the fitted ratio applied per FFT bin inside the fitted band (the model is
improper, so nothing outside the band is extrapolated), divided by the accelerometer's
sensitivity.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize

from .frf import estimate, load_recording

PARAMS = ("Gs", "Lm", "Mm", "Nm", "Pa", "Qa")
PHASES = ("measured", "minimum phase (separate runs)")


@dataclass
class Calibration:
    params: dict[str, float]  # in scaled s = j w / w0
    w0_rad_s: float
    band_hz: tuple[float, float]  # the band the fit used: its lowest and highest coherent frequency
    sensitivity_v_per_ms2: float
    fit_error: list[dict[str, Any]]
    requested_band_hz: tuple[float, float] | None = None  # the band asked for (None: the same)
    warnings: list[str] = field(default_factory=list)
    phase: str = "measured"  # "measured" (cross-spectra) or "minimum phase (separate runs)"

    def response(self, freqs_hz: np.ndarray) -> np.ndarray:
        return model_response(params_vector(self.params), np.asarray(freqs_hz, float), self.w0_rad_s)

    def si_params(self) -> dict[str, float]:
        """The same model in s = j w (rad/s)."""
        p, w0 = self.params, self.w0_rad_s
        return {
            "Gs": p["Gs"] / w0,
            "Lm": p["Lm"] * w0,
            "Mm": p["Mm"] * w0**2,
            "Nm": p["Nm"] * w0**3,
            "Pa": p["Pa"] * w0,
            "Qa": p["Qa"] * w0**2,
        }

    def save(self, path: str | Path) -> None:
        data = asdict(self)
        data["si_params"] = self.si_params()
        data["model"] = "Vacc = Gs (s^3 + Lm s^2 + Mm s + Nm) / (s^2 + Pa s + Qa) Vmfc, s = j w / w0_rad_s"
        Path(path).write_text(json.dumps(data, indent=2))

    @staticmethod
    def load(path: str | Path) -> Calibration:
        from avc.inputs import InputError, json_number, read_json

        d = read_json(path, "a calibration from avc calibrate mfc")
        where = str(path)
        if not isinstance(d, dict) or not isinstance(d.get("params"), dict):
            raise InputError(f"{where}: expected a calibration object with params (avc calibrate mfc output)")
        params = {k: json_number(d["params"], k, f"{where}: params") for k in PARAMS}
        if params["Gs"] == 0:
            raise InputError(f"{where}: params: Gs = 0 maps every MFC signal to zero acceleration")
        if params["Qa"] == 0:
            raise InputError(
                f"{where}: params: Qa = 0 puts a pole of s^2 + Pa s + Qa at 0 Hz: the calibration is degenerate"
            )
        band = d.get("band_hz")
        if not (isinstance(band, list) and len(band) == 2):
            raise InputError(f"{where}: 'band_hz' must be [lo, hi] in Hz")
        lo = json_number({"lo": band[0]}, "lo", f"{where}: band_hz", 0.0, 1e6)
        hi = json_number({"hi": band[1]}, "hi", f"{where}: band_hz", lo, 1e6)
        if not hi > lo:
            raise InputError(f"{where}: band_hz: [{lo:g}, {hi:g}] Hz is empty; the fit's band is [lo, hi] with lo < hi")
        fit_error = d.get("fit_error", [])
        if not isinstance(fit_error, list):
            raise InputError(f"{where}: fit_error: expected a list (one entry per fitted run), got {fit_error!r}")
        warnings = d.get("warnings", [])
        if not (isinstance(warnings, list) and all(isinstance(w, str) for w in warnings)):
            raise InputError(f"{where}: warnings: expected a list of texts, got {warnings!r}")
        requested = d.get("requested_band_hz")
        if requested is not None:
            if not (isinstance(requested, list) and len(requested) == 2):
                raise InputError(f"{where}: 'requested_band_hz' must be [lo, hi] in Hz")
            requested = (
                json_number({"lo": requested[0]}, "lo", f"{where}: requested_band_hz", 0.0, 1e6),
                json_number({"hi": requested[1]}, "hi", f"{where}: requested_band_hz", 0.0, 1e6),
            )
        phase = d.get("phase", "measured")
        if phase not in PHASES:
            raise InputError(f"{where}: phase: {phase!r} is not one of {', '.join(map(repr, PHASES))}")
        cal = Calibration(
            params,
            json_number(d, "w0_rad_s", where, 1e-3, 1e9),
            (lo, hi),
            json_number(d, "sensitivity_v_per_ms2", where, 1e-12, 1e6),
            fit_error,
            requested,
            warnings,
            phase,
        )
        with np.errstate(all="ignore"):
            gain = np.abs(cal.response(np.geomspace(max(lo, 1e-3), hi, 64))) / cal.sensitivity_v_per_ms2
        if not np.all(np.isfinite(gain)) or gain.max() > 1e9:
            raise InputError(
                f"{where}: params: the model reaches {gain.max():.3g} m/s^2 per MFC volt in its band (or overflows); "
                "no MFC calibration does"
            )
        return cal


def params_vector(p: dict[str, float]) -> np.ndarray:
    return np.array([p[k] for k in PARAMS], dtype=float)


def model_response(theta: np.ndarray, freqs_hz: np.ndarray, w0: float) -> np.ndarray:
    gs, lm, mm, nm, pa, qa = theta
    s = 2j * np.pi * freqs_hz / w0
    return gs * (s**3 + lm * s**2 + mm * s + nm) / (s**2 + pa * s + qa)


def fit(
    freqs_hz: np.ndarray,
    h: np.ndarray,
    weights: np.ndarray | None = None,
    w0: float = 2 * np.pi * 1000.0,
    sk_iterations: int = 10,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Fit the six parameters to H (any number of stacked measurements).
    Returns the parameters and the intermediate stages (levy, sk) for reports and tests."""
    f = np.asarray(freqs_hz, float)
    h = np.asarray(h, complex)
    w = np.ones(f.size) if weights is None else np.asarray(weights, float)
    s = 2j * np.pi * f / w0
    stages: dict[str, np.ndarray] = {}
    den_prev = np.ones(f.size)
    theta = np.zeros(6)
    for it in range(sk_iterations + 1):
        rw = w / np.abs(h) / den_prev  # relative error, SK-weighted
        a = np.stack([s**3, s**2, s, np.ones_like(s), -h * s, -h], axis=1) * rw[:, None]
        rhs = h * s**2 * rw
        sol, *_ = np.linalg.lstsq(np.vstack([a.real, a.imag]), np.concatenate([rhs.real, rhs.imag]), rcond=None)
        b3, b2, b1, b0, pa, qa = sol
        theta = np.array([b3, b2 / b3, b1 / b3, b0 / b3, pa, qa])
        den_prev = np.abs(s**2 + pa * s + qa)
        stages["levy" if it == 0 else "sk"] = theta.copy()

    def residual(t: np.ndarray) -> np.ndarray:
        r = (model_response(t, f, w0) - h) / np.abs(h) * w
        return np.concatenate([r.real, r.imag])

    refined = optimize.least_squares(residual, theta, method="lm", x_scale="jac")
    stages["refined"] = refined.x
    return refined.x, stages


def measured_ratio(path: str | Path, point: str, segments: int = 32) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H = Vacc / Vmfc at one point of a campaign run, with its coherence (H1, the MFC as input)."""
    rec = load_recording(path)
    est = estimate(rec.get(point), rec.get(f"acc:{point}")[:, None], rec.fs_hz, segments=segments)
    return est.freqs_hz, est.h[:, 0], est.coherence[:, 0]


def calibrate(
    runs: list[str | Path],
    points: list[str],
    band_hz: tuple[float, float] = (300.0, 5000.0),
    segments: int = 32,
    min_coherence: float = 0.9,
    w0: float = 2 * np.pi * 1000.0,
    sensitivity_v_per_ms2: float | None = None,
) -> Calibration:
    """One calibration from every run and point (the same MFC type and mounting)."""
    if sensitivity_v_per_ms2 is None:
        from avc.inputs import open_npz

        with open_npz(runs[0], "a calibration run") as z:
            if "accel_sensitivity_v_per_ms2" not in z:
                raise z.fail(
                    None,
                    "no accel_sensitivity_v_per_ms2: the reference accelerometer's sensitivity is not recorded; "
                    "give it with --accel-sensitivity",
                )
            sensitivity_v_per_ms2 = z.scalar("accel_sensitivity_v_per_ms2", 1e-9, 1e6, "V/(m/s^2)")
    fs_all, hs, ws, tags = [], [], [], []
    for path in runs:
        for point in points:
            f, h, coh = measured_ratio(path, point, segments)
            keep = (f >= band_hz[0]) & (f <= band_hz[1]) & (coh >= min_coherence)
            if keep.sum() < 12:
                raise ValueError(f"{path} {point}: only {keep.sum()} frequencies with coherence >= {min_coherence}")
            fs_all.append(f[keep])
            hs.append(h[keep])
            ws.append(np.sqrt(coh[keep] / (1 - np.minimum(coh[keep], 0.999))))
            tags.append((str(path), point))
    try:
        theta, _ = fit(np.concatenate(fs_all), np.concatenate(hs), np.concatenate(ws), w0)
    except (ValueError, np.linalg.LinAlgError) as exc:
        raise ValueError(f"the calibration fit failed on {', '.join(map(str, runs))}: {exc}") from None
    used = (float(min(f.min() for f in fs_all)), float(max(f.max() for f in fs_all)))
    warnings = fit_warnings(theta, band_hz, used, f"coherence below {min_coherence:g}")
    errors = []
    for (path, point), f, h in zip(tags, fs_all, hs, strict=True):
        ratio = model_response(theta, f, w0) / h
        errors.append(
            {
                "run": Path(path).name,
                "point": point,
                "rms_db": float(np.sqrt(np.mean((20 * np.log10(np.abs(ratio))) ** 2))),
                "rms_deg": float(np.sqrt(np.mean(np.degrees(np.angle(ratio)) ** 2))),
                "frequencies": int(f.size),
            }
        )
    return Calibration(
        dict(zip(PARAMS, map(float, theta), strict=True)),
        w0,
        used,
        sensitivity_v_per_ms2,
        errors,
        (float(band_hz[0]), float(band_hz[1])),
        warnings,
    )


def fit_warnings(
    theta: np.ndarray, requested: tuple[float, float], used: tuple[float, float], why_narrower: str
) -> list[str]:
    """What a user must know before trusting the fit: a band narrower than asked for (the
    coherence was too low at its ends), and poles of s^2 + Pa s + Qa in the right half
    plane. On the j w axis such a pole has the magnitude of its stable mirror image and a
    phase lead instead of a lag, so the fit takes it to match a phase lead of the MFC
    channel over the accelerometer's; run as a recursive filter it would grow without
    bound."""
    out = []
    lo, hi = requested
    # Analysis bins are a few hertz apart: narrower by more than 5 % of the band counts.
    if used[0] > lo + 0.05 * (hi - lo) or used[1] < hi - 0.05 * (hi - lo):
        out.append(
            f"fitted only {used[0]:.0f}-{used[1]:.0f} Hz of the requested {lo:.0f}-{hi:.0f} Hz "
            f"({why_narrower} elsewhere); the calibration is stored for and applied in "
            f"{used[0]:.0f}-{used[1]:.0f} Hz"
        )
    poles = np.roots([1.0, theta[4], theta[5]])
    if np.any(poles.real > 0):
        out.append(
            f"the fitted denominator s^2 + Pa s + Qa (Pa {theta[4]:.4g}, Qa {theta[5]:.4g}) has poles in the right "
            "half plane: as a filter in time the model is unstable (avc calibrate apply works per frequency in the "
            "fitted band and is not affected); a phase lag between the two channels' electronics or a band beyond "
            "the model's reach does this"
        )
    return out


def apply(
    cal: Calibration, mfc_volts: np.ndarray, fs_hz: float, band_hz: tuple[float, float] | None = None
) -> np.ndarray:
    """Acceleration (m/s^2) from MFC volts, (n,) or (n, channels), in band_hz (default: the
    fitted band; the caller decides whether a wider one may be extrapolated)."""
    lo, hi = cal.band_hz if band_hz is None else band_hz
    x = np.asarray(mfc_volts, float)
    spectrum = np.fft.rfft(x, axis=0)
    f = np.fft.rfftfreq(x.shape[0], 1 / fs_hz)
    g = np.zeros(f.size, complex)
    inside = (f >= lo) & (f <= hi)
    g[inside] = cal.response(f[inside])
    shape = (-1,) + (1,) * (x.ndim - 1)
    return np.fft.irfft(spectrum * g.reshape(shape), n=x.shape[0], axis=0) / cal.sensitivity_v_per_ms2


def plot(cal: Calibration, runs: list[str | Path], points: list[str], path: str | Path, segments: int = 32) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for run in runs:
        for point in points:
            f, h, coh = measured_ratio(run, point, segments)
            band = (f >= cal.band_hz[0]) & (f <= cal.band_hz[1])
            a.semilogx(f[band], 20 * np.log10(np.abs(h[band])), color="0.7", lw=0.5)
            b.semilogx(f[band], np.degrees(np.angle(h[band])), color="0.7", lw=0.5)
    f = np.logspace(np.log10(cal.band_hz[0]), np.log10(cal.band_hz[1]), 400)
    m = cal.response(f)
    a.semilogx(f, 20 * np.log10(np.abs(m)), "k", lw=1.5, label="fit")
    b.semilogx(f, np.degrees(np.angle(m)), "k", lw=1.5)
    a.set_ylabel("|Vacc / Vmfc| (dB)")
    b.set_ylabel("phase (deg)")
    b.set_xlabel("frequency (Hz)")
    a.set_title(f"MFC calibration: {len(runs)} runs x {len(points)} points (grey) and the fit")
    a.legend()
    for ax in (a, b):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
