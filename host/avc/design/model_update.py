"""Modal damping update (docs/TOOLS.md section 2): identify the damping ratios of the modes
the data can see by Levenberg-Marquardt (scipy.optimize.least_squares), zeta = exp(theta).

Data are either force-known FRFs (receptance, m/N: outputs x force inputs) or
output-only transmissibilities to a reference point, T_ip = G_pi / G_pp, as the study
measured on the running gearbox. For transmissibilities the model assumes uncorrelated
broadband forces at the excitation points (the bearings by default), for which
T_ip = sum_e H_ie conj(H_pe) / sum_e |H_pe|^2 exactly.

A mode is identifiable when a change of its damping visibly changes the data: the
relative sensitivity max |dH / dtheta_r| / |H| over its half-power neighbourhood is at
least `min_sensitivity` (0.5: a factor e in zeta moves the FRF by half its size). Modes
are fitted in groups whose neighbourhoods overlap, the others held at their current
values, in a few sweeps (a block Gauss-Seidel of small LM problems instead of one
problem with every mode in it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import optimize

from avc_sim.model import ModalModel


@dataclass
class Measurement:
    kind: str  # "receptance" | "transmissibility"
    freqs_hz: np.ndarray
    data: np.ndarray  # (F, O, I) receptance, or (F, O) transmissibility
    outputs: list[str]
    inputs: list[str]  # force points (receptance) or excitation points (transmissibility)
    reference: str | None = None


def _terms(model: ModalModel, freqs: np.ndarray, damping: np.ndarray, modes: np.ndarray) -> np.ndarray:
    """1 / (w_r^2 - w^2 + 2 j zeta_r w_r w) for the given modes, (F, len(modes))."""
    w = 2 * np.pi * freqs[:, None]
    wr = 2 * np.pi * model.freqs_hz[modes][None, :]
    return 1.0 / (wr**2 - w**2 + 2j * damping[modes][None, :] * wr * w)


class _Predictor:
    """Model data for a measurement. Receptances are sums over modes, so a fit of a few
    modes keeps the others' sum fixed and recomputes only its own terms."""

    def __init__(self, model: ModalModel, meas: Measurement) -> None:
        self.model = model
        self.meas = meas
        self.po = model.shapes[:, model.indices(meas.outputs)]  # (R, O)
        self.pi = model.shapes[:, model.indices(meas.inputs)]  # (R, I)
        self.pp = model.shapes[:, model.index(meas.reference)][:, None] if meas.reference else None  # (R, 1)
        # Modal residues per mode, flattened for one matrix product per evaluation.
        self.n_out, self.n_in = self.po.shape[1], self.pi.shape[1]
        self.residues = np.einsum("ro,ri->roi", self.po, self.pi).reshape(self.po.shape[0], -1)  # (R, O*I)
        self.ref_residues = None if self.pp is None else self.pp * self.pi  # (R, I)

    def parts(self, freqs: np.ndarray, damping: np.ndarray, modes: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Receptance to the outputs (F, O, I) and to the reference (F, I) of the given modes."""
        t = _terms(self.model, freqs, damping, modes)
        h = (t @ self.residues[modes]).reshape(freqs.size, self.n_out, self.n_in)
        href = None if self.ref_residues is None else t @ self.ref_residues[modes]
        return h, href

    def combine(self, h: np.ndarray, href: np.ndarray | None) -> np.ndarray:
        if self.meas.kind == "receptance":
            return h
        assert href is not None
        return np.einsum("foe,fe->fo", h, np.conj(href)) / np.sum(np.abs(href) ** 2, axis=1)[:, None]

    def predict(self, freqs: np.ndarray, damping: np.ndarray) -> np.ndarray:
        return self.combine(*self.parts(freqs, damping, np.arange(self.model.freqs_hz.size)))


def _window(model: ModalModel, r: int, damping: np.ndarray, span: float) -> tuple[float, float]:
    half = max(span * damping[r] * model.freqs_hz[r], 2.0)
    return model.freqs_hz[r] - half, model.freqs_hz[r] + half


def sensitivities(model: ModalModel, meas: Measurement, damping: np.ndarray, span: float = 5.0) -> np.ndarray:
    """max over its neighbourhood of |dH/dtheta_r| / |H_meas| for every mode (0 outside the data)."""
    pred = _Predictor(model, meas)
    out = np.zeros(model.freqs_hz.size)
    f = meas.freqs_hz
    step = 1e-3
    for r in range(model.freqs_hz.size):
        lo, hi = _window(model, r, damping, span)
        sel = (f >= lo) & (f <= hi)
        if sel.sum() < 3:
            continue
        h, href = pred.parts(f[sel], damping, np.arange(model.freqs_hz.size))
        bumped = damping.copy()
        bumped[r] *= np.exp(step)
        one = np.array([r])
        h0, r0 = pred.parts(f[sel], damping, one)
        h1, r1 = pred.parts(f[sel], bumped, one)
        moved = pred.combine(h + h1 - h0, None if href is None else href + r1 - r0)  # type: ignore[operator]
        d = (moved - pred.combine(h, href)) / step
        out[r] = float(np.max(np.abs(d) / (np.abs(meas.data[sel]) + 1e-30)))
    return out


def update_damping(
    model: ModalModel,
    meas: Measurement,
    min_sensitivity: float = 0.5,
    sweeps: int = 2,
    span: float = 5.0,
    progress: bool = False,
) -> dict[str, Any]:
    """Fit the identifiable modes' damping; returns the new damping and a per-mode report.
    progress: a tqdm bar over the mode groups (on stderr)."""
    from tqdm import tqdm

    damping = model.damping.astype(float).copy()
    sens = sensitivities(model, meas, damping, span)
    modes = np.flatnonzero(sens >= min_sensitivity)
    # Modes whose neighbourhoods overlap are fitted together.
    groups: list[list[int]] = []
    for r in sorted((int(m) for m in modes), key=lambda m: model.freqs_hz[m]):
        lo, _ = _window(model, r, damping, span)
        if groups and lo <= _window(model, groups[-1][-1], damping, span)[1]:
            groups[-1].append(int(r))
        else:
            groups.append([int(r)])
    pred = _Predictor(model, meas)
    f = meas.freqs_hz
    everything = np.arange(model.freqs_hz.size)
    cost_before = cost_after = 0.0
    bar = tqdm(total=sweeps * len(groups), desc="model update", unit="group", disable=not progress)
    for sweep in range(sweeps):
        for g in groups:
            bar.update(1)
            lo = min(_window(model, r, damping, span)[0] for r in g)
            hi = max(_window(model, r, damping, span)[1] for r in g)
            sel = (f >= lo) & (f <= hi)
            fs = f[sel]
            data = meas.data[sel]
            scale = np.abs(data) + 1e-30
            gi = np.array(g)
            others = np.setdiff1d(everything, gi)
            h_fixed, r_fixed = pred.parts(fs, damping, others)

            def residual(
                theta: np.ndarray,
                gi: np.ndarray = gi,
                fs: np.ndarray = fs,
                data: np.ndarray = data,
                scale: np.ndarray = scale,
                h_fixed: np.ndarray = h_fixed,
                r_fixed: np.ndarray | None = r_fixed,
            ) -> np.ndarray:
                trial = damping.copy()
                trial[gi] = np.exp(theta)
                h, href = pred.parts(fs, trial, gi)
                model_data = pred.combine(h_fixed + h, None if r_fixed is None else r_fixed + href)  # type: ignore[operator]
                r = ((model_data - data) / scale).ravel()
                return np.concatenate([r.real, r.imag])

            def jacobian(
                theta: np.ndarray, gi: np.ndarray = gi, fs: np.ndarray = fs, scale: np.ndarray = scale
            ) -> np.ndarray:
                # Receptance only: d/dtheta_r of 1/D_r is -(2 j zeta_r w_r w) / D_r^2.
                trial = damping.copy()
                trial[gi] = np.exp(theta)
                t = _terms(model, fs, trial, gi)
                w = 2 * np.pi * fs[:, None]
                dt = -(t**2) * 2j * trial[gi][None, :] * (2 * np.pi * model.freqs_hz[gi])[None, :] * w
                d = dt[:, :, None] * pred.residues[gi][None, :, :]  # (F, G, O*I)
                d = d / scale.reshape(fs.size, 1, -1)
                d = np.moveaxis(d, 1, -1).reshape(-1, gi.size)
                return np.vstack([d.real, d.imag])

            x0 = np.log(damping[gi])
            if sweep == 0:
                cost_before += float(np.sum(residual(x0) ** 2))
            jac = jacobian if meas.kind == "receptance" else "2-point"
            fit = optimize.least_squares(residual, x0, jac=jac, method="lm")
            damping[gi] = np.exp(fit.x)
            if sweep == sweeps - 1:
                cost_after += float(np.sum(fit.fun**2))
    report = [
        {
            "mode": int(r),
            "freq_hz": float(model.freqs_hz[r]),
            "initial": float(model.damping[r]),
            "updated": float(damping[r]),
            "sensitivity": float(sens[r]),
        }
        for r in modes
    ]
    bar.close()
    return {
        "damping": damping,
        "identified": report,
        "groups": len(groups),
        "cost_before": cost_before,
        "cost_after": cost_after,
    }


def measure(
    model: ModalModel,
    freqs_hz: np.ndarray,
    outputs: list[str],
    inputs: list[str],
    reference: str | None = None,
    noise: float = 0.0,
    seed: int = 1,
) -> Measurement:
    """A simulated test on a model: an impact test (receptance) or, with a reference, the
    transmissibilities of an operating test with uncorrelated forces at the inputs."""
    meas = Measurement(
        "transmissibility" if reference else "receptance",
        np.asarray(freqs_hz, float),
        np.empty(0),
        outputs,
        inputs,
        reference,
    )
    data = _Predictor(model, meas).predict(meas.freqs_hz, model.damping.astype(float))
    if noise > 0:
        rng = np.random.default_rng(seed)
        data = data * (
            1 + noise * (rng.standard_normal(data.shape) + 1j * rng.standard_normal(data.shape)) / np.sqrt(2)
        )
    meas.data = data
    return meas


def save_measurement(path: str, meas: Measurement) -> None:
    np.savez_compressed(
        path,
        kind=meas.kind,
        freqs_hz=meas.freqs_hz,
        H=meas.data,
        point_names=np.array(meas.outputs),
        candidate_names=np.array(meas.inputs),
        reference=meas.reference or "",
    )


def load_measurement(path: str, excitation: list[str] | None = None) -> Measurement:
    """A receptance file (`avc model measure`), a transmissibility FRF from `avc frf
    --reference`, or a hammer test's universal file (type 58 FRFs of displacement,
    velocity or acceleration over force, turned into receptances)."""
    from avc.inputs import open_npz

    if Path(path).suffix.lower() in (".uff", ".unv"):
        from avc.export import ExportError, read_frf_uff, to_receptance

        uff = read_frf_uff(path)
        over_force = uff.reference_type == 13 or uff.unit.endswith("/N")
        if uff.response_type not in (8, 11, 12) or not over_force:
            raise ExportError(
                f"{path}: FRFs of data type {uff.response_type} over {uff.reference_type} ({uff.unit or 'no unit'}); "
                "a model update needs displacement, velocity or acceleration over force (UFF types 8, 11, 12 over 13)"
            )
        h = to_receptance(uff)
        if not np.any(h):
            raise ExportError(f"{path}: every FRF is zero: no response to fit")
        return Measurement("receptance", uff.freqs_hz, h, uff.responses, uff.references)

    with open_npz(path, "a measurement: avc model measure output or avc frf --reference output") as z:
        freqs = z.array("freqs_hz", ndim=1).astype(float)
        if freqs.size < 2 or np.any(np.diff(freqs) <= 0) or freqs[0] < 0:
            raise z.fail("freqs_hz", "expected at least two strictly increasing frequencies")
        outputs = z.names("point_names")
        kind = z.text("kind") if "kind" in z else None
        if kind not in (None, "receptance", "transmissibility"):
            raise z.fail("kind", f"{kind!r}: expected 'receptance' or 'transmissibility'")
        reference = z.text("reference") if "reference" in z and z.text("reference") else None
        if kind == "transmissibility" and not reference:
            raise z.fail("reference", "a transmissibility needs its reference point")
        if reference:
            key = "transmissibility" if "transmissibility" in z else "H"
            data = z.array(key, complex_ok=True)
            if data.size != freqs.size * len(outputs):
                raise z.fail(key, f"{data.shape} does not hold {freqs.size} frequencies x {len(outputs)} outputs")
            data = data.reshape(freqs.size, len(outputs))
            if not np.any(data):
                raise z.fail(key, "every value is zero: no response to fit")
            inputs = excitation or []
            return Measurement("transmissibility", freqs, data, outputs, inputs, reference)
        inputs = z.names("candidate_names")
        h = z.array("H", ndim=3, complex_ok=True)
        if h.shape != (freqs.size, len(outputs), len(inputs)):
            raise z.fail("H", f"shape {h.shape} does not match ({freqs.size}, {len(outputs)}, {len(inputs)})")
        if not np.iscomplexobj(h) or not np.any(h.imag):
            raise z.fail("H", "receptances are complex (magnitude and phase); this holds real numbers only")
        if not np.any(h):
            raise z.fail("H", "every value is zero: no response to fit")
        return Measurement("receptance", freqs, h, outputs, inputs)
