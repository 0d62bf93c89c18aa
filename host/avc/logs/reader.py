"""Reads a board log: every intact record of this file, and exactly what was lost.

Records are found with the firmware's own scanner (avc_log_scan in the native library,
fuzzed in CI): a magic word, a sane length and a matching CRC. Each record carries the
file's nonce; records with another nonce are an earlier file's, left in clusters the
card reused (a preallocated FAT32 file is not zeroed), and are set aside as foreign.
Of this file's records, a repeated sequence number is a duplicate (a region written
twice) and a sequence number below its predecessor's marks out-of-order data; the
numbers missing from 0 to the highest seen are the records lost. Whatever lies between
intact records is damage; a zero-filled tail is the unwritten part of a preallocated
file (power cut), not damage. Every length or count read from the file is checked
against what the file can hold before it is used.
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
_MIN_RECORD = _HEADER + 4
_V1_MAGIC = C["AVC_LOG_MAGIC_V1"].to_bytes(4, "little")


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
    frequencies_hz: np.ndarray  # (n_harmonics,) float32 tracked at the last sample; NaN before format 2.1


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
    nonce: int | None = None  # this file's record nonce
    foreign_records: int = 0  # intact records of another file (reused clusters)
    foreign_ranges: list[tuple[int, int]] = field(default_factory=list)  # (offset, bytes)
    # Bytes after this file's last intact record that are neither zeros nor its own: a
    # record cut short by a power cut, or an earlier file's data in reused clusters.
    stale_tail: int = 0
    duplicate_records: list[int] = field(default_factory=list)  # sequence numbers seen twice
    out_of_order: list[tuple[int, int]] = field(default_factory=list)  # (offset, seq) where seq went back
    notes: list[str] = field(default_factory=list)

    @property
    def fs_hz(self) -> float:
        return float(self.header["board"]["fs_hz"]) if self.header else float("nan")

    @property
    def intact(self) -> bool:
        """Nothing of this file was lost, repeated, reordered or damaged."""
        return not (
            self.lost_records
            or self.lost_blocks
            or self.damaged_ranges
            or self.duplicate_records
            or self.out_of_order
            or self.notes
        )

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
            "nonce": self.nonce,
            "blocks": len(self.blocks),
            "samples": int(sum(b.n_samples for b in self.blocks)),
            "events": len(self.events),
            "dropouts": self.dropouts,
            "lost_records": self.lost_records,
            "lost_blocks": self.lost_blocks,
            "lost_sample_ranges": self.lost_sample_ranges,
            "damaged_ranges": self.damaged_ranges,
            "duplicate_records": self.duplicate_records,
            "out_of_order": self.out_of_order,
            "foreign_records": self.foreign_records,
            "foreign_ranges": self.foreign_ranges,
            "stale_tail": self.stale_tail,
            "unwritten_tail": self.unwritten_tail,
            "unknown_records": self.unknown_records,
            "notes": self.notes,
        }


def _struct(ctype: str, payload: bytes) -> Any:
    """A struct from the start of a payload; ValueError if the payload is shorter (a
    newer minor version may append fields: longer is fine)."""
    size = ffi.sizeof(ctype)
    if len(payload) < size:
        raise ValueError(f"{len(payload)} bytes, shorter than {ctype} ({size} bytes)")
    obj = ffi.new(f"{ctype} *")
    ffi.memmove(obj, payload[:size], size)
    return obj


def _data_block(payload: bytes) -> DataBlock:
    h = _struct("avc_log_data_t", payload)
    n, n_adc, n_dac = int(h.n_samples), int(h.n_adc), int(h.n_dac)
    na, nh = int(h.n_actuators), int(h.n_harmonics)
    if not (1 <= n_adc <= 8 and 1 <= n_dac <= C["AVC_MAX_ACTUATORS"]):
        raise ValueError(f"data block with {n_adc} ADC and {n_dac} DAC channels")
    if na > C["AVC_MAX_ACTUATORS"] or nh > C["AVC_MAX_HARMONICS"]:
        raise ValueError(f"data block with {na} x {nh} coefficients")
    sizes = (2 * n * n_adc, 2 * n * n_dac, (n + 3) & ~3, 8 * na * nh)
    if _DATA + sum(sizes) > len(payload):
        raise ValueError(f"data block of {n} samples needs {_DATA + sum(sizes)} bytes, the record has {len(payload)}")
    at = _DATA
    adc = np.frombuffer(payload, np.uint16, n * n_adc, at).reshape(n, n_adc)
    at += sizes[0]
    dac = np.frombuffer(payload, np.uint16, n * n_dac, at).reshape(n, n_dac)
    at += sizes[1]
    bad = np.frombuffer(payload, np.uint8, n, at)
    at += sizes[2]
    coef = np.frombuffer(payload, np.float32, na * nh * 2, at).reshape(na, nh, 2)
    at += sizes[3]
    # Format 2.1: the tracked frequencies. Bytes after what this reader knows: fields of
    # a newer minor version, skipped.
    if at + 4 * nh <= len(payload):
        freqs = np.frombuffer(payload, np.float32, nh, at).copy()
    else:
        freqs = np.full(nh, np.nan, np.float32)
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
        freqs,
    )


@dataclass
class _Record:
    offset: int
    type: int
    length: int
    seq: int
    nonce: int


def _scan(data: bytes) -> tuple[list[_Record], list[tuple[int, int]], int]:
    """Every intact record, the byte ranges between them, and the zero tail."""
    buf = ffi.from_buffer("uint8_t[]", data)
    out = ffi.new("avc_log_scan_t *")
    records: list[_Record] = []
    gaps: list[tuple[int, int]] = []
    tail = 0
    offset = 0
    while True:
        found = lib.avc_log_scan(buf, len(data), offset, out)
        if out.skipped:
            start = int(out.offset - out.skipped)
            gap = data[start : int(out.offset)]
            if not found:
                # The end: zeros are the never-written part of a preallocated file; what
                # precedes them is a record cut short (power lost mid-sector) or damage.
                kept = len(gap.rstrip(b"\x00"))
                tail = len(gap) - kept
                if kept:
                    gaps.append((start, kept))
            else:
                gaps.append((start, len(gap)))
        if not found:
            return records, gaps, tail
        records.append(_Record(int(out.offset), int(out.type), int(out.length), int(out.seq), int(out.nonce)))
        offset = int(out.offset) + _HEADER + int(out.length) + 4


def read_log(path: str | Path) -> LogFile:
    path = Path(path)
    data = path.read_bytes()
    records, gaps, tail = _scan(data)
    log = LogFile(path, None, [], [], [], [], None, [], [], [], [], tail, 0)
    if not records:
        if _V1_MAGIC in data[:4096]:
            raise LogFormatError(f"{path}: log format 1.x; this reader reads {C['AVC_LOG_FORMAT_MAJOR']}.x only")
        if data.strip(b"\x00"):
            raise LogFormatError(
                f"{path}: no intact record of a board log in {len(data)} bytes (not a log, or damaged throughout)"
            )
        raise LogFormatError(f"{path}: no record: {'empty' if not data else 'only zeros (nothing was written)'}")
    # This file's nonce: the first intact record's. The file's own data starts at offset 0;
    # foreign records (an earlier file's, in reused clusters) only follow its end, so a
    # file header further on is an earlier file's, never this one's.
    first = records[0]
    is_header = first.offset == 0 and first.type == C["AVC_LOG_FILE_HEADER"] and first.seq == 0
    header_rec = first if is_header else None
    log.nonce = first.nonce
    if header_rec is None:
        log.notes.append("file header missing or damaged: the record nonce is taken from the first intact record")
    own: list[_Record] = []
    for r in records:
        if r.nonce == log.nonce:
            own.append(r)
        else:
            log.foreign_records += 1
            log.foreign_ranges.append((r.offset, _HEADER + r.length + 4))
    # Damage is what lies between this file's records. After its last record come only
    # the power cut's leftovers: a record cut short, an earlier file's clusters, zeros.
    own_end = max(r.offset + _HEADER + r.length + 4 for r in own)
    log.damaged_ranges = [g for g in gaps if g[0] < own_end]
    log.stale_tail = len(data) - own_end - tail

    seen: set[int] = set()
    previous = -1
    for r in own:
        if r.seq in seen:
            log.duplicate_records.append(r.seq)
            continue
        if r.seq < previous:
            log.out_of_order.append((r.offset, r.seq))
        previous = r.seq
        seen.add(r.seq)
        _take(log, data, r, path)
    # Records missing: every number below the highest seen that never came. A number
    # beyond what the file could hold would be a forged or damaged record: bounded.
    highest = max(seen)
    most = len(data) // _MIN_RECORD
    if highest > most:
        log.notes.append(f"record numbers up to {highest}, more than the file's {most} possible records: not trusted")
        highest = max(s for s in seen if s <= most) if any(s <= most for s in seen) else 0
    log.lost_records = sorted(set(range(highest + 1)) - seen)
    if log.header is None:
        log.notes.append("file header missing or damaged: data blocks read without the configuration")
    _find_lost_blocks(log, len(data))
    return log


def _take(log: LogFile, data: bytes, r: _Record, path: Path) -> None:
    payload = data[r.offset + _HEADER : r.offset + _HEADER + r.length]
    try:
        if r.type == C["AVC_LOG_FILE_HEADER"]:
            major = int.from_bytes(payload[:2], "little") if len(payload) >= 2 else -1
            if major != C["AVC_LOG_FORMAT_MAJOR"]:
                raise LogFormatError(
                    f"{path}: log format {major}.x; this reader reads {C['AVC_LOG_FORMAT_MAJOR']}.x only"
                )
            log.header = to_dict(_struct("avc_log_file_header_t", payload))
            if log.header["config_size"] < ffi.offsetof("avc_config_t", "step_normalisation") + 4:
                # Written before the field existed (format 3.0): those boards ran the scalar step.
                log.header["controller"]["step_normalisation"] = C["AVC_STEP_SCALAR"]
            if log.header["config_size"] < ffi.offsetof("avc_config_t", "update_block") + 4:
                # Written before block adaptation (format 3.3 or older): every sample.
                log.header["controller"]["update_block"] = 1
        elif r.type == C["AVC_LOG_DATA"]:
            log.blocks.append(_data_block(payload))
        elif r.type == C["AVC_LOG_EVENT"]:
            e = to_dict(_struct("avc_log_event_t", payload))
            e["data"] = payload[ffi.sizeof("avc_log_event_t") :]
            log.events.append(e)
        elif r.type == C["AVC_LOG_DROPOUT"]:
            d = to_dict(_struct("avc_log_dropout_t", payload))
            if d["count"] > 10**9:
                raise ValueError(f"dropout of {d['count']} samples is not plausible")
            log.dropouts.append(d)
        elif r.type == C["AVC_LOG_SYNC"]:
            log.syncs.append(to_dict(_struct("avc_log_sync_t", payload)))
        elif r.type == C["AVC_LOG_END"]:
            log.end = to_dict(_struct("avc_log_end_t", payload))
        else:
            log.unknown_records += 1  # a newer minor version's record: skipped
    except ValueError as exc:
        if isinstance(exc, LogFormatError):
            raise
        log.notes.append(f"record {r.seq} at byte {r.offset}: {exc}; skipped")


def _find_lost_blocks(log: LogFile, file_size: int) -> None:
    # Order by block number; a block number seen twice (duplicate data) is kept once.
    unique: dict[int, DataBlock] = {}
    for b in log.blocks:
        unique.setdefault(b.block, b)
    blocks = [unique[k] for k in sorted(unique)]
    log.blocks = blocks
    for before, after in zip(blocks, blocks[1:], strict=False):
        if after.block > before.block + 1:
            log.lost_blocks.extend(range(before.block + 1, after.block))
            first = before.first_sample + before.n_samples
            log.lost_sample_ranges.append((first, after.first_sample - first))
    # Blocks lost after the last intact one: known from the END record, if it survived and
    # claims no more blocks than the file could hold.
    if log.end is not None and blocks:
        claimed = int(log.end["blocks"])
        most = file_size // (_MIN_RECORD + _DATA)
        if claimed > most:
            log.notes.append(f"END record claims {claimed} blocks, more than the file could hold ({most}): ignored")
        elif claimed > blocks[-1].block + 1:
            log.lost_blocks.extend(range(blocks[-1].block + 1, claimed))
    if blocks and blocks[0].block > 0:
        log.lost_blocks[:0] = list(range(0, blocks[0].block))
