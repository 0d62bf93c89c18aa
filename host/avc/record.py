"""`avc record`: stream chosen channels to an npz file, with a progress display, and
say exactly how many samples were lost (none, on a healthy link). The board's operating
point (rpm, gear, controller state, tracked frequencies) comes with every stream frame and
is kept beside the samples, at the tick of each frame's last sample."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .board_config import describe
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
) -> Recording:
    identity = board.identify()
    config = board.get_config()
    fs = float(config.board.fs_hz)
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
    if path is not None:
        vpc_adc = float(config.board.adc_vref_v) / 4096.0
        vpc_dac = float(config.controller.dac_vref) / 4096.0
        scale = np.array([vpc_adc if n.startswith("adc") else vpc_dac for n in names], dtype=np.float32)
        np.savez_compressed(
            path,
            fs_hz=fs / decimation,
            board_fs_hz=fs,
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
