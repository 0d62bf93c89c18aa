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
MAGIC = 0x32435641  # "AVC2"
HEAD = 16  # magic, type, length, seq, nonce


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
    """Independent walk of an undamaged file: header 16 bytes, payload, CRC."""
    out, at = [], 0
    while at < len(data):
        magic, rtype, length, seq, nonce = struct.unpack_from("<IHHII", data, at)
        assert magic == MAGIC
        end = at + HEAD + length + 4
        assert zlib.crc32(data[at : at + HEAD + length]) == struct.unpack_from("<I", data, at + HEAD + length)[0]
        rec = {"offset": at, "end": end, "type": rtype, "seq": seq, "nonce": nonce, "length": length}
        if rtype == C["AVC_LOG_DATA"]:
            rec["first_sample"], rec["block"], rec["n"] = struct.unpack_from("<QIH", data, at + HEAD)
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
        # A record cut short at the end is the power cut's loss (stale tail), not damage
        # inside the file; zero bytes at its very end cannot be told from a preallocated
        # file's unwritten tail.
        kept = len(data[partial[0]["offset"] : cut].rstrip(b"\x00")) if partial else 0
        assert not log.damaged_ranges
        assert log.stale_tail == kept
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
    major = C["AVC_LOG_FORMAT_MAJOR"]
    target.write_bytes(_rewrite(data, header, lambda body: struct.pack_into("<H", body, HEAD, major + 1)))
    with pytest.raises(LogFormatError, match=f"format {major + 1}.x.*{major}.x only"):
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
    assert log.unwritten_tail % 512 == 0 or log.stale_tail  # whole sectors were written
    assert not log.damaged_ranges and not log.lost_blocks
    samples = log.samples()
    assert np.all(np.diff(samples) == 1)
    # Lost: at most what followed the last whole sector (a sector and the open block),
    # plus what ran between the status request and the kill.
    assert samples[-1] > samples_then - 20000 * 0.2


@pytest.fixture(scope="module")
def two_logs(tmp_path_factory) -> tuple[Path, Path]:
    """An earlier, longer log A and a later log B, each with its own random nonce."""
    folder = tmp_path_factory.mktemp("reused")
    with serving(VirtualBoardOptions(log_dir=folder)) as board, Board(board.port) as link:
        link.log_start("a.avclog")
        time.sleep(1.5)
        link.log_stop()
        link.log_start("b.avclog")
        time.sleep(0.5)
        link.log_stop()
    return folder / "a.avclog", folder / "b.avclog"


def test_an_earlier_files_records_in_reused_clusters_are_never_read_as_this_ones(two_logs, tmp_path: Path) -> None:
    """FAT32 preallocation does not zero the clusters: after a power cut, B's file holds
    B's written sectors and then A's old data at the same offsets. Every A record there
    has a valid CRC; none may be read as B's."""
    a, b = (p.read_bytes() for p in two_logs)
    cut = (len(b) // 2) // 512 * 512  # B's power cut: half its sectors reached the card
    card = b[:cut] + a[cut:]
    target = tmp_path / "b_after_cut.avclog"
    target.write_bytes(card)
    b_recs, a_recs = records(b), records(a)
    assert b_recs[0]["nonce"] != a_recs[0]["nonce"]
    log = read_log(target)
    whole_b = [r for r in b_recs if r["end"] <= cut and r["type"] == C["AVC_LOG_DATA"]]
    assert [blk.block for blk in log.blocks] == [r["block"] for r in whole_b]
    foreign = [r for r in a_recs if r["offset"] >= cut]
    assert log.foreign_records == len(foreign) > 100
    assert not log.lost_records and not log.damaged_ranges and log.nonce == b_recs[0]["nonce"]
    # After B's last whole record: the record the cut split, then A's old data, all of it
    # the stale tail (A was closed cleanly: no zeros).
    own_end = max(r["end"] for r in b_recs if r["end"] <= cut)
    assert log.unwritten_tail == 0 and log.stale_tail == len(card) - own_end


def test_with_its_header_damaged_a_file_is_not_mistaken_for_an_earlier_one(two_logs, tmp_path: Path) -> None:
    """B's file header is damaged, and an earlier log A's first 4 KB (A's intact header
    among them) sit in the middle of B's file: the nonce is still B's, A's records are
    foreign, and every B block outside the spliced range is read."""
    a, b = (p.read_bytes() for p in two_logs)
    card = bytearray(b)
    card[40] ^= 0x10  # inside B's file header
    at = (len(b) // 2) // 512 * 512
    card[at : at + 4096] = a[:4096]
    target = tmp_path / "b_spliced.avclog"
    target.write_bytes(bytes(card))
    b_recs, a_recs = records(b), records(a)
    log = read_log(target)
    assert log.nonce == b_recs[0]["nonce"] != a_recs[0]["nonce"]
    assert log.header is None
    untouched = [r for r in b_recs if r["type"] == C["AVC_LOG_DATA"] and (r["end"] <= at or r["offset"] >= at + 4096)]
    assert [blk.block for blk in log.blocks] == [r["block"] for r in untouched]
    assert log.foreign_records == len([r for r in a_recs if r["end"] <= 4096])


def test_a_duplicated_region_is_reported_and_read_once(clean_log: Path, tmp_path: Path) -> None:
    data = clean_log.read_bytes()
    recs = records(data)
    at = 8192
    dup = data[: at + 4096] + data[at : at + 4096] + data[at + 4096 :]
    target = tmp_path / "dup.avclog"
    target.write_bytes(dup)
    log = read_log(target)
    whole = [r for r in recs if r["offset"] >= at and r["end"] <= at + 4096]
    assert sorted(log.duplicate_records) == [r["seq"] for r in whole]
    assert len(whole) >= 7
    assert [b.block for b in log.blocks] == [r["block"] for r in recs if r["type"] == C["AVC_LOG_DATA"]]
    assert not log.intact
    from avc.cli import main

    assert main(["logs", "check", str(target)]) == 1


def test_clusters_out_of_order_lose_only_the_records_they_cut(clean_log: Path, tmp_path: Path) -> None:
    """Two 4 KB regions swapped: the records that straddle the three region boundaries
    are damaged; everything else is read, and lost records are exactly those."""
    data = clean_log.read_bytes()
    recs = records(data)
    a0, b0 = 4096, 16384
    swapped = data[:a0] + data[b0 : b0 + 4096] + data[a0 + 4096 : b0] + data[a0 : a0 + 4096] + data[b0 + 4096 :]
    target = tmp_path / "swapped.avclog"
    target.write_bytes(swapped)
    log = read_log(target)
    edges = (a0, a0 + 4096, b0, b0 + 4096)
    straddling = sorted(r["seq"] for r in recs if any(r["offset"] < e < r["end"] for e in edges))
    assert log.lost_records == straddling
    assert len(log.lost_records) <= 4
    assert log.out_of_order


def _forge(data: bytes, rtype: int, payload: bytes, seq: int, nonce: int) -> bytes:
    body = struct.pack("<IHHII", MAGIC, rtype, len(payload), seq, nonce) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def test_crafted_records_with_valid_crcs_are_bounded(clean_log: Path, tmp_path: Path) -> None:
    data = clean_log.read_bytes()
    recs = records(data)
    nonce = recs[0]["nonce"]
    end = recs[-1]
    assert end["type"] == C["AVC_LOG_END"]
    # An END record claiming 2^32 - 1 blocks, and a DROPOUT with no payload at all.
    forged_end = _forge(data, C["AVC_LOG_END"], struct.pack("<QII", 1, 0xFFFFFFFF, 0), end["seq"], nonce)
    forged_dropout = _forge(data, C["AVC_LOG_DROPOUT"], b"", end["seq"] + 1, nonce)
    target = tmp_path / "forged.avclog"
    target.write_bytes(data[: end["offset"]] + forged_end + forged_dropout)
    log = read_log(target)
    assert len(log.lost_blocks) == 0
    assert any("END record claims 4294967295 blocks" in n for n in log.notes)
    assert any("DROPOUT" in n or "avc_log_dropout_t" in n for n in log.notes)
    assert not log.dropouts


def test_a_data_record_with_trailing_fields_of_a_newer_minor_version_is_read(clean_log: Path, tmp_path: Path) -> None:
    data = clean_log.read_bytes()
    recs = records(data)
    block = next(r for r in recs if r["type"] == C["AVC_LOG_DATA"])
    payload = data[block["offset"] + HEAD : block["end"] - 4] + b"\x01\x02\x03\x04\x05\x06\x07\x08"
    grown = _forge(data, C["AVC_LOG_DATA"], payload, block["seq"], block["nonce"])
    target = tmp_path / "newer.avclog"
    target.write_bytes(data[: block["offset"]] + grown + data[block["end"] :])
    log, original = read_log(target), read_log(clean_log)
    assert [b.block for b in log.blocks] == [b.block for b in original.blocks]
    np.testing.assert_array_equal(log.blocks[0].adc, original.blocks[0].adc)
    assert not log.notes and not log.lost_records


def test_a_format_1_file_is_refused_by_name(tmp_path: Path) -> None:
    body = struct.pack("<IHHI", 0x52435641, 1, 4, 0) + b"\x01\x00\x00\x00"
    target = tmp_path / "old.avclog"
    target.write_bytes(body + struct.pack("<I", zlib.crc32(body)))
    with pytest.raises(LogFormatError, match="format 1.x"):
        read_log(target)


def test_the_log_is_synced_to_the_card_every_few_blocks_and_names_are_not_overwritten(tmp_path: Path) -> None:
    with serving(VirtualBoardOptions(log_dir=tmp_path)) as board, Board(board.port) as link:
        link.log_start("s.avclog")
        time.sleep(1.0)
        st = link.status()
        # A sync every log_sync_blocks 100 x log_block_samples 20 samples logged (0.1 s at
        # 20 kHz); the status's own record count says how many blocks there were.
        blocks = st.log_records - 1  # the file header
        assert st.log_syncs >= 5 and abs(st.log_syncs - blocks // 101) <= 1
        link.log_stop()
        from avc.link import BoardError

        with pytest.raises(BoardError, match="exists"):
            link.log_start("s.avclog")
        before = (tmp_path / "s.avclog").stat().st_size
        link.log_start("s.avclog", overwrite=True)
        time.sleep(0.1)
        link.log_stop()
        assert (tmp_path / "s.avclog").stat().st_size < before


def test_coefficients_survive_a_configuration_change_mid_log(tmp_path: Path) -> None:
    """One harmonic, then two: the converted log keeps both sets, each in its own shape."""
    from avc.board_config import load
    from avc.logs.convert import to_npz
    from avc_sim.model import load_model
    from avc_sim.runner import MOUNTING_POINTS, build_plant

    plant = build_plant(load_model(None), 20000.0, MOUNTING_POINTS, ("P10",))
    grid = np.linspace(500.0, 5000.0, 200)
    with serving(VirtualBoardOptions(log_dir=tmp_path)) as board, Board(board.port) as link:
        link.write_table(C["AVC_TABLE_SECONDARY"], grid, plant.secondary(grid))
        for harmonics in ("[2500.0]", "[2300.0, 3450.0]"):
            cfg = tmp_path / "c.toml"
            cfg.write_text(
                f'[board]\nn_sensors = 7\n[controller]\nalgorithm = "siso"\nsiso_sensor = "MPB1"\n'
                f"harmonics_hz = {harmonics}\n"
            )
            link.set_config(load(cfg, link.get_config()))
            if harmonics == "[2500.0]":
                link.control("start")
                link.log_start("shapes.avclog")
            time.sleep(0.4)
        link.log_stop()
    log = read_log(tmp_path / "shapes.avclog")
    out = to_npz(log, tmp_path / "shapes.npz")
    with np.load(out) as z:
        shapes = {tuple(s) for s in z["coefficient_shape"]}
        coefficients = z["coefficients"]
    assert shapes == {(1, 1), (1, 2)}
    assert coefficients.shape[1:] == (1, 2, 2)
    # The one-harmonic blocks keep their harmonic; the second slot is NaN, not zero.
    one = np.array([b.coefficients.shape[:2] == (1, 1) for b in log.blocks])
    assert np.all(np.isnan(coefficients[one][:, :, 1])) and np.all(np.isfinite(coefficients[one][:, :, 0]))
    assert np.all(np.isfinite(coefficients[~one]))


def test_a_gear_the_virtual_gearbox_does_not_have_is_refused_by_name_never_fatal(tmp_path: Path) -> None:
    from avc.link import BoardError

    with serving(VirtualBoardOptions(log_dir=tmp_path)) as board, Board(board.port) as link:
        # The virtual board describes the demonstration gearbox (7 gears) in its settings.
        assert link.get_config().board.gearbox.n_gears == 7
        link.set_rpm(2000.0, 7)
        for gear in (8, 10, 11, 255):  # 8..10 within the protocol's limit, beyond this gearbox
            with pytest.raises(BoardError, match=r"gear: a gear of board.gearbox.*allowed 0 .. 7"):
                link.set_rpm(2000.0, gear)
        assert link.status().gear == 7
        before = link.status().samples
        time.sleep(0.2)
        assert link.status().samples > before  # still running


def test_logs_check_passes_only_a_whole_cleanly_closed_log(clean_log: Path, tmp_path: Path) -> None:
    from avc.cli import main

    assert main(["logs", "check", str(clean_log)]) == 0
    data = clean_log.read_bytes()
    cut = tmp_path / "cut.avclog"
    cut.write_bytes(data[: len(data) - 100])  # the END record and a block cut away: a power cut
    assert main(["logs", "check", str(cut)]) == 1
    # Converted all the same, every intact record, and the exit status says what happened.
    assert main(["logs", "convert", str(clean_log), "--to", "npz", "--out", str(tmp_path / "whole.npz")]) == 0
    assert main(["logs", "convert", str(cut), "--to", "npz", "--out", str(tmp_path / "cut.npz")]) == 1
    with np.load(tmp_path / "cut.npz") as z, np.load(tmp_path / "whole.npz") as whole:
        assert 0 < z["adc_volts"].shape[0] < whole["adc_volts"].shape[0]
        np.testing.assert_array_equal(z["adc_volts"], whole["adc_volts"][: z["adc_volts"].shape[0]])


def test_a_format_3_0_header_reads_with_the_scalar_step_its_firmware_ran(clean_log: Path, tmp_path: Path) -> None:
    from avc.native import ffi

    data = clean_log.read_bytes()
    header = records(data)[0]
    assert header["type"] == C["AVC_LOG_FILE_HEADER"]
    assert read_log(clean_log).header["controller"]["step_normalisation"] == C["AVC_STEP_MATRIX"]
    # What a 3.0 board wrote: minor 0, sizeof(avc_config_t) without the field.
    old_size = ffi.offsetof("avc_config_t", "step_normalisation")
    size_at = ffi.offsetof("avc_log_file_header_t", "config_size")

    def as_3_0(body: bytearray) -> None:
        struct.pack_into("<H", body, HEAD + 2, 0)
        struct.pack_into("<I", body, HEAD + size_at, old_size)

    target = tmp_path / "old.avclog"
    target.write_bytes(_rewrite(data, header, as_3_0))
    old, new = read_log(target), read_log(clean_log)
    assert old.header["format_minor"] == 0
    assert old.header["controller"]["step_normalisation"] == C["AVC_STEP_SCALAR"]
    np.testing.assert_array_equal(old.adc_codes(), new.adc_codes())


def test_a_format_3_3_header_reads_as_adapting_every_sample(clean_log: Path, tmp_path: Path) -> None:
    from avc.native import ffi

    data = clean_log.read_bytes()
    header = records(data)[0]
    # A 3.3 board's configuration ends before update_block: the reader sees zeros there.
    old_size = ffi.offsetof("avc_config_t", "update_block")
    size_at = ffi.offsetof("avc_log_file_header_t", "config_size")
    field_at = ffi.offsetof("avc_log_file_header_t", "controller") + old_size

    def as_3_3(body: bytearray) -> None:
        struct.pack_into("<H", body, HEAD + 2, 3)
        struct.pack_into("<I", body, HEAD + size_at, old_size)
        struct.pack_into("<i", body, HEAD + field_at, 0)

    target = tmp_path / "old.avclog"
    target.write_bytes(_rewrite(data, header, as_3_3))
    old = read_log(target)
    assert old.header["format_minor"] == 3
    assert old.header["controller"]["update_block"] == 1
    assert read_log(clean_log).header["format_minor"] == C["AVC_LOG_FORMAT_MINOR"] == 4
