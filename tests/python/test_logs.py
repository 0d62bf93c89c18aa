"""SD logs written by the firmware's own writer (virtual board, real files): everything
intact comes back, and the reader says exactly what was lost. Record boundaries for the
expectations come from a minimal independent parse of the format (shared/README.md)."""

from __future__ import annotations

import struct
import time
import zlib
from pathlib import Path

import numpy as np
import pytest

from avc.link import Board
from avc.logs import LogFormatError, read_log
from avc.native import constants
from avc.virtual_board import VirtualBoardOptions, serving

C = constants()
MAGIC = 0x52435641


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("card")
    with serving(VirtualBoardOptions(log_dir=folder)) as board, Board(board.port) as link:
        link.log_start("run.avclog")
        link.set_rpm(2000.0, gear=2)
        time.sleep(0.4)
        link.set_rpm(2100.0, gear=3)  # an event between blocks
        time.sleep(0.4)
        link.log_stop()
    return folder / "run.avclog"


def records(data: bytes) -> list[dict]:
    """Independent walk of an undamaged file: header 12 bytes, payload, CRC."""
    out, at = [], 0
    while at < len(data):
        magic, rtype, length, seq = struct.unpack_from("<IHHI", data, at)
        assert magic == MAGIC
        end = at + 12 + length + 4
        assert zlib.crc32(data[at : at + 12 + length]) == struct.unpack_from("<I", data, at + 12 + length)[0]
        rec = {"offset": at, "end": end, "type": rtype, "seq": seq}
        if rtype == C["AVC_LOG_DATA"]:
            rec["first_sample"], rec["block"], rec["n"] = struct.unpack_from("<QIH", data, at + 12)
        out.append(rec)
        at = end
    return out


def test_a_clean_log_reads_back_whole(clean_log: Path) -> None:
    data = clean_log.read_bytes()
    recs = records(data)
    log = read_log(clean_log)
    assert log.header is not None and log.header["format_major"] == C["AVC_LOG_FORMAT_MAJOR"]
    assert log.header["board"]["fs_hz"] == 20000.0
    assert log.end is not None and not log.lost_records and not log.damaged_ranges and not log.lost_blocks
    blocks = [r for r in recs if r["type"] == C["AVC_LOG_DATA"]]
    assert [b.block for b in log.blocks] == [r["block"] for r in blocks] == list(range(len(blocks)))
    samples = log.samples()
    assert np.all(np.diff(samples) == 1) and samples.size == log.end["samples"]
    assert 0.6 * 20000 < samples.size < 1.4 * 20000
    rpm_events = [e for e in log.events if e["code"] == C["AVC_EVENT_RPM"]]
    assert len(rpm_events) == 2  # gear 0 -> 2 -> 3
    assert {b.gear for b in log.blocks} >= {2, 3}


def test_a_cut_at_every_byte_of_the_last_records_keeps_every_complete_block(clean_log: Path) -> None:
    data = clean_log.read_bytes()
    recs = records(data)
    start = recs[-4]["offset"]
    for cut in range(start, len(data) + 1):
        part = clean_log.parent / "cut.avclog"
        part.write_bytes(data[:cut])
        log = read_log(part)
        expect = [r["block"] for r in recs if r["type"] == C["AVC_LOG_DATA"] and r["end"] <= cut]
        assert [b.block for b in log.blocks] == expect, cut
        partial = [r for r in recs if r["offset"] < cut < r["end"]]
        # A cut record is damage, except for zero bytes at its very end, which cannot be
        # told from a preallocated file's unwritten tail.
        kept = len(data[partial[0]["offset"] : cut].rstrip(b"\x00")) if partial else 0
        assert log.damaged_ranges == ([(partial[0]["offset"], kept)] if kept else [])
        assert log.unwritten_tail == (cut - partial[0]["offset"] - kept if partial else 0)


def test_bit_flips_lose_exactly_the_blocks_they_hit(clean_log: Path) -> None:
    data = clean_log.read_bytes()
    recs = records(data)
    blocks = [r for r in recs if r["type"] == C["AVC_LOG_DATA"]][:-1]  # the last one: no neighbour after it
    rng = np.random.default_rng(4)
    target = clean_log.parent / "flipped.avclog"
    for _ in range(40):
        damaged = bytearray(data)
        hit_blocks = set()
        for _ in range(int(rng.integers(1, 6))):
            rec = blocks[int(rng.integers(len(blocks)))]
            at = int(rng.integers(rec["offset"], rec["end"]))
            damaged[at] ^= 1 << int(rng.integers(8))
            hit_blocks.add(rec["block"])
        target.write_bytes(bytes(damaged))
        log = read_log(target)
        assert sorted(log.lost_blocks) == sorted(hit_blocks)
        hit_seqs = sorted(r["seq"] for r in blocks if r["block"] in hit_blocks)
        assert log.lost_records == hit_seqs
        # Every sample of the lost blocks is named, and no other.
        lost = sum(count for _, count in log.lost_sample_ranges)
        assert lost == sum(r["n"] for r in blocks if r["block"] in hit_blocks)
        assert len(log.blocks) == len(blocks) + 1 - len(hit_blocks)


def _rewrite(data: bytes, rec: dict, payload_edit, new_type: int | None = None) -> bytes:
    """Change one record and give it a correct CRC again."""
    at, end = rec["offset"], rec["end"]
    body = bytearray(data[at : end - 4])
    if new_type is not None:
        struct.pack_into("<H", body, 4, new_type)
    payload_edit(body)
    return data[:at] + bytes(body) + struct.pack("<I", zlib.crc32(bytes(body))) + data[end:]


def test_unknown_record_types_are_skipped_and_a_newer_major_version_refused(clean_log: Path) -> None:
    data = clean_log.read_bytes()
    recs = records(data)
    event = next(r for r in recs if r["type"] == C["AVC_LOG_EVENT"])
    target = clean_log.parent / "edited.avclog"
    target.write_bytes(_rewrite(data, event, lambda body: None, new_type=77))
    log = read_log(target)
    assert log.unknown_records == 1 and not log.lost_records and not log.damaged_ranges
    header = recs[0]
    target.write_bytes(_rewrite(data, header, lambda body: struct.pack_into("<H", body, 12, 2)))
    with pytest.raises(LogFormatError, match="format 2.x.*1.x only"):
        read_log(target)


def test_damaged_header_still_yields_the_data(clean_log: Path) -> None:
    data = bytearray(clean_log.read_bytes())
    data[40] ^= 0x10  # inside the file header
    target = clean_log.parent / "noheader.avclog"
    target.write_bytes(bytes(data))
    log = read_log(target)
    assert log.header is None and log.lost_records == [0]
    assert any("header" in note for note in log.notes)
    assert len(log.blocks) == len(read_log(clean_log).blocks)


def test_power_cut_leaves_a_readable_file_with_its_unwritten_tail(tmp_path: Path) -> None:
    """The process dies mid-log: the preallocated file keeps its zero tail; everything
    in the written sectors is read, the last record at most is cut."""
    import os
    import signal

    from vboard_helpers import VirtualBoardProcess

    vb = VirtualBoardProcess(tmp_path / "card")
    try:
        with Board(vb.port) as link:
            link.log_start("cut.avclog", preallocate_bytes=4 << 20)
            time.sleep(1.0)
            samples_then = link.status().samples
    finally:
        os.kill(vb.proc.pid, signal.SIGKILL)
        vb.proc.wait()
    path = tmp_path / "card" / "cut.avclog"
    assert path.stat().st_size == 4 << 20
    log = read_log(path)
    assert log.end is None and log.unwritten_tail > 0
    assert log.unwritten_tail % 512 == 0 or log.damaged_ranges  # whole sectors were written
    assert len(log.damaged_ranges) <= 1 and not log.lost_blocks
    samples = log.samples()
    assert np.all(np.diff(samples) == 1)
    # Lost: at most what followed the last whole sector (a sector and the open block),
    # plus what ran between the status request and the kill.
    assert samples[-1] > samples_then - 20000 * 0.2
