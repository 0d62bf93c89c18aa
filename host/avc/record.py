"""`avc record`: stream chosen channels to a file, with a progress display, and
say exactly how many samples were lost (none, on a healthy link). The board's operating
point (rpm, gear, controller state, tracked frequencies) comes with every stream frame and
is kept beside the samples, at the tick of each frame's last sample. An npz keeps
everything (codes, volts, ticks, the operating points); .mf4, .uff, .wav, .mat and .csv
hold the channels by name in their units, with rpm and gear as channels."""

from __future__ import annotations

import json
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import channels
from .board_config import describe
from .export import format_of, write
from .link import Board
from .link.stream import StreamAssembler, channel_names


@dataclass
class Recording:
    path: Path | None
    samples: int
    lost_samples: int
    gaps: list[tuple[int, int]]
    board_stream_dropped: int
    board_ring_dropped: int
    seconds: float
    fs_hz: float


def record(
    board: Board,
    seconds: float,
    channel_mask: int = 0x3FF,
    decimation: int = 1,
    out: str | Path | None = None,
    progress: bool = True,
    calibrations: Sequence[str] = (),
) -> Recording:
    """calibrations: SENSOR=FILE items (avc calibrate mfc results) for an export other than
    npz, checked against the board's sensors before anything is streamed."""
    identity = board.identify()
    config = board.get_config()
    fs = float(config.board.fs_hz)
    sensor_cals = channels.load_calibrations(calibrations, channels.sensor_names(describe(config)["board"]))
    assembler = StreamAssembler(channel_mask, decimation)
    before = board.status()
    board.subscribe(assembler)
    wanted = int(seconds * fs / decimation)
    bar = tqdm(total=wanted, unit="sample", unit_scale=True, disable=not progress, desc="record")
    try:
        board.stream(channel_mask, decimation)
        start = time.monotonic()
        while assembler.samples < wanted and time.monotonic() - start < seconds * 3 + 5:
            time.sleep(0.05)
            bar.n = min(assembler.samples, wanted)
            bar.refresh()
    finally:
        board.stream(0, 1)
        time.sleep(0.05)
        board.unsubscribe(assembler)
        bar.close()
    after = board.status()
    ticks, values = assembler.arrays()
    ticks, values = ticks[:wanted], values[:wanted]
    points = assembler.operating_points()
    keep = points.tick <= (ticks[-1] if ticks.size else -1)
    names = channel_names(channel_mask)
    path = Path(out) if out is not None else None
    if path is not None and format_of(path) != "npz":
        _export(path, config, fs / decimation, ticks, values, names, points, fs, identity, sensor_cals)
    elif path is not None:
        vpc_adc = float(config.board.adc_vref_v) / 4096.0
        vpc_dac = float(config.controller.dac_vref) / 4096.0
        scale = np.array([vpc_adc if n.startswith("adc") else vpc_dac for n in names], dtype=np.float32)
        np.savez_compressed(
            path,
            fs_hz=fs / decimation,
            board_fs_hz=fs,
            bus_pipeline=np.bool_(config.board.bus_pipeline),  # adc columns converted a tick before their dac
            decimation=decimation,
            tick=ticks,
            time_s=ticks / fs,
            codes=values,
            volts=(values.astype(np.float32) + 0.5) * scale,
            channel_names=np.array(names),
            units=np.array(["V at the ADC pin" if n.startswith("adc") else "V at the DAC output" for n in names]),
            point_units=json.dumps(
                {
                    "point_tick": "sample tick of the stream frame's last sample",
                    "rpm": "1/min",
                    "gear": "0 = not known",
                    "frequencies_hz": "Hz, the controller's tracked harmonics",
                }
            ),
            lost_samples=assembler.lost_samples,
            gaps=np.array(assembler.gaps, dtype=np.int64).reshape(-1, 2),
            point_tick=points.tick[keep],
            point_time_s=points.tick[keep] / fs,
            rpm=points.rpm[keep],
            gear=points.gear[keep],
            controller_state=points.state[keep],
            frequencies_hz=points.frequencies_hz[keep],
            identity=json.dumps(identity),
            config=json.dumps(describe(config)),
        )
    return Recording(
        path,
        int(values.shape[0]),
        assembler.lost_samples,
        assembler.gaps,
        int(after.stream_dropped - before.stream_dropped),
        int(after.ring_dropped - before.ring_dropped),
        seconds,
        fs,
    )


def _export(
    path: Path, config: object, fs: float, ticks: np.ndarray, values: np.ndarray, names: list[str],
    points: object, board_fs: float, identity: dict, calibrations: dict | None = None,
) -> None:  # fmt: skip
    """The recording in another format: sensors in their units, drives in amplifier volts."""
    setup = describe(config)
    adc_cols = [i for i, n in enumerate(names) if n.startswith("adc")]
    dac_cols = [i for i, n in enumerate(names) if n.startswith("dac")]
    vref_adc = float(setup["board"]["adc_vref_v"])
    vref_dac = float(setup["controller"]["dac_vref"])
    at = np.asarray(points.tick)  # type: ignore[attr-defined]
    series = channels.series(
        fs,
        (values[:, adc_cols].astype(np.float64) + 0.5) * vref_adc / 4096.0,
        [int(names[i][3:]) for i in adc_cols],
        values[:, dac_cols].astype(np.float64) * vref_dac / 4096.0,
        [int(names[i][3:]) for i in dac_cols],
        setup["board"],
        float(setup["controller"]["amp_gain"]),
        channels.hold(at, points.rpm, ticks) if at.size else None,  # type: ignore[attr-defined]
        channels.hold(at, points.gear, ticks) if at.size else None,  # type: ignore[attr-defined]
        start_s=float(ticks[0]) / board_fs if ticks.size else 0.0,
        times_s=ticks / board_fs if ticks.size and np.any(np.diff(ticks) != ticks[1] - ticks[0]) else None,
        comment=f"avc record from {identity.get('board', 'board')} {identity.get('build', '')}".strip(),
        calibrations=calibrations,
    )
    write(series, path)
