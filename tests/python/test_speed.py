"""Speed sources, host side and end to end: DBC signals decoded by the board's own code
against cantools' decoding, the simulated bench's tachometer edges and CAN frames against
the rpm profile in closed form, scenario and board files with a speed source, and the
virtual board following the bench over CAN through its pty."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import cantools
import numpy as np
import pytest

from avc.binding import dbc_signal, load_dbc
from avc.inputs import InputError
from avc.link import Board, BoardError
from avc.native import ffi, lib
from avc_sim.excitation import Excitation, GearMesh, RpmProfile
from avc_sim.speed import CanBench, SpeedSignals, Tachometer, bench_dbc

# Every kind of signal a bench DBC may hold: both byte orders, signed, scaled and offset,
# across byte boundaries, 1 to 32 bits, standard and extended frames.
DBC = """VERSION ""

NS_ :

BS_:

BU_: Bench AVC

BO_ 291 Mixed: 8 Bench
 SG_ IntelPlain : 0|16@1+ (0.25,0) [0|16383.75] "rpm" AVC
 SG_ IntelSignedCross : 20|12@1- (0.5,10) [-1014|1033.5] "" AVC
 SG_ MotorolaCross : 35|12@0+ (1,0) [0|4095] "" AVC
 SG_ OneBit : 63|1@1+ (1,0) [0|1] "" AVC
 SG_ MotorolaSigned : 55|8@0- (2,-5) [-261|249] "" AVC

BO_ 2566844926 Extended: 8 Bench
 SG_ Wide : 0|32@1+ (0.001,0) [0|4294967.295] "" AVC
 SG_ WideMotorola : 39|32@0- (1,0) [-2147483648|2147483647] "" AVC

BO_ 1024 Short: 3 Bench
 SG_ ShortSpeed : 8|16@1+ (0.125,-100) [-100|8091.875] "rpm" AVC
"""


def board_decode(layout, data: bytes) -> tuple[int, float]:
    c = ffi.new("avc_can_signal_t *")
    layout.fill(c)
    raw = ffi.new("int64_t *")
    value = ffi.new("float *")
    buf = ffi.new("uint8_t[8]", list(data.ljust(8, b"\0")))
    assert lib.avc_can_signal_decode(c, buf, len(data), raw, value) == 0
    err = ffi.new("avc_error_t *")
    assert lib.avc_can_signal_check(c, err) == 0
    return int(raw[0]), float(value[0])


def test_the_boards_decoder_agrees_with_cantools_on_every_kind_of_signal(tmp_path: Path) -> None:
    path = tmp_path / "mixed.dbc"
    path.write_text(DBC)
    db = load_dbc(path)
    rng = np.random.default_rng(3)
    checked = 0
    for message in db.messages:
        for _ in range(200):
            raw: dict[str, int] = {}
            # Random raw values over each signal's whole width, then cantools encodes them.
            for s in message.signals:
                lo = -(1 << (s.length - 1)) if s.is_signed else 0
                hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
                raw[s.name] = int(rng.integers(lo, hi, endpoint=True))
            data = message.encode(raw, scaling=False, strict=False)
            expected = message.decode(data, decode_choices=False)
            for s in message.signals:
                layout = dbc_signal(db, f"{message.name}.{s.name}", str(path))
                got_raw, got_value = board_decode(layout, bytes(data))
                assert got_raw == raw[s.name], s.name
                assert got_value == pytest.approx(float(np.float32(expected[s.name])), rel=1e-6, abs=1e-6), s.name
                checked += 1
    assert checked == 200 * 8


def test_a_signal_the_board_cannot_decode_is_refused_by_name(tmp_path: Path) -> None:
    path = tmp_path / "bad.dbc"
    path.write_text(
        DBC
        + """
BO_ 512 Floats: 8 Bench
 SG_ Real : 0|32@1- (1,0) [0|0] "" AVC

BO_ 513 Big: 8 Bench
 SG_ Huge : 0|64@1+ (1,0) [0|0] "" AVC

SIG_VALTYPE_ 512 Real : 1;
"""
    )
    db = load_dbc(path)
    with pytest.raises(InputError, match="Floats.Real: a floating-point signal"):
        dbc_signal(db, "Floats.Real", str(path))
    with pytest.raises(InputError, match="Big.Huge: 64 bits; the board decodes 1 to 32"):
        dbc_signal(db, "Huge", str(path))
    with pytest.raises(InputError, match=r"no signal 'Speed'; the DBC has .*Mixed.IntelPlain"):
        dbc_signal(db, "Speed", str(path))
    broken = tmp_path / "broken.dbc"
    broken.write_text("BO_ this is not a dbc\n")
    with pytest.raises(InputError, match="broken.dbc: not a DBC file"):
        load_dbc(broken)
    with pytest.raises(InputError, match="nothere.dbc: no such DBC file"):
        load_dbc(tmp_path / "nothere.dbc")


def bench(**kw) -> tuple[SpeedSignals, Excitation]:
    ramp = RpmProfile((0.0, 90.0), (1000.0, 5000.0))
    return SpeedSignals(**kw), Excitation(mesh=GearMesh(gear=3), rpm=ramp)


def test_tachometer_edges_are_the_ramps_shaft_angle_in_closed_form() -> None:
    signals, exc = bench(tachometer=Tachometer(pulses_per_rev=4.0, jitter_s=0.0))
    # Chunked as the simulator asks for them; the same edges as one long request.
    chunks = np.concatenate([signals.edges(exc, t, t + 0.37) for t in np.arange(0.0, 20.0, 0.37)])
    whole = bench(tachometer=Tachometer(pulses_per_rev=4.0, jitter_s=0.0))[0].edges(exc, 0.0, 20.35)
    np.testing.assert_allclose(chunks, whole, rtol=0, atol=1e-12)
    # Revolutions of a linear ramp: 1000/60 t + (4000/90)/120 t^2; edge k at k/4 of them.
    k = np.arange(1, chunks.size + 1)
    a, b = (4000.0 / 90.0) / 120.0, 1000.0 / 60.0
    exact = (-b + np.sqrt(b * b + 4.0 * a * (k / 4.0))) / (2.0 * a)
    np.testing.assert_allclose(chunks, exact, rtol=0, atol=1e-9)
    # A 60 - 2 wheel: two edges of each sixty never come.
    wheel, _ = bench(tachometer=Tachometer(pulses_per_rev=60.0, jitter_s=0.0, missing_teeth=2))
    edges = wheel.edges(exc, 0.0, 6.0)
    revs = exc.rpm.revolutions_at(edges) * 60.0
    assert set(np.round(revs).astype(int) % 60) == set(range(58))
    # Jitter: rms as asked.
    jittered, _ = bench(tachometer=Tachometer(pulses_per_rev=4.0, jitter_s=1e-6))
    moved = jittered.edges(exc, 0.0, 20.35) - whole
    assert 0.8e-6 < float(np.std(moved)) < 1.2e-6


def test_can_frames_carry_the_profile_quantised_aged_and_lossy() -> None:
    signals, exc = bench(can=CanBench(period_s=0.01, latency_s=0.002, loss=0.1), silences=((5.0, 5.5),))
    frames = [f for t in np.arange(0.0, 10.0, 0.25) for f in signals.frames(exc, t, t + 0.25)]
    db = cantools.database.load_file(str(bench_dbc()))
    speed = [f for f in frames if f[1] == db.get_message_by_name("BenchSpeed").frame_id]
    other = [f for f in frames if f[1] == db.get_message_by_name("BenchTorque").frame_id]
    assert 800 < len(speed) < 910  # 1000 sent: the 50 of the 0.5 s silence missing, 10 % of the rest lost
    assert len(other) > 900
    assert not [f for f in frames if 5.0 <= f[0] < 5.5]
    wire = (47 + 64) / 500000
    for arrive, _, extended, data in speed:
        values = db.decode_message("BenchSpeed", data)
        measured = arrive - wire - 0.002
        truth = 1000.0 + 4000.0 / 90.0 * measured
        assert not extended
        assert abs(values["InputShaftSpeed"] - truth) <= 0.125 + 1e-9  # 0.25 1/min resolution
        assert values["EngagedGear"] == 3


def test_a_bench_file_with_a_speed_source_reaches_the_board_as_the_dbc_says(tmp_path: Path) -> None:
    from avc.board_config import BoardConfigError, load
    from avc_sim.kernel import default_board

    running = ffi.new("avc_msg_config_t *")
    running.board = default_board()[0]
    repo = Path(__file__).resolve().parents[2]
    msg = load(repo / "examples" / "bench_can.toml", running)
    sp = msg.board.speed
    assert sp.source == 2 and sp.can_bitrate == 500000
    # BenchSpeed (0x181): InputShaftSpeed 7|16@0+ (0.25,0), EngagedGear 19|4@0+.
    assert (sp.can_speed.frame_id, sp.can_speed.start_bit, sp.can_speed.length) == (0x181, 7, 16)
    assert sp.can_speed.byte_order == 0 and sp.can_speed.scale == 0.25 and sp.can_speed.enabled == 1
    assert (sp.can_gear.start_bit, sp.can_gear.length, sp.can_gear.enabled) == (19, 4, 1)
    assert msg.board.gearbox.n_gears == 7 and msg.board.gearbox.pinion_teeth[2] == 23
    assert list(msg.controller.mesh)[:2] == [1, 1]  # the engaged gear's mesh
    bad = tmp_path / "bad.toml"
    for text, message in [
        ('[speed]\nsource = "can"\ncan_bitrate = 100000\n', r"\[speed\] can_bitrate: expected"),
        ("[speed]\ntimeout_s = 0\n", r"\[speed\] timeout_s: expected"),
        ('[speed]\ndbc = "simulated-bench"\nspeed_signal = "Nope"\n', r"speed_signal: no signal 'Nope'"),
        ('[speed]\nspeed_signal = "BenchSpeed.InputShaftSpeed"\n', r"name the dbc"),
        (
            "[gearbox]\npinion_teeth = [20, 30]\nwheel_teeth = [40]\nfinal_pinion_teeth = 17\nfinal_wheel_teeth = 71\n",
            r"\[gearbox\] wheel_teeth: one wheel per pinion",
        ),
        (
            "[gearbox]\npinion_teeth = [0.5]\nwheel_teeth = [40]\nfinal_pinion_teeth = 17\nfinal_wheel_teeth = 71\n",
            r"\[gearbox\] pinion_teeth",
        ),
        ("[controller]\ngearbox = 3\n", r"describe it once, in the \[gearbox\] section"),
        ('[speed]\nsource = "can"\n[board]\nfs_hz = 100000\n', r"\[board\] fs_hz"),
    ]:
        bad.write_text(text)
        with pytest.raises(BoardConfigError, match=message):
            load(bad, running)


def test_the_speed_bench_meets_its_targets_on_a_steeper_run_up() -> None:
    """The bench at a third of the study's duration (a 133 1/min/s ramp): the same
    targets hold, and a stale 10 Hz reference shows as a loss (the measure can see one)."""
    from avc_sim import bench_speed

    report = bench_speed.measure(30.0)
    rows = {(r["case"], r["order"]): r for r in report["cases"]}
    for order in (1, 2):
        can, tach = rows[("can", order)], rows[("tach", order)]
        assert can["residual_db"] - can["ideal_residual_db"] <= 3.0 and not can["faults"]
        assert tach["residual_db"] - tach["ideal_residual_db"] <= 1.0 and not tach["faults"]
        assert can["residual_db"] < -3.0 and tach["residual_db"] < -3.0  # it did control
        gear = rows[("can-gear-change", order)]
        assert not gear["faults"] and gear["residual_db"] - gear["ideal_residual_db"] <= 3.0
        stale = rows[("can-10hz-stale", order)]
        assert stale["residual_db"] - stale["ideal_residual_db"] > 1.0
        silent = rows[("can-silent", order)]
        assert silent["faults"] == ["SPEED_LOST"]
        assert silent["residual_while_lost_db"] < 1.0  # faded out, never diverged
        assert silent["residual_db"] - silent["ideal_residual_db"] <= 3.0  # back after the restart
    lost = rows[("can-silent", 2)]
    assert 0.0 < lost["speed_lost_after_s"] <= 0.25 + 0.001  # within the configured timeout
    assert lost["running_after_restart"]


def test_the_virtual_board_follows_the_bench_over_can(tmp_path: Path) -> None:
    from avc.virtual_board import VirtualBoardOptions, serving

    with serving(VirtualBoardOptions(log_dir=tmp_path, speed="can")) as vb, Board(vb.port) as link:
        time.sleep(1.0)
        st = link.status()
        board_s = st.samples / 20000.0
        assert st.speed.source == 2 and st.speed.valid == 1 and st.speed.lost == 0
        # The bench's run-up: 1000 1/min + 44.4 1/min per s, read 1.5 s in or so.
        assert abs(st.speed.rpm - (1000.0 + 4000.0 / 90.0 * board_s)) < 3.0
        assert st.speed.gear == 3 and st.speed.foreign_frames > 0
        with pytest.raises(BoardError, match=r"board.speed.source: the speed comes from CAN"):
            link.set_rpm(3000.0)
        with pytest.raises(BoardError, match=r"board.speed.can_gear: the gear comes from CAN"):
            link.set_gear(4)


def test_the_virtual_board_command_line_takes_a_profile_and_refuses_a_bad_one(tmp_path: Path) -> None:
    profile = tmp_path / "profile.csv"
    profile.write_text("time_s,rpm,gear\n0,1500,2\n10,1500,2\n10,2000,9\n")
    out = subprocess.run(
        [sys.executable, "-m", "avc.cli", "virtual-board", "--speed", "tach", "--profile", str(profile)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2
    assert out.stderr.strip().splitlines()[-1] == (f"avc: error: {profile}: line 4: gear 9: expected 0 (neutral) .. 7")
    out = subprocess.run(
        [sys.executable, "-m", "avc.cli", "virtual-board", "--profile", "runup"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode == 2 and "--speed tach or can" in out.stderr


def test_rpm_gear_and_frequencies_reach_the_stream_the_record_and_the_sd_log(tmp_path: Path) -> None:
    """A bench at 2000 1/min that shifts from 3rd to 4th gear 1.5 s in, over CAN; a
    controller on the gear's mesh orders 1 and 2. The frequencies everywhere are the
    gear's teeth x rpm / 60 (23 teeth in 3rd, 29 in 4th), computed here from the counts."""
    from avc.board_config import load
    from avc.link.protocol import C
    from avc.logs import read_log
    from avc.logs.convert import to_npz
    from avc.record import record
    from avc.virtual_board import VirtualBoardOptions, serving
    from avc_sim.model import load_model
    from avc_sim.runner import MOUNTING_POINTS, build_plant, table_grid
    from avc_sim.speed import load_profile

    profile_file = tmp_path / "shift.csv"
    profile_file.write_text("time_s,rpm,gear\n0,2000,3\n1.5,2000,4\n")
    profile = load_profile(profile_file, 7)
    repo = Path(__file__).resolve().parents[2]
    plant = build_plant(load_model(None), 20000.0, MOUNTING_POINTS, ("P10",))
    grid = table_grid(20000.0, 512, [])
    options = VirtualBoardOptions(log_dir=tmp_path / "sd", speed="can", profile=profile)
    with serving(options) as vb, Board(vb.port) as link:
        link.write_table(C["AVC_TABLE_SECONDARY"], grid, plant.secondary(grid))
        link.set_config(load(repo / "examples" / "bench_can.toml", link.get_config()))
        link.log_start("shift.avclog")
        rec = record(link, 2.5, 0x01, 20, tmp_path / "run.npz", progress=False)
        link.log_stop()
        st = link.status()
    assert rec.lost_samples == 0 and st.controller.faults == 0
    teeth = {3: 23.0, 4: 29.0}
    z = np.load(tmp_path / "run.npz")
    assert set(np.unique(z["gear"])) == {3, 4}
    for rpm, gear, freqs in zip(z["rpm"], z["gear"], z["frequencies_hz"], strict=True):
        assert abs(rpm - 2000.0) < 0.2
        np.testing.assert_allclose(freqs, teeth[int(gear)] * rpm / 60.0 * np.array([1.0, 2.0]), rtol=1e-5)
    log = read_log(tmp_path / "sd" / "shift.avclog")
    gears = [b.gear for b in log.blocks]
    assert gears[0] == 3 and gears[-1] == 4 and sorted(gears) == gears  # one shift, up
    for b in log.blocks:
        np.testing.assert_allclose(b.frequencies_hz, teeth[b.gear] * b.rpm / 60.0 * np.array([1.0, 2.0]), rtol=1e-5)
    shifts = [e for e in log.events if e["code"] == C["AVC_EVENT_RPM"]]
    assert len(shifts) == 1
    first_fourth = next(b.first_sample for b in log.blocks if b.gear == 4)
    assert shifts[0]["sample"] <= first_fourth  # the event sits before the first 4th-gear block
    converted = np.load(to_npz(log, tmp_path / "shift.npz"))
    assert converted["block_frequencies_hz"].shape == (len(log.blocks), 2)
    assert set(np.unique(converted["gear"])) == {3, 4}


def test_a_scenario_runs_on_a_missing_tooth_tachometer_and_bad_speed_sections_are_named(tmp_path: Path) -> None:
    from avc.scenario import ScenarioError, load
    from avc_sim.runner import run

    good = tmp_path / "tach.toml"
    good.write_text(
        "[run]\nduration_s = 3.0\ncontrol_on_s = 0.5\n"
        "[excitation]\ngear = 3\nrpm_profile = [[0.0, 2000.0], [3.0, 2300.0]]\ntorque_nm = 150\n"
        '[speed]\nsource = "tach"\ntach_pulses_per_rev = 60\nmissing_teeth = 2\ntach_jitter_s = 2e-6\n'
        '[controller]\nalgorithm = "simo"\nweights = "path"\norders = [1, 2]\ntau_s = 0.05\n'
    )
    loaded = load(str(good))
    result = run(loaded.scenario)
    sp = result.speed_status
    revolutions = float(loaded.scenario.excitation.rpm.revolutions_at(3.0)[0])
    assert sp["valid"] == 1 and sp["lost"] == 0 and sp["jumps"] == 0
    assert abs(sp["missing"] - 2 * revolutions) <= 4  # two teeth a revolution never come
    t = result.coefficient_times_s
    truth = 2000.0 + 100.0 * t
    steady = t > 0.2
    assert np.max(np.abs(result.operating[steady, 0] - truth[steady])) < 1.0
    np.testing.assert_allclose(result.operating[steady, 2], 23.0 * result.operating[steady, 0] / 60.0, rtol=1e-5)
    assert not result.fault_log
    for section, problem in [
        ('[speed]\nsource = "can"\n[controller]\nharmonics_hz = [2500.0]\n', "fixed harmonics_hz"),
        ('[speed]\nsource = "can"\nsilences = [[1.0, 9.0]]\n[controller]\norders = [1]\n', r"silences\[0\]"),
        ('[speed]\nsource = "can"\ndbc = "none.dbc"\nspeed_signal = "A.B"\n[controller]\norders = [1]\n', "none.dbc"),
        ('[speed]\nsource = "belt"\n', r"\[speed\] source"),
        ("[excitation]\nrpm = 2000\ngear_changes = [[1.0, 12]]\n", r"gear_changes\[0\]: gear 12"),
    ]:
        bad = tmp_path / "bad.toml"
        bad.write_text("[run]\nduration_s = 2.0\n[excitation]\ngear = 3\nrpm = 2000\n" + section)
        if section.startswith("[excitation]"):
            bad.write_text("[run]\nduration_s = 2.0\n" + section)
        with pytest.raises(ScenarioError, match=problem):
            load(str(bad))
