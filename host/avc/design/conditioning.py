"""MFC signal conditioning design (docs/TOOLS.md section 4).

From the MFC data, the strain range, the ADC range and bias and the wanted corners:

- charge per unit strain q = l b d31 Y1, voltage sensitivity Vsens = q / Cs;
- input R-C corner f_ch = 1 / (2 pi Rp Cs): Rp = 1 / (2 pi f_ch Cs);
- charge amplifier Cf = q dS / min(dV_pos, dV_neg), so the largest strain just fills the
  smaller swing; its high-pass corner f_cl = 1 / (2 pi Rf Cf): Rf from the wanted f_cl;
- gain stage G = 1 + Rg1 / Rg2 takes up the headroom a rounded-up Cf leaves;
- anti-alias R2 C1: f_aa = 1 / (2 pi R2 C1), R2 from the wanted f_aa and a chosen C1.

Rounding rules, so that a rounded part never makes the signal clip: Cf is rounded up
(less swing), the gain down (Rg1 rounded down for a fixed Rg2); resistors that only set
a corner (Rp, Rf, R2) are rounded to the nearest value, and the report gives the corner
they actually produce.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from . import eseries


@dataclass(frozen=True)
class ConditioningSpec:
    length_m: float = 14e-3  # MFC M0714P2 active length
    width_m: float = 7e-3
    d31_c_per_n: float = 170e-12
    youngs_pa: float = 30.3e9
    capacitance_f: float = 11e-9
    strain_range: float = 1e-6  # dS, 1 ppm
    adc_min_v: float = 0.0
    adc_max_v: float = 2.5  # AD7928 with REFIN 2.5 V
    bias_v: float = 1.65
    input_corner_hz: float = 14.5e3  # f_ch of Rp with Cs
    low_cutoff_hz: float = 100.0  # f_cl of the charge amplifier (50 Hz and its harmonic out)
    antialias_hz: float = 12.5e3  # the study's stated bandwidth
    antialias_c_f: float = 4.7e-9  # C1; R2 follows from the corner
    gain_r2_ohm: float = 10e3  # Rg2 of the gain stage; Rg1 follows from the gain
    series: str = "E12"

    def __post_init__(self) -> None:
        # Physical ranges: a zero or negative part value has no circuit.
        for name, (lo, hi, unit) in RANGES.items():
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"{name.replace('_', '-')} = {value!r}: expected {lo:g} .. {hi:g} {unit}")
        if not self.adc_min_v < self.bias_v < self.adc_max_v:
            raise ValueError(
                f"bias-v = {self.bias_v:g} V: must lie inside the ADC range {self.adc_min_v:g} .. {self.adc_max_v:g} V"
            )
        if self.series not in eseries.SERIES:
            raise ValueError(f"series = {self.series!r}: use one of {', '.join(eseries.SERIES)}")


RANGES: dict[str, tuple[float, float, str]] = {
    "length_m": (1e-4, 1.0, "m"),
    "width_m": (1e-4, 1.0, "m"),
    "d31_c_per_n": (1e-13, 1e-8, "C/N"),
    "youngs_pa": (1e6, 1e12, "Pa"),
    "capacitance_f": (1e-12, 1e-5, "F"),
    "strain_range": (1e-9, 1e-2, "strain"),
    "adc_min_v": (-10.0, 10.0, "V"),
    "adc_max_v": (-10.0, 10.0, "V"),
    "bias_v": (-10.0, 10.0, "V"),
    "input_corner_hz": (1.0, 1e7, "Hz"),
    "low_cutoff_hz": (0.01, 1e5, "Hz"),
    "antialias_hz": (1.0, 1e7, "Hz"),
    "antialias_c_f": (1e-12, 1e-3, "F"),
    "gain_r2_ohm": (1.0, 1e8, "Ohm"),
}


# The study's component table and the values its text states.
STUDY_PARTS = {"Rp": 1e3, "Rf": 20e6, "Cf": 500e-12, "R1": 270.0, "Rg1": 10e3, "Rg2": 30e3, "R2": 3e3, "C1": 4.7e-9}
STUDY_STATED = {
    "q_pc_per_ppm": 505.0,
    "dV_pos": 0.8,
    "Cf": 500e-12,
    "f_cl": 100.0,
    "f_ch": 14.5e3,
    "f_aa": 12.5e3,
    "gain": 4.0 / 3.0,
}


def _corners(rp: float, cs: float, rf: float, cf: float, r2: float, c1: float) -> dict[str, float]:
    return {
        "input_lowpass_hz": 1.0 / (2 * math.pi * rp * cs),
        "charge_amp_highpass_hz": 1.0 / (2 * math.pi * rf * cf),
        "antialias_lowpass_hz": 1.0 / (2 * math.pi * r2 * c1),
    }


def design(spec: ConditioningSpec = ConditioningSpec()) -> dict[str, Any]:
    s = spec
    if not s.adc_min_v < s.bias_v < s.adc_max_v:
        raise ValueError(f"bias {s.bias_v} V must lie inside the ADC range {s.adc_min_v}..{s.adc_max_v} V")
    q = s.length_m * s.width_m * s.d31_c_per_n * s.youngs_pa  # C per unit strain
    v_sens = q / s.capacitance_f  # V per unit strain, open circuit
    dv_pos, dv_neg = s.adc_max_v - s.bias_v, s.bias_v - s.adc_min_v
    dv = min(dv_pos, dv_neg)
    exact = {
        "Rp": 1.0 / (2 * math.pi * s.input_corner_hz * s.capacitance_f),
        "Cf": q * s.strain_range / dv,
    }
    exact["Rf"] = 1.0 / (2 * math.pi * s.low_cutoff_hz * exact["Cf"])
    exact["R2"] = 1.0 / (2 * math.pi * s.antialias_hz * s.antialias_c_f)
    parts = {
        "Rp": eseries.nearest(exact["Rp"], s.series),
        "Cf": eseries.at_least(exact["Cf"], s.series),
        "C1": eseries.nearest(s.antialias_c_f, s.series),
        "Rg2": eseries.nearest(s.gain_r2_ohm, s.series),
    }
    # Rf for the wanted f_cl with the Cf actually fitted.
    exact["Rf_for_chosen_Cf"] = 1.0 / (2 * math.pi * s.low_cutoff_hz * parts["Cf"])
    parts["Rf"] = eseries.nearest(exact["Rf_for_chosen_Cf"], s.series)
    parts["R2"] = eseries.nearest(1.0 / (2 * math.pi * s.antialias_hz * parts["C1"]), s.series)
    # Gain: what is left of the swing after the rounded-up Cf, never more.
    charge_amp_swing = q * s.strain_range / parts["Cf"]
    gain_wanted = dv / charge_amp_swing
    exact["gain"] = gain_wanted
    rg1_wanted = (gain_wanted - 1.0) * parts["Rg2"]
    if rg1_wanted < eseries.SERIES[s.series.upper()][0] * 10.0:  # under 10 ohm: a follower
        parts["Rg1"] = 0.0
    else:
        parts["Rg1"] = eseries.at_most(rg1_wanted, s.series)
    gain = 1.0 + parts["Rg1"] / parts["Rg2"]
    swing = charge_amp_swing * gain
    corners = _corners(parts["Rp"], s.capacitance_f, parts["Rf"], parts["Cf"], parts["R2"], parts["C1"])
    wanted = {
        "input_lowpass_hz": s.input_corner_hz,
        "charge_amp_highpass_hz": s.low_cutoff_hz,
        "antialias_lowpass_hz": s.antialias_hz,
    }
    moves = {
        k: {"wanted": wanted[k], "with_parts": v, "moved_percent": 100 * (v / wanted[k] - 1)}
        for k, v in corners.items()
    }
    return {
        "spec": asdict(s),
        "charge_per_ppm_pc": q * 1e-6 * 1e12,
        "voltage_sensitivity_mv_per_ppm": v_sens * 1e-6 * 1e3,
        "swing_pos_v": dv_pos,
        "swing_neg_v": dv_neg,
        "exact": exact,
        "parts": parts,
        "gain": gain,
        "corners": moves,
        "output_swing_v": swing,
        "output_volts_per_ppm": swing / (s.strain_range * 1e6),
        "swing_used_percent": 100 * swing / dv,
        "study_check": study_check(s),
    }


def study_check(spec: ConditioningSpec) -> list[dict[str, Any]]:
    """Where the study's table 4.2 and text disagree with its own formulas."""
    s = spec
    p = STUDY_PARTS
    q = s.length_m * s.width_m * s.d31_c_per_n * s.youngs_pa
    corners = _corners(p["Rp"], s.capacitance_f, p["Rf"], p["Cf"], p["R2"], p["C1"])
    dv_pos = s.adc_max_v - s.bias_v
    gain = 1 + p["Rg1"] / p["Rg2"]
    swing = q * s.strain_range / p["Cf"] * gain
    out: list[dict[str, Any]] = [
        {
            "item": "charge per ppm",
            "study": "505 pC/ppm, called a voltage sensitivity",
            "formulas": f"q = {q * 1e-6 * 1e12:.0f} pC/ppm; Vsens = q / Cs = {q / s.capacitance_f * 1e-3:.1f} mV/ppm",
            "agrees": abs(q * 1e-6 * 1e12 - STUDY_STATED["q_pc_per_ppm"]) < 1.0,
        },
        {
            "item": "positive swing",
            "study": "2.5 V - 1.65 V = 0.8 V",
            "formulas": f"{dv_pos:.2f} V",
            "agrees": abs(dv_pos - STUDY_STATED["dV_pos"]) < 1e-3,
        },
        {
            "item": "Cf",
            "study": "500 pF from eq. 4.7",
            "formulas": f"q dS / dV = {q * s.strain_range / STUDY_STATED['dV_pos'] * 1e12:.0f} pF with 0.8 V, "
            f"{q * s.strain_range / dv_pos * 1e12:.0f} pF with {dv_pos:.2f} V",
            "agrees": abs(q * s.strain_range / dv_pos - STUDY_STATED["Cf"]) / STUDY_STATED["Cf"] < 0.05,
        },
        {
            "item": "charge amplifier cut-off",
            "study": "100 Hz with Rf = 20 MOhm, Cf = 500 pF",
            "formulas": f"1 / (2 pi Rf Cf) = {corners['charge_amp_highpass_hz']:.1f} Hz",
            "agrees": abs(corners["charge_amp_highpass_hz"] - STUDY_STATED["f_cl"]) / STUDY_STATED["f_cl"] < 0.05,
        },
        {
            "item": "input corner",
            "study": "14.5 kHz with Rp = 1 kOhm",
            "formulas": f"1 / (2 pi Rp Cs) = {corners['input_lowpass_hz'] / 1e3:.2f} kHz",
            "agrees": abs(corners["input_lowpass_hz"] - STUDY_STATED["f_ch"]) / STUDY_STATED["f_ch"] < 0.05,
        },
        {
            "item": "anti-alias corner",
            "study": "12.5 kHz with R2 = 3 kOhm, C1 = 4.7 nF",
            "formulas": f"1 / (2 pi R2 C1) = {corners['antialias_lowpass_hz'] / 1e3:.2f} kHz",
            "agrees": abs(corners["antialias_lowpass_hz"] - STUDY_STATED["f_aa"]) / STUDY_STATED["f_aa"] < 0.05,
        },
        {
            "item": "output swing at dS",
            "study": "gain 4/3 keeps the output within 0-2.5 V",
            "formulas": f"q dS / Cf x (1 + Rg1/Rg2) = {swing:.2f} V against {dv_pos:.2f} V of positive swing",
            "agrees": swing <= dv_pos,
        },
        {
            "item": "R1",
            "study": "270 Ohm in table 4.2",
            "formulas": "no formula or role in the text: kept as given",
            "agrees": None,
        },
    ]
    return out


def chain_response(result: dict[str, Any], freqs_hz: np.ndarray) -> np.ndarray:
    """Output volts per ppm of strain of the designed chain (analog), complex."""
    p, s = result["parts"], result["spec"]
    jw = 2j * np.pi * np.asarray(freqs_hz, dtype=float)
    q = s["length_m"] * s["width_m"] * s["d31_c_per_n"] * s["youngs_pa"] * 1e-6
    w_ch = 1 / (p["Rp"] * s["capacitance_f"])
    w_cl = 1 / (p["Rf"] * p["Cf"])
    w_aa = 1 / (p["R2"] * p["C1"])
    return q / p["Cf"] * result["gain"] * (jw / (jw + w_cl)) / (1 + jw / w_ch) / (1 + jw / w_aa)


def format_report(r: dict[str, Any]) -> str:
    p = r["parts"]
    lines = [
        f"MFC: q = {r['charge_per_ppm_pc']:.0f} pC/ppm, Vsens = {r['voltage_sensitivity_mv_per_ppm']:.1f} mV/ppm; "
        f"swing +{r['swing_pos_v']:.2f} / -{r['swing_neg_v']:.2f} V around the bias",
        f"parts ({r['spec']['series']}): Rp {p['Rp']:.4g} Ohm, Cf {p['Cf'] * 1e12:.4g} pF, "
        f"Rf {p['Rf'] / 1e6:.4g} MOhm, "
        f"Rg1 {p['Rg1']:.4g} Ohm, Rg2 {p['Rg2']:.4g} Ohm (gain {r['gain']:.3f}), R2 {p['R2']:.4g} Ohm, "
        f"C1 {p['C1'] * 1e9:.4g} nF",
        f"exact: Rp {r['exact']['Rp']:.4g} Ohm, Cf {r['exact']['Cf'] * 1e12:.4g} pF, "
        f"Rf {r['exact']['Rf_for_chosen_Cf'] / 1e6:.4g} MOhm, gain {r['exact']['gain']:.3f}",
    ]
    for name, c in r["corners"].items():
        lines.append(
            f"  {name}: wanted {c['wanted']:.4g} Hz, with the parts {c['with_parts']:.4g} Hz "
            f"({c['moved_percent']:+.1f} %)"
        )
    lines.append(
        f"output at the strain range: {r['output_swing_v']:.3f} V ({r['swing_used_percent']:.0f} % of the "
        f"smaller swing), {r['output_volts_per_ppm'] * 1e3:.0f} mV/ppm"
    )
    lines.append("study's table 4.2 against its formulas:")
    for c in r["study_check"]:
        mark = "ok  " if c["agrees"] else ("n/a " if c["agrees"] is None else "DIFF")
        lines.append(f"  {mark} {c['item']}: study {c['study']}; formulas {c['formulas']}")
    return "\n".join(lines)


def plot(r: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    f = np.logspace(0, 5, 600)
    h = chain_response(r, f)
    fig, (a, b) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    a.semilogx(f, 20 * np.log10(np.abs(h)))
    a.set_ylabel("dB re 1 V/ppm")
    for name, c in r["corners"].items():
        a.axvline(c["with_parts"], ls="--", lw=0.8, color="gray")
        a.text(c["with_parts"], a.get_ylim()[0] if a.get_ylim() else 0, name.split("_")[0], rotation=90, fontsize=7)
    b.semilogx(f, np.degrees(np.angle(h)))
    b.set_ylabel("phase (deg)")
    b.set_xlabel("frequency (Hz)")
    a.set_title(f"MFC conditioning ({r['spec']['series']} parts): {r['output_volts_per_ppm'] * 1e3:.0f} mV/ppm")
    for ax in (a, b):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
