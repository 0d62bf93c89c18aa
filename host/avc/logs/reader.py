"""Reads a board log: every intact record, and exactly what was lost.

Records are found with the firmware's own scanner (avc_log_scan in the native library,
fuzzed in CI): a magic word, a sane length and a matching CRC. Whatever lies between
intact records is damage; gaps in the record sequence say how many records it held,
and gaps in the data-block numbers say which sample ranges are gone. A zero-filled tail
is the unwritten part of a preallocated file (power cut), not damage.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from avc.link.protocol import to_dict
from avc.native import constants, ffi, lib

C = constants()
_HEADER = ffi.sizeof("avc_log_record_header_t")
_DATA = ffi.sizeof("avc_log_data_t")


class LogFormatError(ValueError):
    """The file is a log of a version this reader cannot read (or not a log at all)."""


@dataclass
class DataBlock:
    block: int
    first_sample: int
    n_samples: int
    rpm: float
    gear: int
    state: int
    faults: int
    adc: np.ndarray  # (n, n_adc) uint16
    dac: np.ndarray  # (n, n_dac) uint16
    bad: np.ndarray  # (n,) uint8
    coefficients: np.ndarray  # (n_actuators, n_harmonics, 2) float32


@dataclass
class LogFile:
    path: Path
    header: dict[str, Any] | None
    blocks: list[DataBlock]
    events: list[dict[str, Any]]
    dropouts: list[dict[str, int]]  # declared by the board: samples it could not log
    syncs: list[dict[str, int]]
    end: dict[str, int] | None  # present when the file was closed cleanly
    lost_records: list[int]  # sequence numbers of records missing (damage)
    lost_blocks: list[int]  # data-block numbers missing
    lost_sample_ranges: list[tuple[int, int]]  # (first, count) of samples in lost blocks
    damaged_ranges: list[tuple[int, int]]  # (offset, bytes) passed over
    unwritten_tail: int  # zero bytes at the end (preallocated, never written)
    unknown_records: int
    notes: list[str] = field(default_factory=list)

    @property
    def fs_hz(self) -> float:
        return float(self.header["board"]["fs_hz"]) if self.header else float("nan")

    def samples(self) -> np.ndarray:
        if not self.blocks:
            return np.zeros(0, dtype=np.int64)
        return np.concatenate([b.first_sample + np.arange(b.n_samples, dtype=np.int64) for b in self.blocks])

    def adc_codes(self) -> np.ndarray:
        return np.concatenate([b.adc for b in self.blocks]) if self.blocks else np.zeros((0, 8), np.uint16)

    def dac_codes(self) -> np.ndarray:
        return np.concatenate([b.dac for b in self.blocks]) if self.blocks else np.zeros((0, 2), np.uint16)

    def summary(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "header": self.header is not None,
            "clean_end": self.end is not None,
            "blocks": len(self.blocks),
            "samples": int(sum(b.n_samples for b in self.blocks)),
            "events": len(self.events),
            "dropouts": self.dropouts,
            "lost_records": self.lost_records,
            "lost_blocks": self.lost_blocks,
            "lost_sample_ranges": self.lost_sample_ranges,
            "damaged_ranges": self.damaged_ranges,
            "unwritten_tail": self.unwritten_tail,
            "unknown_records": self.unknown_records,
            "notes": self.notes,
        }


def _struct(ctype: str, data: bytes, offset: int) -> Any:
    obj = ffi.new(f"{ctype} *")
    size = ffi.sizeof(ctype)
    ffi.memmove(obj, data[offset : offset + size], size)
    return obj


def _data_block(payload: bytes) -> DataBlock:
    h = _struct("avc_log_data_t", payload, 0)
    n, n_adc, n_dac = h.n_samples, h.n_adc, h.n_dac
    at = _DATA
    adc = np.frombuffer(payload, np.uint16, n * n_adc, at).reshape(n, n_adc)
    at += 2 * n * n_adc
    dac = np.frombuffer(payload, np.uint16, n * n_dac, at).reshape(n, n_dac)
    at += 2 * n * n_dac
    bad = np.frombuffer(payload, np.uint8, n, at)
    at += (n + 3) & ~3
    na, nh = h.n_actuators, h.n_harmonics
    coef = np.frombuffer(payload, np.float32, na * nh * 2, at).reshape(na, nh, 2)
    if at + coef.nbytes != len(payload):
        raise ValueError("data block length disagrees with its header")
    return DataBlock(
        int(h.block),
        int(h.first_sample),
        n,
        float(h.rpm),
        int(h.gear),
        int(h.state),
        int(h.faults),
        adc,
        dac,
        bad,
        coef,
    )


def read_log(path: str | Path) -> LogFile:
    path = Path(path)
    data = path.read_bytes()
    buf = ffi.from_buffer("uint8_t[]", data)
    out = ffi.new("avc_log_scan_t *")
    log = LogFile(path, None, [], [], [], [], None, [], [], [], [], 0, 0)
    offset = 0
    expected_seq = 0
    while True:
        found = lib.avc_log_scan(buf, len(data), offset, out)
        if out.skipped:
            start = int(out.offset - out.skipped)
            gap = data[start : int(out.offset)]
            if not found:
                # The end: zeros are the never-written part of a preallocated file; what
                # precedes them is a record cut short (power lost mid-sector) or damage.
                kept = len(gap.rstrip(b"\x00"))
                log.unwritten_tail = len(gap) - kept
                if kept:
                    log.damaged_ranges.append((start, kept))
            else:
                log.damaged_ranges.append((start, len(gap)))
        if not found:
            break
        seq, rtype, length = int(out.seq), int(out.type), int(out.length)
        payload = data[int(out.offset) + _HEADER : int(out.offset) + _HEADER + length]
        offset = int(out.offset) + _HEADER + length + 4
        if seq > expected_seq:
            log.lost_records.extend(range(expected_seq, seq))
        expected_seq = max(expected_seq, seq + 1)
        if rtype == C["AVC_LOG_FILE_HEADER"]:
            h = _struct("avc_log_file_header_t", payload, 0) if length >= 4 else None
            if h is None or h.format_major != C["AVC_LOG_FORMAT_MAJOR"]:
                major = h.format_major if h is not None else "?"
                raise LogFormatError(
                    f"{path}: log format {major}.x; this reader reads {C['AVC_LOG_FORMAT_MAJOR']}.x only"
                )
            if length < ffi.sizeof("avc_log_file_header_t"):
                raise LogFormatError(f"{path}: file header is {length} bytes, shorter than format 1.0's")
            log.header = to_dict(h)
        elif rtype == C["AVC_LOG_DATA"]:
            try:
                log.blocks.append(_data_block(payload))
            except ValueError as exc:
                log.notes.append(f"record {seq}: {exc}")
        elif rtype == C["AVC_LOG_EVENT"]:
            e = to_dict(_struct("avc_log_event_t", payload, 0))
            e["data"] = payload[ffi.sizeof("avc_log_event_t") :]
            log.events.append(e)
        elif rtype == C["AVC_LOG_DROPOUT"]:
            log.dropouts.append(to_dict(_struct("avc_log_dropout_t", payload, 0)))
        elif rtype == C["AVC_LOG_SYNC"]:
            log.syncs.append(to_dict(_struct("avc_log_sync_t", payload, 0)))
        elif rtype == C["AVC_LOG_END"]:
            log.end = to_dict(_struct("avc_log_end_t", payload, 0))
        else:
            log.unknown_records += 1  # a newer minor version's record: skipped
    if log.header is None:
        log.notes.append("file header missing or damaged: data blocks read without the configuration")
    _find_lost_blocks(log)
    return log


def _find_lost_blocks(log: LogFile) -> None:
    blocks = sorted(log.blocks, key=lambda b: b.block)
    log.blocks = blocks
    for before, after in zip(blocks, blocks[1:], strict=False):
        if after.block > before.block + 1:
            log.lost_blocks.extend(range(before.block + 1, after.block))
            first = before.first_sample + before.n_samples
            log.lost_sample_ranges.append((first, after.first_sample - first))
    # Blocks lost after the last intact one: known from the END record, if it survived.
    if log.end is not None and blocks and log.end["blocks"] > blocks[-1].block + 1:
        log.lost_blocks.extend(range(blocks[-1].block + 1, log.end["blocks"]))
    if blocks and blocks[0].block > 0:
        log.lost_blocks[:0] = list(range(0, blocks[0].block))
