"""`avc bench spi`: the board's SPI bus timing per data-sheet parameter, beside the
data sheet's limit, and the highest 8-channel sample rate the buses allow.

The settings come from the firmware's board layer (through the C ABI). The parameters
are derived here again from the edge times, independently of the chip models' C++
checks: a second implementation of the same data-sheet arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .native import ffi, lib


@dataclass(frozen=True)
class Edges:
    """A bus setting as edge spacings, in ns."""

    mode: int
    period: float
    first_half: float
    lead: float  # CS fall to the first SCK edge
    tail: float  # last SCK edge to CS rise
    cs_high: float

    @property
    def frame(self) -> float:
        """CS fall to CS fall of back-to-back 16-bit frames (32 edges, 31 half periods)."""
        return self.lead + 15 * self.period + self.first_half + self.tail + self.cs_high


def board_timing(bus: int) -> tuple[dict[str, Any], Edges]:
    """The board's settings of a bus (0 ADC, 1 DAC) and their edges; the DAC's settings
    also carry the driver's LDAC waits."""
    t = ffi.new("avc_bus_timing_t *")
    lib.avc_board_bus_timing(bus, t)
    settings = {
        "ok": bool(t.ok),
        "mode": int(t.mode),
        "prescale": int(t.prescale),
        "sckdiv": int(t.sckdiv),
        "pcssck": int(t.pcssck),
        "sckpcs": int(t.sckpcs),
        "dbt": int(t.dbt),
        "functional_clock_hz": int(t.functional_clock_hz),
        "input_setup_ns": int(t.input_setup_ns),
        "margin_ns": int(t.margin_ns),
        "ldac_setup_ns": int(t.ldac_setup_ns),
        "ldac_pulse_ns": int(t.ldac_pulse_ns),
        "sample_path_cpu_ns": int(t.sample_path_cpu_ns),
        "highest_rate_8ch_hz": float(t.highest_rate_8ch_hz),
        "highest_pipelined_rate_8ch_hz": float(t.highest_pipelined_rate_8ch_hz),
    }
    edges = Edges(
        int(t.mode),
        t.sck_period_ps / 1000,
        t.sck_first_half_ps / 1000,
        t.cs_to_first_edge_ps / 1000,
        t.last_edge_to_cs_ps / 1000,
        t.min_cs_high_ps / 1000,
    )
    return settings, edges


def _row(name: str, meaning: str, value: float, limit: float, kind: str) -> dict[str, Any]:
    ok = value >= limit if kind == "min" else value <= limit
    return {"name": name, "meaning": meaning, "value_ns": round(value, 2), "limit_ns": limit, "kind": kind, "ok": ok}


def ad7928_parameters(e: Edges, setup_ns: float) -> list[dict[str, Any]]:
    """AD7908/AD7918/AD7928 data sheet, timing at AVDD = 3 V, SPI mode 2."""
    low, high = e.first_half, e.period - e.first_half  # mode 2: the leading edge falls
    return [
        _row("tSCLK", "SCLK period (fSCLK <= 20 MHz)", e.period, 50.0, "min"),
        _row("t5", "SCLK low (>= 0.4 tSCLK)", low, 0.4 * e.period, "min"),
        _row("t6", "SCLK high (>= 0.4 tSCLK)", high, 0.4 * e.period, "min"),
        _row("t2", "CS falling to SCLK", e.lead, 10.0, "min"),
        _row(
            "t3 + setup",
            f"CS falling to the first read: DOUT valid (t3 <= 35 ns) + {setup_ns:g} ns MCU setup",
            e.lead,
            35.0 + setup_ns,
            "min",
        ),
        _row(
            "t4 + setup",
            f"SCLK period against data access (t4 <= 40 ns) + {setup_ns:g} ns MCU setup",
            e.period,
            40.0 + setup_ns,
            "min",
        ),
        _row("t9", "DIN setup before SCLK falling", min(high, e.lead), 10.0, "min"),
        _row("t10", "DIN hold after SCLK falling", low, 5.0, "min"),
        _row("t11", "16th SCLK falling edge to CS high", e.first_half + e.tail, 20.0, "min"),
        _row("tQUIET", "CS high before the next conversion", e.cs_high, 50.0, "min"),
        _row("1/throughput", "CS fall to CS fall (<= 1 MSPS)", e.frame, 1000.0, "min"),
    ]


def mcp4922_parameters(e: Edges, ldac_setup_ns: float, ldac_pulse_ns: float) -> list[dict[str, Any]]:
    """MCP4902/4912/4922 data sheet, SPI timing, VDD 2.7-5.5 V, SPI mode 0,0."""
    high, low = e.first_half, e.period - e.first_half  # mode 0: the leading edge rises
    return [
        _row("tSCK", "SCK period (<= 20 MHz)", e.period, 50.0, "min"),
        _row("tHI", "SCK high", high, 15.0, "min"),
        _row("tLO", "SCK low", low, 15.0, "min"),
        _row("tSU", "SDI setup before SCK rise (first bit: from CS fall)", min(low, e.lead), 15.0, "min"),
        _row("tHD", "SDI hold after SCK rise", high, 10.0, "min"),
        _row("tCHS", "last SCK rise to CS rise", e.first_half + e.tail, 15.0, "min"),
        _row("tCSH", "CS high", e.cs_high, 15.0, "min"),
        _row("tIDLE", "SCK idle before CS falls", e.tail + e.cs_high, 40.0, "min"),
        _row("tLS", "CS rise to LDAC fall (the driver's wait)", ldac_setup_ns, 40.0, "min"),
        _row("tLD", "LDAC low (the driver's wait)", ldac_pulse_ns, 100.0, "min"),
    ]


def run() -> dict[str, Any]:
    adc_settings, adc = board_timing(0)
    dac_settings, dac = board_timing(1)
    setup = float(adc_settings["input_setup_ns"])
    eight = 8 * adc.frame
    dac_time = 2 * dac.frame + dac_settings["ldac_setup_ns"] + dac_settings["ldac_pulse_ns"]
    cpu = float(dac_settings["sample_path_cpu_ns"])
    return {
        "buses": [
            {
                "chip": "AD7928",
                "lpspi": "LPSPI4",
                "settings": adc_settings,
                "sck_hz": 1e9 / adc.period,
                "frame_ns": adc.frame,
                "parameters": ad7928_parameters(adc, setup),
            },
            {
                "chip": "MCP4922",
                "lpspi": "LPSPI3",
                "settings": dac_settings,
                "sck_hz": 1e9 / dac.period,
                "frame_ns": dac.frame,
                "parameters": mcp4922_parameters(dac, dac_settings["ldac_setup_ns"], dac_settings["ldac_pulse_ns"]),
            },
        ],
        "adc_bus_ns_per_sample_8ch": eight,
        "dac_bus_ns_per_sample": dac_time,
        "bus_only_rate_8ch_hz": 1e9 / (eight + dac_time),
        "sample_path_cpu_ns": cpu,
        "max_rate_8ch_hz": 1e9 / (eight + dac_time + cpu),
        "board_refuses_above_hz": dac_settings["highest_rate_8ch_hz"],
        "highest_pit_rate_8ch_hz": highest_pit_rate(1e9 / (eight + dac_time + cpu)),
        "ad7928_limit_8ch_hz": 125000.0,
        # bus_pipeline: the interrupt waits for no frame; one sample's ADC burst only has to
        # be off the wire before the next interrupt.
        "pipelined_board_refuses_above_hz": dac_settings["highest_pipelined_rate_8ch_hz"],
    }


def highest_pit_rate(limit_hz: float) -> int:
    """The fastest whole-hertz rate at most limit_hz that the sample timer makes (the firmware's rule)."""
    return int(lib.avc_highest_exact_rate_hz(limit_hz))


def format_table(report: dict[str, Any]) -> str:
    lines = []
    for bus in report["buses"]:
        s = bus["settings"]
        lines.append(
            f"{bus['chip']} on {bus['lpspi']}: mode {s['mode']}, SCK {bus['sck_hz'] / 1e6:.2f} MHz, "
            f"CCR SCKDIV {s['sckdiv']} PCSSCK {s['pcssck']} SCKPCS {s['sckpcs']} DBT {s['dbt']} at "
            f"{s['functional_clock_hz'] / 1e6:.0f} MHz, {s['margin_ns']} ns margin on every minimum"
        )
        lines.append(f"  {'parameter':<14}{'board':>10}{'data sheet':>14}  meaning")
        for p in bus["parameters"]:
            sign = ">=" if p["kind"] == "min" else "<="
            flag = "" if p["ok"] else "   VIOLATED"
            lines.append(
                f"  {p['name']:<14}{p['value_ns']:>8.1f} ns{sign:>5}{p['limit_ns']:>6.1f} ns  {p['meaning']}{flag}"
            )
        lines.append(f"  frame (CS fall to CS fall): {bus['frame_ns']:.1f} ns")
    lines.append(
        f"per sample: 8 ADC frames {report['adc_bus_ns_per_sample_8ch'] / 1000:.2f} us + DAC words and LDAC "
        f"{report['dac_bus_ns_per_sample'] / 1000:.2f} us = {1e6 / report['bus_only_rate_8ch_hz']:.2f} us of bus "
        f"(alone {report['bus_only_rate_8ch_hz'] / 1000:.1f} kHz), + {report['sample_path_cpu_ns'] / 1000:.1f} us "
        f"sample path: highest rate {report['max_rate_8ch_hz'] / 1000:.2f} kHz before any controller "
        f"(the board refuses above {report['board_refuses_above_hz'] / 1000:.2f} kHz; the fastest whole rate the "
        f"24 MHz PIT makes below it is {report['highest_pit_rate_8ch_hz'] / 1000:.0f} kHz; the AD7928's 1 MSPS "
        f"alone would allow {report['ad7928_limit_8ch_hz'] / 1000:.0f} kHz)"
    )
    lines.append(
        f"pipelined buses (bus_pipeline): the frames overlap the computation, nothing is waited for; the board "
        f"refuses above {report['pipelined_board_refuses_above_hz'] / 1000:.2f} kHz (8 ADC frames and 1 us for the "
        "interrupt's start within a period)"
    )
    return "\n".join(lines)
