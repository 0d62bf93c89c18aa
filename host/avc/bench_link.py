"""`avc bench link`: the highest sample rate the virtual board streams all channels
losslessly to this host through its pseudo-terminal, and the USB budget at 100 kHz on
the real board (arithmetic, not a measurement: nothing here has a Teensy)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from .link import Board
from .native import ffi
from .record import record
from .virtual_board import VirtualBoardProcess

STREAM_HEADER = ffi.sizeof("avc_msg_stream_data_t")  # with the operating point and frequencies
FRAME_OVERHEAD = 10 + 4 + 1  # header, CRC, delimiter
PAYLOAD = 2048
# USB 2.0 high speed: at most 13 bulk packets of 512 bytes per 125 us microframe.
USB_HS_BULK_BYTES_PER_S = 13 * 512 * 8000


def usb_budget(fs_hz: float, channels: int = 10) -> dict[str, float]:
    per_sample = 2 * channels
    samples_per_frame = (PAYLOAD - STREAM_HEADER) // per_sample
    frame = STREAM_HEADER + samples_per_frame * per_sample + FRAME_OVERHEAD
    frame += frame // 254 + 1  # COBS
    rate = fs_hz / samples_per_frame * frame
    return {
        "fs_hz": fs_hz,
        "channels": channels,
        "bytes_per_s": rate,
        "frames_per_s": fs_hz / samples_per_frame,
        "share_of_usb_hs_bulk": rate / USB_HS_BULK_BYTES_PER_S,
    }


def measure(rates: list[float], seconds: float, progress: bool = False) -> dict[str, Any]:
    results = []
    for fs in rates:
        with tempfile.TemporaryDirectory() as tmp:
            vb = VirtualBoardProcess(Path(tmp) / "card", ("--fs", str(fs)))
            try:
                with Board(vb.port) as board:
                    t0 = time.monotonic()
                    rec = record(board, seconds, 0x3FF, 1, None, progress=progress)
                    wall = time.monotonic() - t0
                    host_errors = dict(board.counters.errors)
            finally:
                err = vb.stop()
        late = "late steps 0" not in err
        results.append(
            {
                "fs_hz": fs,
                "samples": rec.samples,
                "lost_samples": rec.lost_samples,
                "board_stream_dropped": rec.board_stream_dropped,
                "host_frame_errors": sum(host_errors.values()),
                "virtual_board_fell_behind": late,
                "wall_s": wall,
                "lossless": rec.lost_samples == 0 and rec.samples >= int(seconds * fs) and not late,
            }
        )
    lossless = [r["fs_hz"] for r in results if r["lossless"]]
    return {
        "seconds": seconds,
        "channels": 10,
        "results": results,
        "highest_lossless_hz": max(lossless) if lossless else None,
        "usb_budget_100k": usb_budget(100000.0),
    }


def format_report(report: dict[str, Any]) -> str:
    lines = [f"virtual board -> host, all 8 ADC + 2 DAC channels, {report['seconds']:.0f} s per rate:"]
    lines.append("   fs (Hz)   samples      lost   board dropped   host errors   fell behind")
    for r in report["results"]:
        lines.append(
            f"{r['fs_hz']:>10.0f} {r['samples']:>9} {r['lost_samples']:>9} {r['board_stream_dropped']:>15} "
            f"{r['host_frame_errors']:>13}   {'yes' if r['virtual_board_fell_behind'] else 'no'}"
        )
    lines.append(f"highest lossless rate measured: {report['highest_lossless_hz']} Hz")
    b = report["usb_budget_100k"]
    lines.append(
        f"real board at 100 kHz (arithmetic): {b['bytes_per_s'] / 1e6:.2f} MB/s in {b['frames_per_s']:.0f} frames/s, "
        f"{100 * b['share_of_usb_hs_bulk']:.1f} % of USB 2.0 high-speed bulk (53.2 MB/s)"
    )
    return "\n".join(lines)
