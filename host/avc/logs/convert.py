"""Board logs to npz or CSV with units and metadata kept, or to MDF4, UFF 58, WAV and .mat
with the channels named in their engineering units (avc.export)."""

from __future__ import annotations

import csv
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .reader import LogFile

EVENT_NAMES = {
    1: "start",
    2: "stop",
    3: "config",
    4: "fault",
    5: "rpm",
    6: "log-start",
    7: "ident-start",
    8: "ident-done",
}


def _metadata(log: LogFile) -> dict[str, Any]:
    events = [
        {"sample": int(e["sample"]), "event": EVENT_NAMES.get(int(e["code"]), str(e["code"])), "value": int(e["value"])}
        for e in log.events
    ]
    return {"header": log.header, "events": events, "damage": log.summary()}


def _scales(log: LogFile) -> tuple[float, float]:
    if log.header is None:
        return float("nan"), float("nan")
    return float(log.header["adc_volts_per_code"]), float(log.header["dac_volts_per_code"])


def per_sample_block_values(log: LogFile) -> dict[str, np.ndarray]:
    """Block-level values (rpm, gear, state, faults) repeated for each sample."""
    reps = [b.n_samples for b in log.blocks]
    return {
        "rpm": np.repeat([b.rpm for b in log.blocks], reps).astype(np.float32),
        "gear": np.repeat([b.gear for b in log.blocks], reps).astype(np.uint8),
        "state": np.repeat([b.state for b in log.blocks], reps).astype(np.uint8),
        "faults": np.repeat([b.faults for b in log.blocks], reps).astype(np.uint32),
    }


def block_coefficients(log: LogFile) -> tuple[np.ndarray, np.ndarray]:
    """Per block (n_blocks, actuators, harmonics, 2) and each block's own (actuators,
    harmonics): a configuration change mid-log changes the shape, so smaller blocks are
    padded with NaN instead of the whole set being dropped."""
    shapes = np.array([b.coefficients.shape[:2] for b in log.blocks], dtype=np.int32).reshape(-1, 2)
    na = int(shapes[:, 0].max()) if shapes.size else 0
    nh = int(shapes[:, 1].max()) if shapes.size else 0
    out = np.full((len(log.blocks), na, nh, 2), np.nan, dtype=np.float32)
    for i, b in enumerate(log.blocks):
        a, h = b.coefficients.shape[:2]
        out[i, :a, :h] = b.coefficients
    return out, shapes


def block_frequencies(log: LogFile) -> np.ndarray:
    """Per block (n_blocks, harmonics): the tracked frequencies at its last sample, NaN
    where a block has fewer harmonics (or was written before format 2.1)."""
    nh = max((b.frequencies_hz.size for b in log.blocks), default=0)
    out = np.full((len(log.blocks), nh), np.nan, dtype=np.float32)
    for i, b in enumerate(log.blocks):
        out[i, : b.frequencies_hz.size] = b.frequencies_hz
    return out


def to_npz(log: LogFile, path: str | Path) -> Path:
    adc_vpc, dac_vpc = _scales(log)
    samples = log.samples()
    adc = log.adc_codes()
    dac = log.dac_codes()
    fs = log.fs_hz
    extra = per_sample_block_values(log)
    coefficients, coefficient_shape = block_coefficients(log)
    sensor_volts = None
    pipelined = False
    if log.header is not None:
        board = log.header["board"]
        pipelined = bool(board.get("bus_pipeline", 0))  # adc converted a tick before its record's dac
        channels = board["sensor_channel"][: board["n_sensors"]]
        sensor_volts = (adc[:, channels].astype(np.float32) + 0.5) * adc_vpc
    np.savez_compressed(
        path,
        fs_hz=fs,
        bus_pipeline=np.bool_(pipelined),
        sample=samples,
        time_s=samples / fs,
        adc_codes=adc,
        dac_codes=dac,
        adc_volts=(adc.astype(np.float32) + 0.5) * adc_vpc,
        dac_volts=dac.astype(np.float32) * dac_vpc,
        sensor_volts=sensor_volts if sensor_volts is not None else np.zeros((0, 0), np.float32),
        bad_channels=np.concatenate([b.bad for b in log.blocks]) if log.blocks else np.zeros(0, np.uint8),
        block_first_sample=np.array([b.first_sample for b in log.blocks], dtype=np.int64),
        coefficients=coefficients,
        coefficient_shape=coefficient_shape,
        block_frequencies_hz=block_frequencies(log),
        units=json.dumps(
            {
                "adc_volts": "V at the ADC pin",
                "dac_volts": "V at the DAC output",
                "rpm": "1/min",
                "coefficients": "amplifier V (Uc, Us)",
                "block_frequencies_hz": "Hz, the harmonics' tracked frequencies at each block's last sample",
                "time_s": "s",
            }
        ),
        metadata=json.dumps(_metadata(log), default=str),
        **extra,  # type: ignore[arg-type]
    )
    from avc.inputs import npz_path

    return npz_path(path)


def to_csv(log: LogFile, path: str | Path) -> Path:
    adc_vpc, dac_vpc = _scales(log)
    samples = log.samples()
    adc = log.adc_codes()
    dac = log.dac_codes()
    extra = per_sample_block_values(log)
    reps = [b.n_samples for b in log.blocks]
    freqs = np.repeat(block_frequencies(log), reps, axis=0)
    with open(path, "w", newline="") as f:
        meta = _metadata(log)
        f.write(
            f"# avc log {log.path.name}; fs_hz {log.fs_hz}; adc_volts_per_code {adc_vpc}; "
            f"dac_volts_per_code {dac_vpc}\n"
        )
        f.write(f"# damage {json.dumps(meta['damage'], default=str)}\n")
        f.write(f"# events {json.dumps(meta['events'])}\n")
        w = csv.writer(f)
        w.writerow(
            ["sample", "time_s"]
            + [f"adc{c}_V" for c in range(adc.shape[1])]
            + [f"dac{a}_V" for a in range(dac.shape[1])]
            + ["rpm", "gear", "state", "faults"]
            + [f"f{n + 1}_hz" for n in range(freqs.shape[1])]
        )
        t = samples / log.fs_hz
        adc_v = (adc.astype(np.float64) + 0.5) * adc_vpc
        dac_v = dac.astype(np.float64) * dac_vpc
        for i in range(samples.size):
            w.writerow(
                [
                    int(samples[i]),
                    f"{t[i]:.6f}",
                    *(f"{v:.5f}" for v in adc_v[i]),
                    *(f"{v:.4f}" for v in dac_v[i]),
                    f"{extra['rpm'][i]:.1f}",
                    int(extra["gear"][i]),
                    int(extra["state"][i]),
                    int(extra["faults"][i]),
                    *(f"{v:.2f}" for v in freqs[i]),
                ]
            )
    return Path(path)


def to_series(log: LogFile, calibrations: Sequence[str] = ()) -> Any:
    """The log's sensors (in their units), drives (amplifier volts), rpm and gear as an
    avc.export.TimeSeries; samples lost in the log keep their true times. calibrations:
    SENSOR=FILE items, avc calibrate mfc results that turn those sensors into m/s^2."""
    from .. import channels

    if log.header is None:
        raise ValueError(f"{log.path}: no intact file header: the channels' names and units are unknown")
    adc_vpc, dac_vpc = _scales(log)
    samples = log.samples()
    adc, dac = log.adc_codes(), log.dac_codes()
    extra = per_sample_block_values(log)
    board = log.header["board"]
    controller = log.header["controller"]
    sensor_cals = channels.load_calibrations(calibrations, channels.sensor_names(board))
    even = samples.size < 2 or bool(np.all(np.diff(samples) == 1))
    return channels.series(
        log.fs_hz,
        (adc.astype(np.float64) + 0.5) * adc_vpc,
        list(range(adc.shape[1])),
        dac.astype(np.float64) * dac_vpc,
        list(range(dac.shape[1])),
        board,
        float(controller["amp_gain"]),
        extra["rpm"],
        extra["gear"],
        start_s=float(samples[0]) / log.fs_hz if samples.size else 0.0,
        comment=f"avc log {log.path.name} ({log.header.get('board_name', '')} {log.header.get('build', '')})",
        times_s=None if even else samples / log.fs_hz,
        calibrations=sensor_cals,
    )
