"""The board setting bus_pipeline from the user's side: a board file and a scenario at
100 kHz with 8 channels are taken with it and refused without it (file, section, key and
the limit named), and a wrong kind of value is refused by name."""

from __future__ import annotations

from pathlib import Path

import pytest

from avc.board_config import BoardConfigError, load, to_toml
from avc.native import ffi
from avc.scenario import ScenarioError, highest_board_rate_hz
from avc.scenario import load as load_scenario
from avc_sim.kernel import default_board


def _running() -> object:
    running = ffi.new("avc_msg_config_t *")
    running.board = default_board()[0]
    return running


def test_a_board_file_runs_100_khz_only_with_the_pipelined_buses(tmp_path: Path) -> None:
    good = tmp_path / "fast.toml"
    good.write_text("[board]\nfs_hz = 100000\nadc_channels = 8\nbus_pipeline = true\n")
    msg = load(good, _running())
    assert msg.board.bus_pipeline == 1 and msg.board.fs_hz == 100000
    # `avc config get` writes it back as a flag that `avc config set` takes.
    text = to_toml(msg)
    assert "bus_pipeline = true" in text
    again = tmp_path / "again.toml"
    again.write_text(text)
    assert load(again, _running()).board.bus_pipeline == 1
    bad = tmp_path / "polled.toml"
    bad.write_text("[board]\nfs_hz = 100000\nadc_channels = 8\n")
    with pytest.raises(
        BoardConfigError, match=r"\[board\] fs_hz: .*bus_pipeline = true overlaps .allowed 1000 .. 80000."
    ):
        load(bad, _running())
    for value in ("1", '"yes"'):
        bad.write_text(f"[board]\nbus_pipeline = {value}\n")
        with pytest.raises(BoardConfigError, match=r"\[board\] bus_pipeline: expected true or false"):
            load(bad, _running())


def test_a_scenario_follows_the_board_limits(tmp_path: Path) -> None:
    # 8 frames of 1016.7 ns and 1 us for the interrupt's start (109.49 kHz); polled, 10.23 us
    # of bus and the 1.5 us sample path (85.25 kHz; avc bench spi). Below each, the fastest
    # rate 24 MHz divides by a whole count: 24 MHz / 240 and 24 MHz / 300.
    assert highest_board_rate_hz(True) == 100000
    assert highest_board_rate_hz(False) == 80000
    path = tmp_path / "fast.toml"
    path.write_text("[plant]\nfs_hz = 100000\nbus_pipeline = true\n[run]\nduration_s = 0.1\ncontrol_on_s = 0.05\n")
    assert load_scenario(str(path)).scenario.bus_pipeline
    path.write_text("[plant]\nfs_hz = 100000\n[run]\nduration_s = 0.1\ncontrol_on_s = 0.05\n")
    with pytest.raises(
        ScenarioError,
        match=r"\[plant\] fs_hz: 100000 Hz: .*80000 Hz with polled buses; bus_pipeline = true goes higher",
    ):
        load_scenario(str(path))
    # Rates the sample timer cannot make exactly: a scenario, `avc plant export` and the
    # virtual board refuse them as the board would.
    path.write_text("[plant]\nfs_hz = 20000.5\n[run]\nduration_s = 0.1\ncontrol_on_s = 0.05\n")
    with pytest.raises(
        ScenarioError, match=r"\[plant\] fs_hz: expected a whole number in 5000 .. 200000 Hz, got 20000.5"
    ):
        load_scenario(str(path))
    path.write_text("[plant]\nfs_hz = 33333\n[run]\nduration_s = 0.1\ncontrol_on_s = 0.05\n")
    with pytest.raises(ScenarioError, match=r"\[plant\] fs_hz: 33333 Hz: the board's sample timer makes 24 MHz / n"):
        load_scenario(str(path))
    # Above the pipelined bus limit (109.49 kHz): the limit; under it but not made by the
    # timer: the timer's rule.
    for fs, said in (("110000", "the board runs 8 channels at most at 100000 Hz with pipelined buses$"),
                     ("109489", "the board's sample timer makes 24 MHz / n only")):  # fmt: skip
        path.write_text(f"[plant]\nfs_hz = {fs}\nbus_pipeline = true\n[run]\nduration_s = 0.1\ncontrol_on_s = 0.05\n")
        with pytest.raises(ScenarioError, match=rf"{fs} Hz: {said}"):
            load_scenario(str(path))
    board = tmp_path / "board.toml"
    for fs in ("85251", "85000", "20000.5"):
        board.write_text(f"[board]\nfs_hz = {fs}\n")
        with pytest.raises(BoardConfigError, match=r"\[board\] fs_hz: "):
            load(board, _running())
    import subprocess
    import sys

    for command in (["plant", "export", str(tmp_path / "x.npz")], ["virtual-board", "--seconds", "0.01"]):
        refused = subprocess.run([sys.executable, "-m", "avc.cli", *command, "--fs", "33333"], capture_output=True,
                                 text=True, timeout=120, check=False)  # fmt: skip
        assert refused.returncode == 2
        assert refused.stderr.strip().splitlines() == [
            "avc: error: --fs 33333 Hz: the board's sample timer makes 24 MHz / n only, n whole (20000, 25000, 40000 "
            ".. Hz)"
        ]
    assert not (tmp_path / "x.npz").exists()


def test_a_table_carries_its_loop_latency_and_the_board_refuses_the_other(tmp_path: Path) -> None:
    import numpy as np

    from avc import identify
    from avc.board_cli import _check_table_latency
    from avc.inputs import InputError

    freqs = np.linspace(500.0, 5000.0, 8)
    h = np.ones((8, 1, 1), complex)
    piped, polled, old = tmp_path / "piped.npz", tmp_path / "polled.npz", tmp_path / "old.npz"
    identify.save(piped, freqs, h, 20000.0, [0], bus_pipeline=True)
    identify.save(polled, freqs, h, 20000.0, [0])
    np.savez(old, freqs_hz=freqs, H=h, fs_hz=20000.0)  # a table from before the setting: polled
    _check_table_latency(str(piped), True)
    _check_table_latency(str(polled), False)
    _check_table_latency(str(old), False)
    with pytest.raises(
        InputError, match=r"piped.npz: measured with bus_pipeline = true, the board will run with false"
    ):
        _check_table_latency(str(piped), False)
    with pytest.raises(InputError, match=r"old.npz: measured with bus_pipeline = false, .* with true"):
        _check_table_latency(str(old), True)
    # The board's own staged table is checked on the board (ctest Device.AStagedTable...).
    odd = tmp_path / "odd.npz"
    np.savez(odd, freqs_hz=freqs, H=h, fs_hz=20000.0, bus_pipeline=0.5)
    with pytest.raises(InputError, match=r"odd.npz: key 'bus_pipeline': expected true or false \(1 or 0\), got 0.5"):
        _check_table_latency(str(odd), True)


def test_the_plant_export_gives_the_pipelined_path_and_says_so(tmp_path: Path) -> None:
    import numpy as np

    from avc.board_config import table_pipeline
    from avc_sim.export import export_frf
    from avc_sim.model import load_model

    freqs = np.array([700.0, 2500.0, 4100.0])
    model = load_model()
    polled = export_frf(model, tmp_path / "polled.npz", freqs_hz=freqs)
    piped = export_frf(model, tmp_path / "piped.npz", freqs_hz=freqs, bus_pipeline=True)
    turn = np.exp(-2j * np.pi * freqs * 2 / 20000.0)[:, None, None]
    assert np.allclose(piped["secondary"], polled["secondary"] * turn)
    assert np.array_equal(piped["primary"], polled["primary"])  # the primary path has no loop in it
    assert table_pipeline(tmp_path / "piped.npz") and not table_pipeline(tmp_path / "polled.npz")


def test_a_pipelined_board_controls_at_100_khz(tmp_path: Path) -> None:
    import numpy as np

    from avc.cases import evaluate
    from avc_sim.runner import run

    path = tmp_path / "fast.toml"
    path.write_text(
        "[plant]\nfs_hz = 100000\nbus_pipeline = true\n[run]\nduration_s = 1.0\ncontrol_on_s = 0.2\n"
        '[actuators]\npositions = ["P4"]\n'
        '[excitation]\ntones_hz = [2500]\n[controller]\nalgorithm = "simo"\nweights = "path"\n'
        "harmonics_hz = [2500]\ntau_s = 0.05\n"
    )
    scenario = load_scenario(str(path)).scenario
    result = run(scenario)
    case = evaluate("100 kHz pipelined", scenario, result)
    power = lambda key: 10 * np.log10(sum(10 ** (p[key] / 10) for p in case["points"].values()))  # noqa: E731
    print(
        f"\n100 kHz, 8 channels, pipelined: objective sum {power('before_db'):.1f} -> {power('after_db'):.1f} dB "
        f"(optimum {power('optimum_db'):.1f}); timing violations {result.counters['timing_violations']}"
    )
    assert power("after_db") - power("optimum_db") < 0.5
    assert power("before_db") - power("optimum_db") > 2.0  # there was something to gain
    assert result.counters["timing_violations"] == 0 and result.counters["bus_timeouts"] == 0


def test_the_virtual_board_starts_at_100_khz_only_pipelined(tmp_path: Path) -> None:
    import subprocess
    import sys

    command = [sys.executable, "-m", "avc.cli", "virtual-board", "--fs", "100000", "--log-dir", str(tmp_path / "sd")]
    refused = subprocess.run([*command, "--seconds", "0.01"], capture_output=True, text=True, timeout=120, check=False)
    assert refused.returncode == 2
    assert refused.stderr.strip().splitlines() == [
        "avc: error: --fs 100000 Hz: the board runs 8 channels at most at 80000 Hz with polled buses; --bus-pipeline "
        "(two samples more loop latency) goes higher"
    ]
    ran = subprocess.run(
        [*command, "--bus-pipeline", "--seconds", "0.05", "--fast"], capture_output=True, text=True, timeout=120,
        check=False,
    )  # fmt: skip
    assert ran.returncode == 0, ran.stderr
