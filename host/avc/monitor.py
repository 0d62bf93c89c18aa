"""`avc monitor`: live levels and status in the terminal."""

from __future__ import annotations

import math
import sys
import time
from typing import Any, TextIO

from .controller import Fault, State
from .link import Board

SOURCES = {0: "host", 1: "tachometer", 2: "CAN"}


def format_speed(st: Any) -> list[str]:
    """The speed source's estimate and counters, and the harmonics the controller follows."""
    sp = st.speed
    line = (
        f"speed from {SOURCES.get(int(sp.source), str(sp.source))}: "
        f"{'valid' if sp.valid else 'NOT VALID'}  {sp.rpm:.1f} 1/min  {sp.rate_rpm_s:+.1f} 1/min/s  gear {sp.gear}"
    )
    if int(sp.source) != 0:
        line += (
            f"  events {sp.events} lost {sp.lost} jumps {sp.jumps} dropped {sp.dropped}"
            + (f" glitches {sp.glitches} missing {sp.missing}" if int(sp.source) == 1 else "")
            + (
                f" bad values {sp.bad_values} foreign {sp.foreign_frames} bad length {sp.bad_length_frames}"
                f" bus errors {sp.bus_errors}"
                if int(sp.source) == 2
                else ""
            )
        )
    c = st.controller
    lines = [line]
    if st.configured:
        harmonics = "  ".join(
            f"{c.frequencies_hz[n]:.1f} Hz{'' if c.active_harmonics & (1 << n) else ' (off)'}"
            for n in range(int(c.n_harmonics))
        )
        lines.append(f"harmonics at {c.rpm:.1f} 1/min, gear {c.gear}: {harmonics}")
    return lines


def format_status(st: Any, identity: dict[str, Any]) -> str:
    c = st.controller
    lines = [
        f"{identity['board']} fw {identity['firmware_version']} ({identity['build']})  fs {identity['fs_hz']:.0f} Hz  "
        f"samples {st.samples}  load {100 * st.load:.1f} %  rpm {st.rpm:.0f} gear {st.gear}",
        f"controller {'configured' if st.configured else 'not configured'}: state {State(c.state).name.lower()}  "
        f"faults {Fault(c.faults).name or 'none'}  output gain {c.output_gain:.2f}  "
        f"objective {10 * math.log10(max(c.objective_level, 1e-30)):.1f} dB re 1 V^2",
        *format_speed(st),
        "sensor rms (mV): " + "  ".join(f"s{s} {1e3 * math.sqrt(max(st.level_v2[s], 0.0)):7.3f}" for s in range(8)),
        f"overruns {st.missed_ticks}  late {st.late_samples}  cycles max {st.max_cycles}  "
        f"flagged {st.flagged_samples}  "
        f"adc id errors {st.adc_id_errors}  dac shutdowns {st.dac_shutdowns}  ring dropped {st.ring_dropped}  "
        f"stream dropped {st.stream_dropped}",
        f"link rx {st.link.rx_frames} frames, errors crc {st.link.rx_crc_errors} cobs {st.link.rx_cobs_errors} "
        f"length {st.link.rx_length_errors} version {st.link.rx_version_errors} unknown {st.link.rx_unknown_commands} "
        f"gaps {st.link.rx_seq_gaps}; tx {st.link.tx_frames} frames, dropped {st.link.tx_dropped_frames}",
        f"log {['idle', 'recording', 'failed'][st.log_state]}  records {st.log_records}  bytes {st.log_bytes}  "
        f"dropouts {st.log_dropouts}  write errors {st.log_write_errors}",
    ]
    return "\n".join(lines)


def monitor(board: Board, interval_s: float = 0.5, count: int | None = None, out: TextIO = sys.stdout) -> None:
    identity = board.identify()
    shown = 0
    clear = out.isatty()
    while count is None or shown < count:
        text = format_status(board.status(), identity)
        host = board.counters
        text += (
            f"\nhost: {host.frames} frames, errors {dict(host.errors)}, gaps {host.seq_gaps}, retries {host.retries}"
        )
        out.write(("\x1b[H\x1b[2J" if clear else "") + text + "\n")
        out.flush()
        shown += 1
        if count is None or shown < count:
            time.sleep(interval_s)
