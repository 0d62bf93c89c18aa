"""The board link end to end: the host tools against the virtual board (the firmware's
native build and the simulator behind a real pseudo-terminal), framing cross-checked
between the two implementations, damage on the link, and every error answered."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import serial
from cobs import cobs
from vboard_helpers import FaultyLink, VirtualBoardProcess

from avc.binding import IdentifySettings
from avc.link import Board, BoardError
from avc.link import protocol as proto
from avc.link.protocol import C
from avc.native import ffi, lib


def avc(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, check=False, timeout=timeout
    )


@pytest.fixture(scope="module")
def vboard(tmp_path_factory):
    board = VirtualBoardProcess(tmp_path_factory.mktemp("sd") / "card")
    yield board
    err = board.stop()
    # Whatever the tests sent, the chips saw every data-sheet timing kept.
    assert "chip protocol errors 0, timing violations 0" in err, err


# ---------------------------------------------------------------- framing, both sides


def test_firmware_crc_is_zlib_crc32() -> None:
    rng = np.random.default_rng(1)
    for size in (0, 1, 9, 255, 4096):
        data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
        assert lib.avc_crc32(ffi.from_buffer("uint8_t[]", data), size) == zlib.crc32(data)


def test_firmware_frames_decode_with_the_cobs_package_and_back() -> None:
    rng = np.random.default_rng(2)
    out = ffi.new("uint8_t[]", C["AVC_LINK_MAX_ENCODED"])
    for size in (0, 1, 253, 254, 255, 1000, C["AVC_LINK_MAX_PAYLOAD"]):
        payload = rng.integers(0, 3, size, dtype=np.uint8).tobytes()  # many zeros
        header = ffi.new(
            "avc_frame_header_t *", {"version": C["AVC_PROTOCOL_VERSION"], "kind": 3, "seq": 7, "command": 128}
        )
        n = lib.avc_encode_frame(header, ffi.from_buffer("uint8_t[]", payload), size, out)
        wire = bytes(ffi.buffer(out, n))
        assert wire[-1] == 0 and 0 not in wire[:-1]
        frame = proto.decode(wire[:-1])
        assert (frame.kind, frame.seq, frame.command, frame.payload) == (3, 7, 128, payload)
        # The host's encoder gives the very same bytes.
        assert proto.encode(3, 7, 128, payload) == wire


def test_stream_assembly_extends_ticks_across_the_32_bit_wrap_and_counts_gaps() -> None:
    from avc.link.stream import StreamAssembler

    def frame(first_tick: int, n: int) -> proto.Frame:
        head = proto.pack("avc_msg_stream_data_t", first_tick=first_tick & 0xFFFFFFFF, n_samples=n, decimation=2,
                          channel_mask=0x3)  # fmt: skip
        return proto.Frame(3, 0, 0, 128, 0, head + np.arange(2 * n, dtype=np.uint16).tobytes())

    asm = StreamAssembler(0x3, 2)
    start = (1 << 32) - 6  # three samples before the wrap
    asm(frame(start, 3))
    asm(frame(start + 6, 4))  # across the wrap, contiguous
    asm(frame(start + 6 + 8 + 10, 2))  # five samples (ten ticks) missing
    ticks, values = asm.arrays()
    expected = np.concatenate([start + 2 * np.arange(7), start + 24 + 2 * np.arange(2)])
    np.testing.assert_array_equal(ticks, expected)
    assert asm.lost_samples == 5 and asm.gaps == [(start + 14, 5)] and values.shape == (9, 2)


def test_host_decoder_names_what_is_wrong() -> None:
    good = proto.encode(2, 5, 1, b"abc")[:-1]
    raw = bytearray(cobs.decode(good))
    raw[-1] ^= 1
    with pytest.raises(proto.FrameError, match="crc"):
        proto.decode(cobs.encode(bytes(raw)))
    with pytest.raises(proto.FrameError, match="cobs"):
        proto.decode(b"\x05\x01")
    body = bytearray(cobs.decode(good)[:-4])
    body[0] = 9
    with pytest.raises(proto.FrameError, match="version"):
        proto.decode(cobs.encode(bytes(body) + zlib.crc32(bytes(body)).to_bytes(4, "little")))


# ---------------------------------------------------------------- commands


def test_identify_and_status(vboard) -> None:
    with Board(vboard.port) as board:
        ident = board.identify()
        assert ident["board"] == "virtual-teensy41"
        assert ident["protocol_version"] == C["AVC_PROTOCOL_VERSION"]
        assert ident["fs_hz"] == 20000.0
        a = board.status()
        time.sleep(0.3)
        b = board.status()
        # Real time: about 0.3 s of samples between the two (generous for a loaded machine).
        assert 0.2 * 20000 < b.samples - a.samples < 0.6 * 20000
        assert b.missed_ticks == 0 and b.ring_dropped == 0
        # Sensors carry the simulated housing's noise: levels are measured without a controller.
        assert all(b.level_v2[s] > 0 for s in range(7))


def test_malformed_and_unknown_frames_are_counted_answered_and_not_acted_on(vboard) -> None:
    raw = serial.Serial(vboard.port, timeout=0.2)
    try:

        def exchange(data: bytes, wait: float = 0.3) -> list[proto.Frame]:
            raw.reset_input_buffer()
            raw.write(data)
            time.sleep(wait)
            frames = []
            for chunk in proto.FrameSplitter().feed(raw.read(raw.in_waiting or 1)):
                try:
                    frames.append(proto.decode(chunk))
                except proto.FrameError:
                    pass
            return frames

        def status(seq: int) -> object:
            # A new sequence number each time: a repeated one is a retransmission, answered
            # from the board's cache with the status as it was.
            frames = exchange(proto.encode(C["AVC_KIND_REQUEST"], seq, C["AVC_CMD_STATUS"]))
            answer = [f for f in frames if f.kind == C["AVC_KIND_RESPONSE"] and f.ack == seq]
            return proto.unpack("avc_msg_status_t", answer[0].payload)

        before = status(9000)
        frames = exchange(b"\x11\x22\x33\x00")  # not a frame
        errors = [f for f in frames if f.command == C["AVC_CMD_EVENT_FRAME_ERROR"]]
        assert errors and errors[0].status in (C["AVC_LINK_ERR_COBS"], C["AVC_LINK_ERR_LENGTH"], C["AVC_LINK_ERR_CRC"])
        frames = exchange(proto.encode(C["AVC_KIND_REQUEST"], 9001, 99))
        assert [f.status for f in frames if f.ack == 9001] == [C["AVC_LINK_ERR_UNKNOWN_COMMAND"]]
        frames = exchange(proto.encode(C["AVC_KIND_REQUEST"], 9002, C["AVC_CMD_SET_RPM"], b"\x00" * 3))
        assert [f.status for f in frames if f.ack == 9002] == [C["AVC_LINK_ERR_LENGTH"]]
        bad = bytearray(proto.encode(C["AVC_KIND_REQUEST"], 9003, C["AVC_CMD_CONTROL"], b"\x01\x00\x00\x00"))
        bad[3] ^= 0x40  # damaged: the controller must not start
        exchange(bytes(bad))
        after = status(9004)
        assert after.link.rx_unknown_commands == before.link.rx_unknown_commands + 1
        assert after.link.rx_length_errors == before.link.rx_length_errors + 1
        damaged = lambda s: s.link.rx_crc_errors + s.link.rx_cobs_errors + s.link.rx_length_errors  # noqa: E731
        assert damaged(after) >= damaged(before) + 3
        assert after.controller.state == before.controller.state
    finally:
        raw.close()


def test_a_retransmitted_request_is_answered_again_but_done_once(vboard) -> None:
    raw = serial.Serial(vboard.port, timeout=0.2)
    try:
        name = proto.pack("avc_msg_log_start_t", name="retry.avclog", preallocate_bytes=1 << 20)
        request = proto.encode(C["AVC_KIND_REQUEST"], 31000, C["AVC_CMD_LOG_START"], name)
        raw.reset_input_buffer()
        raw.write(request)
        time.sleep(0.2)
        raw.write(request)  # as if the first answer had been lost
        time.sleep(0.3)
        answers = []
        for chunk in proto.FrameSplitter().feed(raw.read(raw.in_waiting or 1)):
            f = proto.decode(chunk)
            if f.kind == C["AVC_KIND_RESPONSE"] and f.ack == 31000:
                answers.append(f.status)
        assert answers == [C["AVC_LINK_OK"], C["AVC_LINK_OK"]]  # a second start would say "state"
    finally:
        raw.close()
    with Board(vboard.port) as board:
        board.log_stop()
        assert "retry.avclog" in [name for name, _ in board.log_list()]
        log = board.log_read("retry.avclog")
    from avc.logs.reader import read_log

    path = vboard.log_dir / "retry.pulled"
    path.write_bytes(log)
    parsed = read_log(path)
    assert sum(1 for e in parsed.events if e["code"] == C["AVC_EVENT_LOG_START"]) == 1
    assert parsed.end is not None and not parsed.lost_records


def _plant():
    from avc_sim.model import load_model
    from avc_sim.runner import MOUNTING_POINTS, build_plant

    return build_plant(load_model(None), 20000.0, MOUNTING_POINTS, ("P10",))


# The 2nd and 3rd mesh orders of 3rd gear (23 teeth): 2300 and 3450 Hz at 3000 rpm, where
# the actuator at P10 reaches MPB1 (sensor 3) strongly enough to cancel them within its
# voltage limits (the 1st order would need about 150 V there: the guard rightly stops it).
MESH_ORDERS = "[2, 3]"


def _grid() -> np.ndarray:
    """The controller's table: 1024 points with the tones of 3000 rpm exactly on it (the
    paths have modes a few hertz wide; a coarse grid would misplace their phase)."""
    from avc_sim.runner import table_grid

    tones = [3000.0 / 60.0 * 23.0 * float(o) for o in json.loads(MESH_ORDERS)]
    return table_grid(20000.0, 1024, tones)


def _simo_config(board: Board, grid: np.ndarray, algorithm: str = "simo") -> object:
    """A controller on MESH_ORDERS with the exact secondary path staged; SISO on MPB1."""
    from avc.board_config import load

    cfg_file = Path(os.environ.get("TMPDIR", "/tmp")) / f"simo-{os.getpid()}.toml"
    cfg_file.write_text(
        f'[board]\nn_sensors = 7\n[controller]\nalgorithm = "{algorithm}"\nsiso_sensor = "MPB1"\n'
        f"orders = {MESH_ORDERS}\nteeth = 23\ntau_s = 0.05\n"
    )
    plant = _plant()
    board.write_table(C["AVC_TABLE_SECONDARY"], grid, plant.secondary(grid))
    return load(cfg_file, board.get_config())


def test_config_round_trip_and_a_bad_config_leaves_the_running_one(vboard) -> None:
    grid = _grid()
    with Board(vboard.port) as board:
        msg = _simo_config(board, grid)
        board.set_config(msg)
        running = board.get_config()
        assert running.flags == 1 and running.controller.algorithm == C["AVC_ALGO_SIMO"]
        assert running.controller.n_sensors == 7 and list(running.controller.orders)[:2] == [2.0, 3.0]
        freqs, h = board.read_table(C["AVC_TABLE_SECONDARY"])
        np.testing.assert_array_equal(freqs, grid.astype(np.float32))
        np.testing.assert_array_equal(h, _plant().secondary(grid).astype(np.complex64))
        bad = board.get_config()
        bad.controller.tau_s = -1.0
        with pytest.raises(BoardError, match="config.*tau_s"):
            board.set_config(bad)
        bad = board.get_config()
        bad.board.sensor_channel[1] = bad.board.sensor_channel[0]
        with pytest.raises(BoardError, match="range.*sensor_channel"):
            board.set_config(bad)
        kept = board.get_config()
        assert bytes(ffi.buffer(kept)) == bytes(ffi.buffer(running))


def test_a_rate_the_virtual_board_cannot_run_is_refused_without_touching_the_loop(vboard) -> None:
    """The virtual board's plant is built at its start rate: a new fs_hz (valid for a real
    board) is refused with the reason, and the running sample loop keeps its counters (the
    refusal comes before the timer stops)."""
    with Board(vboard.port) as board:
        board.control("stop")
        time.sleep(0.2)
        before = board.status()
        wanted = board.get_config()
        wanted.board.fs_hz = 25000.0
        with pytest.raises(BoardError, match=r"fs_hz.*start rate only: restart it with --fs"):
            board.set_config(wanted, board_only=True)
        after = board.status()
        assert board.get_config().board.fs_hz == 20000.0
        # A restarted loop would count its samples from 0 again.
        assert after.samples > before.samples and after.max_cycles >= before.max_cycles


def test_config_get_writes_toml_that_config_set_takes_back_unchanged(vboard, tmp_path) -> None:
    """examples/bench.toml onto the board, then get -> set -> get: the same text and the
    same bytes on the board, every value the file gave read back by name."""
    import tomllib

    grid = _grid()
    table = tmp_path / "path.npz"
    np.savez(table, freqs_hz=grid, H=_plant().secondary(grid), fs_hz=20000.0)
    bench = Path(__file__).parents[2] / "examples" / "bench.toml"
    assert avc("config", "check", str(bench)).returncode == 0
    result = avc("config", "set", "--port", vboard.port, str(bench), "--secondary", str(table))
    assert result.returncode == 0, result.stderr
    first, second = tmp_path / "first.toml", tmp_path / "second.toml"
    assert avc("config", "get", "--port", vboard.port, "--out", str(first)).returncode == 0
    with Board(vboard.port) as board:
        applied = bytes(ffi.buffer(board.get_config()))
    result = avc("config", "set", "--port", vboard.port, str(first))
    assert result.returncode == 0, result.stderr
    assert avc("config", "get", "--port", vboard.port, "--out", str(second)).returncode == 0
    assert second.read_text() == first.read_text()
    with Board(vboard.port) as board:
        assert bytes(ffi.buffer(board.get_config())) == applied
    given, got = tomllib.loads(bench.read_text()), tomllib.loads(first.read_text())
    for section in ("board", "gearbox", "speed", "controller"):
        for key, value in given[section].items():
            assert got[section][key] == pytest.approx(value), (section, key)
    assert got["controller"]["siso_sensor"] in given["board"]["sensors"]  # names, not indices
    assert got["controller"]["algorithm"] == "simo" and got["speed"]["source"] == "host"


def test_a_table_longer_than_the_board_holds_is_thinned_with_its_cost_stated(vboard, tmp_path) -> None:
    """An `avc frf`-sized table (5901 points) goes to the board as 1024 of its own points,
    and config set says what the board's interpolation between them misses: checked with
    the controller's own table reading (the C core), not the tool's model of it."""
    import re

    grid = np.linspace(100.0, 6000.0, 5901)
    exact = _plant().secondary(grid)
    table = tmp_path / "long.npz"
    np.savez(table, freqs_hz=grid, H=exact, fs_hz=20000.0)
    bench = Path(__file__).parents[2] / "examples" / "bench.toml"
    result = avc("config", "set", "--port", vboard.port, str(bench), "--secondary", str(table))
    assert result.returncode == 0, result.stderr
    said = re.search(r"long.npz: 5901 points, more than the board's 1024: kept 1024 .* at the 4877 left out it is "
                     r"off by at most (-[0-9]+) dB re each path's peak, and by ([0-9.]+) dB and ([0-9.]+) degrees "
                     r"where a path is within 20 dB of its peak", result.stderr)  # fmt: skip
    assert said, result.stderr
    with Board(vboard.port) as board:
        freqs, h = board.read_table(C["AVC_TABLE_SECONDARY"])
    assert freqs.size == 1024 and freqs[0] == np.float32(100.0) and freqs[-1] == np.float32(6000.0)
    index = np.searchsorted(grid.astype(np.float32), freqs)
    np.testing.assert_array_equal(grid.astype(np.float32)[index], freqs)  # measured points, not resampled
    np.testing.assert_array_equal(h, exact[index].astype(np.complex64))

    from avc.binding import NativeTable

    def firmware_reading(kept: np.ndarray, at_hz: np.ndarray) -> np.ndarray:
        """The controller's own TransferTable (the C core through its ABI) read at at_hz."""
        native = NativeTable(grid[kept], exact[kept], exact.shape[1:], "secondary")
        at = np.ascontiguousarray(at_hz, dtype=np.float32)
        real = np.zeros((at.size, *exact.shape[1:]), np.float32)
        imag = np.zeros_like(real)
        err = ffi.new("avc_error_t *")
        code = lib.avc_table_interpolate(native.view, exact.shape[1], exact.shape[2], ffi.from_buffer("float[]", at),
                                         at.size, ffi.from_buffer("float[]", real), ffi.from_buffer("float[]", imag),
                                         err)  # fmt: skip
        assert code == 0
        return real.astype(float) + 1j * imag

    def missed(kept: np.ndarray) -> tuple[float, float, float]:
        """The board's reading at every point left out: worst error re each path's peak
        (dB), and the worst level (dB) and phase (degrees) error where a path is within
        20 dB of its peak."""
        out = np.setdiff1d(np.arange(grid.size), kept)
        reading = firmware_reading(kept, grid[out])
        worst = level_db = phase_deg = 0.0
        for r in range(exact.shape[1]):
            path = exact[:, r, 0]
            peak = np.abs(path).max()
            guess, truth = reading[:, r, 0], path[out]
            worst = max(worst, float(np.abs(guess - truth).max() / peak))
            near = np.abs(truth) >= 0.1 * peak
            ratio = guess[near] / truth[near]
            level_db = max(level_db, float(np.abs(20 * np.log10(np.abs(ratio))).max()))
            phase_deg = max(phase_deg, float(np.abs(np.degrees(np.angle(ratio))).max()))
        return 20 * np.log10(worst), level_db, phase_deg

    worst, level_db, phase_deg = missed(index)
    assert float(said.group(1)) == pytest.approx(worst, abs=0.5)
    assert float(said.group(2)) == pytest.approx(level_db, abs=0.005)
    assert float(said.group(3)) == pytest.approx(phase_deg, abs=0.05)
    # Evenly spaced points of the same number miss the paths' narrow modes by far more.
    even = missed(np.round(np.linspace(0, grid.size - 1, 1024)).astype(int))
    print(f"\nthinned 5901 -> 1024: {worst:.0f} dB re peak, near peaks {level_db:.2f} dB {phase_deg:.1f} deg; "
          f"evenly spaced: {even[0]:.0f} dB, {even[1]:.2f} dB {even[2]:.1f} deg")  # fmt: skip
    assert worst < even[0] - 6.0 and phase_deg < 0.5 * even[2]


def test_a_refused_config_set_leaves_no_table_for_a_later_one(vboard, tmp_path) -> None:
    """A table the board refuses with its configuration (3 x 1 paths for 7 sensors) is
    dropped: a later config set without a table cannot take it, and the running
    configuration stays as it was."""
    grid = _grid()
    bench = Path(__file__).parents[2] / "examples" / "bench.toml"
    table = tmp_path / "path.npz"
    np.savez(table, freqs_hz=grid, H=_plant().secondary(grid), fs_hz=20000.0)
    assert avc("config", "set", "--port", vboard.port, str(bench), "--secondary", str(table)).returncode == 0
    with Board(vboard.port) as board:
        running = bytes(ffi.buffer(board.get_config()))
    narrow = tmp_path / "narrow.npz"
    np.savez(narrow, freqs_hz=grid, H=_plant().secondary(grid)[:, :3], fs_hz=20000.0)
    refused = avc("config", "set", "--port", vboard.port, str(bench), "--secondary", str(narrow))
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines() == [
        f"avc: error: {bench}: the board kept its running configuration and dropped the tables sent with it: "
        "set_config: range (secondary_path: staged table's rows x cols differ from n_sensors x n_actuators)"
    ]
    with Board(vboard.port) as board:
        assert bytes(ffi.buffer(board.get_config())) == running
        with pytest.raises(BoardError, match="not_found"):
            board.read_table(C["AVC_TABLE_SECONDARY"])
    again = avc("config", "set", "--port", vboard.port, str(bench))
    assert again.returncode == 2 and "secondary_path" in again.stderr, again.stderr
    assert avc("config", "set", "--port", vboard.port, str(bench), "--secondary", str(table)).returncode == 0


def test_config_check_names_what_the_board_would_refuse(tmp_path) -> None:
    bench = (Path(__file__).parents[2] / "examples" / "bench.toml").read_text()
    bad = tmp_path / "bad.toml"
    for old, new, message in [
        ('"MPB4"]', '"MP B4"]', "[board] sensors[6]: letters, digits"),
        ('sensor_unit = ["V", "V", "V", "V", "V", "V", "V"]', 'sensor_unit = ["V"]', "1 values for 7 sensors"),
        ("sensor_v_per_unit = [0, 0, 0, 0, 0, 0, 0]", "sensor_v_per_unit = [0, 0, 0, 0, 0, 0, -1]", "item 6"),
        ('algorithm = "simo" ', 'algorithm = "siso"\nsiso_sensor = "MPB9"\n#', "MPB9"),
        ("gear = 3 ", "gear = 9 ", "gears 1..7"),
        ("v_max = 120.0", "v_max = 20.0", "v_dc"),
        ('actuators = ["P10"]', 'actuators = ["P10", "P10"]', "names repeat"),
        ("final_pinion_teeth = 17", "final_pinion_teeth = 17.5", "a whole number in 1 .. 1000 teeth, got 17.5"),
        ('sensors = ["MPF1"', 'sensors = [""', "[board] sensors[0]: '': a name of 1 to 11"),
        ('actuators = ["P10"]', 'actuators = ["mpb4"]', "'mpb4' is a sensor's name too"),
        ('"MPB4"]', '"rpm"]', "'rpm' is the name of another channel"),
        ('sensor_unit = ["V", "V"', 'sensor_unit = ["m/s^2", "V"', "sensor_v_per_unit[0]: 0 reads the sensor in volts"),
    ]:
        assert old in bench, old
        bad.write_text(bench.replace(old, new))
        result = avc("config", "check", str(bad))
        assert result.returncode == 2 and message in result.stderr, (new, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1 and str(bad) in result.stderr
    # A file an editor saved with a byte-order mark is read as the same file.
    bad.write_bytes(b"\xef\xbb\xbf" + bench.encode())
    assert avc("config", "check", str(bad)).returncode == 0


def _tone_levels(board: Board, channel: int, freqs: list[float], seconds: float = 0.5) -> np.ndarray:
    """Amplitudes (V) of the given tones on one ADC channel, from the live stream."""
    from avc.link.stream import StreamAssembler

    assembler = StreamAssembler(1 << channel, 1)
    board.subscribe(assembler)
    board.stream(1 << channel, 1)
    while assembler.samples < seconds * 20000:
        time.sleep(0.05)
    board.stream(0, 1)
    board.unsubscribe(assembler)
    _, codes = assembler.arrays()
    x = codes[: int(seconds * 20000), 0] * (2.5 / 4096)
    t = np.arange(x.size) / 20000.0
    return np.array([2 * abs(np.mean(x * np.exp(-2j * np.pi * f * t))) for f in freqs])


def _run_control(board: Board) -> tuple[np.ndarray, Any]:
    """3rd gear at 3000 rpm: tone levels at MPB1 before and after 2 s of control (dB), and
    the status at the end."""
    tones = [2300.0, 3450.0]
    board.set_rpm(3000.0, gear=3)
    time.sleep(0.3)
    before = _tone_levels(board, 3, tones)
    board.control("start")
    time.sleep(2.0)
    after = _tone_levels(board, 3, tones)
    st = board.status()
    board.control("stop")
    board.set_rpm(0.0, gear=0)
    return 20 * np.log10(after / before), st


def test_control_through_the_link_cancels_the_mesh_orders(vboard) -> None:
    """Configure, set the speed, start: the firmware controls the simulated gearbox, and
    the streamed sensor shows the tones gone."""
    with Board(vboard.port) as board:
        board.set_config(_simo_config(board, _grid(), "siso"))
        reduction_db, st = _run_control(board)
    c = st.controller
    assert c.state == C["AVC_STATE_RUNNING"] and c.faults == 0
    assert np.all(reduction_db < -20.0), reduction_db


def test_an_identification_the_host_gives_up_on_stops_on_the_board(vboard, monkeypatch) -> None:
    """Ctrl-C (or a host timeout) during avc identify stops the board's sweep: the
    actuator is no longer driven and the next identification may start."""
    from avc import identify

    def interrupted(_s: float) -> None:
        raise KeyboardInterrupt

    with Board(vboard.port) as board:
        settings = IdentifySettings(points=50, settle_s=0.5, measure_s=0.5)
        monkeypatch.setattr(identify.time, "sleep", interrupted)
        with pytest.raises(KeyboardInterrupt):
            identify.run(board, settings, progress=False)
        monkeypatch.undo()
        deadline = time.monotonic() + 5
        while board.ident_status().state == C["AVC_IDENT_RUNNING"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert board.ident_status().state == C["AVC_IDENT_ABORTED"]


def test_identify_apply_gives_the_controller_the_measured_path(vboard) -> None:
    """Configure with a path 150 degrees wrong (control would diverge), identify on the
    board with --apply at the two mesh tones, then control: the measured path is used."""
    from avc.board_config import load

    grid = _grid()
    cfg_file = Path(os.environ.get("TMPDIR", "/tmp")) / f"siso-{os.getpid()}.toml"
    cfg_file.write_text(
        f'[board]\nn_sensors = 7\n[controller]\nalgorithm = "siso"\nsiso_sensor = "MPB1"\n'
        f"orders = {MESH_ORDERS}\nteeth = 23\ntau_s = 0.05\n"
    )
    with Board(vboard.port) as board:
        board.set_rpm(0.0, gear=0)
        board.write_table(C["AVC_TABLE_SECONDARY"], grid, _plant().secondary(grid) * np.exp(1j * np.radians(150)))
        board.set_config(load(cfg_file, board.get_config()))
    result = avc(
        "identify",
        "--port",
        vboard.port,
        "--points",
        "2",
        "--linear",
        "--f-start",
        "2300",
        "--f-stop",
        "3450",
        "--amplitude",
        "30",
        "--apply",
        "--out",
        str(cfg_file.with_suffix(".npz")),
        "--json",
    )
    assert result.returncode == 0, result.stderr
    with Board(vboard.port) as board:
        assert board.ident_status().apply_result == 1
        reduction_db, st = _run_control(board)
    assert st.controller.state == C["AVC_STATE_RUNNING"] and st.controller.faults == 0
    assert np.all(reduction_db < -20.0), reduction_db


def test_on_board_identification_matches_the_plant(vboard, tmp_path) -> None:
    with Board(vboard.port) as board:
        board.set_rpm(0.0, gear=0)  # gearbox at rest: identify without the mesh tones
    out = tmp_path / "path.npz"
    result = avc(
        "identify",
        "--port",
        vboard.port,
        "--points",
        "30",
        "--f-start",
        "400",
        "--f-stop",
        "5000",
        "--amplitude",
        "30",
        "--out",
        str(out),
        "--json",
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "path.png").is_file()
    with np.load(out) as z:
        freqs, h = z["freqs_hz"], z["H"]
    assert h.shape == (30, 7, 1)
    exact = _plant().secondary(freqs)
    strong = np.abs(exact) > 0.1 * np.abs(exact).max(axis=0, keepdims=True)
    db = 20 * np.log10(np.abs(h[strong]) / np.abs(exact[strong]))
    deg = np.degrees(np.angle(h[strong] / exact[strong]))
    assert np.median(np.abs(db)) < 0.3 and np.percentile(np.abs(db), 90) < 1.0
    assert np.median(np.abs(deg)) < 2.0 and np.percentile(np.abs(deg), 90) < 6.0


def test_logs_list_pull_convert_through_the_cli(vboard, tmp_path) -> None:
    with Board(vboard.port) as board:
        board.log_start("cli.avclog")
        board.set_rpm(2500.0, gear=2)
        time.sleep(1.0)
        board.log_stop()
    listed = avc("logs", "list", "--port", vboard.port, "--json")
    assert listed.returncode == 0, listed.stderr
    assert "cli.avclog" in [f["name"] for f in json.loads(listed.stdout)]
    pulled = avc("logs", "pull", "--port", vboard.port, "cli.avclog", "--out", str(tmp_path), "--json")
    assert pulled.returncode == 0, pulled.stderr
    assert (tmp_path / "cli.avclog").read_bytes() == (vboard.log_dir / "cli.avclog").read_bytes()
    conv = avc("logs", "convert", str(tmp_path / "cli.avclog"), "--to", "npz", "--json")
    assert conv.returncode == 0, conv.stderr
    with np.load(tmp_path / "cli.npz") as z:
        samples = z["sample"]
        assert np.all(np.diff(samples) == 1)  # nothing lost, nothing repeated
        assert 0.8 * 20000 < samples.size < 1.6 * 20000
        assert z["adc_codes"].shape == (samples.size, 8)
        meta = json.loads(str(z["metadata"]))
        assert meta["header"]["board"]["fs_hz"] == 20000.0
        assert z["rpm"][-1] == 2500.0 and z["gear"][-1] == 2
    csv = avc("logs", "convert", str(tmp_path / "cli.avclog"), "--to", "csv")
    assert csv.returncode == 0, csv.stderr
    lines = (tmp_path / "cli.csv").read_text().splitlines()
    assert lines[0].startswith("# avc log") and lines[3].startswith("sample,time_s,adc0_V")
    assert len(lines) == 4 + samples.size


def test_config_set_rejects_a_file_naming_the_bad_setting(vboard, tmp_path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nalgoritm = 'simo'\n")
    result = avc("config", "set", "--port", vboard.port, str(bad))
    assert result.returncode == 2
    assert "algoritm" in result.stderr and "did you mean 'algorithm'" in result.stderr


# ---------------------------------------------------------------- the link under stress


def test_sixty_seconds_of_all_channels_at_20khz_lose_no_sample(vboard, tmp_path) -> None:
    out = tmp_path / "rec.npz"
    result = avc(
        "record", "--port", vboard.port, "--seconds", "60", "--channels", "adc0-7,dac0-1", "--out", str(out), "--json"
    )
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads(result.stdout)
    assert summary["lost_samples"] == 0 and summary["board_stream_dropped"] == 0
    with np.load(out) as z:
        ticks = z["tick"]
        assert ticks.size == 60 * 20000
        assert np.all(np.diff(ticks) == 1)
        assert z["codes"].shape == (60 * 20000, 10)


def test_one_percent_damaged_bytes_cost_only_the_damaged_frames(vboard) -> None:
    link = FaultyLink(vboard.port, rate=0.01, seed=3)
    try:
        board = Board(link.port, timeout_s=0.3, retries=40)
        with board:
            grid = _grid()
            link.enabled = False
            board.set_config(_simo_config(board, grid))
            board.set_rpm(3000.0, gear=3)
            board.control("start")
            before = board.status()
            # Small stream frames so some survive; a 2 KB frame rarely would at 1 %. Every 10th
            # sample, so the run stays under the 65536 frames after which sequence numbers wrap.
            board.stream(0x0003, 10, max_samples=4)
            link.enabled = True
            # At least 8 s and 20 answered pairs: a loaded machine answers more slowly (retries
            # after deferred answers), and the count, not the time, is what the test needs.
            t_start = time.monotonic()
            answers = 0
            while (time.monotonic() < t_start + 8.0 or answers < 20) and time.monotonic() < t_start + 100.0:
                board.set_rpm(3000.0, gear=3)  # requests keep working, with retries
                assert board.identify()["board"] == "virtual-teensy41"
                answers += 1
            link.enabled = False
            board.stream(0, 1)
            time.sleep(0.5)
            after = board.status()  # the same session recovers: no restart, first try
            retries_before = board.counters.retries
            st2 = board.status()
            assert board.counters.retries == retries_before
    finally:
        link.close()
    assert answers >= 20, f"{answers} request pairs answered in 100 s"
    # Every frame the link damaged is missing on the host. The only others missing are the
    # board's own: stream or event frames it dropped for want of transmit room (a loaded
    # machine reads the port late), and answers that waited for room and came after later
    # frames. Each of those consumed a sequence number, so the host saw the gap.
    assert len(link.lost_frames) > 50
    lost = set(link.lost_seqs())
    missing = set(board.counters.missing)
    assert lost <= missing
    board_dropped = st2.link.tx_dropped_frames - before.link.tx_dropped_frames
    board_deferred = st2.link.tx_deferred_answers - before.link.tx_deferred_answers
    assert link.frame_index + board_dropped < 0x10000, "sequence numbers wrapped: the sets would not count"
    assert board_dropped <= len(missing - lost) <= board_dropped + board_deferred, (
        sorted(missing - lost), board_dropped, board_deferred)  # fmt: skip
    print(
        f"\nlink at 1 %: {link.damaged_down} bytes damaged board->host, {len(link.lost_seqs())} frames spoiled, "
        f"{board.counters.seq_gaps} missing on the host ({len(missing - lost)} of them dropped or deferred by the "
        f"board: {board_dropped} dropped, {board_deferred} deferred), {board.counters.frames} good; "
        f"{link.damaged_up} bytes damaged host->board, {after.link.rx_crc_errors + after.link.rx_cobs_errors} "
        f"counted by the board; {answers} request pairs answered, {board.counters.retries} retries"
    )
    damaged = sum(board.counters.errors[k] for k in ("crc", "cobs", "length", "version"))
    assert damaged > 0
    # The board counted the requests that reached it damaged.
    board_damaged = after.link.rx_crc_errors + after.link.rx_cobs_errors + after.link.rx_length_errors
    assert board_damaged > 0 and link.damaged_up > 0
    # Control carried on through all of it.
    assert st2.controller.state == C["AVC_STATE_RUNNING"] and st2.missed_ticks == 0
    with Board(vboard.port) as clean:
        clean.control("stop")


def test_flash_without_platformio_says_what_to_install(tmp_path) -> None:
    env = dict(os.environ, PATH=str(tmp_path))  # no pio, no platformio on the path
    result = subprocess.run([sys.executable, "-m", "avc.cli", "flash"], capture_output=True, text=True, env=env,
                            check=False, timeout=120)  # fmt: skip
    assert result.returncode == 1
    assert "PlatformIO not found" in result.stderr and "pip install platformio" in result.stderr


def test_devices_picks_teensy_serial_ports_by_usb_id(monkeypatch) -> None:
    from types import SimpleNamespace

    from avc.link import discovery

    ports = [
        SimpleNamespace(vid=0x16C0, pid=0x0483, device="/dev/ttyACM1", serial_number="123", description="Teensy"),
        SimpleNamespace(vid=0x0403, pid=0x6001, device="/dev/ttyUSB0", serial_number="A1", description="FTDI"),
        SimpleNamespace(vid=0x16C0, pid=0x0478, device="/dev/hidraw0", serial_number="", description="HalfKay"),
        SimpleNamespace(vid=0x16C0, pid=0x048B, device="/dev/ttyACM0", serial_number="9", description="Teensy dual"),
        SimpleNamespace(vid=None, pid=None, device="/dev/ttyS0", serial_number=None, description="n/a"),
    ]
    monkeypatch.setattr(discovery.list_ports, "comports", lambda: ports)
    found = discovery.find_boards()
    assert [(b.device, b.usb_type) for b in found] == [("/dev/ttyACM0", "dual serial"), ("/dev/ttyACM1", "serial")]
