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
    with pytest.raises(BoardConfigError, match=r"\[board\] fs_hz: .*bus_pipeline = 1 overlaps .allowed 1000 .. 85251."):
        load(bad, _running())
    for value in ("1", '"yes"'):
        bad.write_text(f"[board]\nbus_pipeline = {value}\n")
        with pytest.raises(BoardConfigError, match=r"\[board\] bus_pipeline: expected true or false"):
            load(bad, _running())


def test_a_scenario_follows_the_board_limits(tmp_path: Path) -> None:
    # 8 frames of 1016.7 ns and 1 us for the interrupt's start; polled, 10.23 us of bus and
    # the 1.5 us sample path (avc bench spi).
    assert highest_board_rate_hz(True) == pytest.approx(1e6 / (8 * 244 / 240 + 1.0), abs=1.0)
    assert highest_board_rate_hz(False) == pytest.approx(85251.0, abs=1.0)
    path = tmp_path / "fast.toml"
    path.write_text("[plant]\nfs_hz = 100000\nbus_pipeline = true\n[run]\nduration_s = 0.1\ncontrol_on_s = 0.05\n")
    assert load_scenario(str(path)).scenario.bus_pipeline
    path.write_text("[plant]\nfs_hz = 100000\n[run]\nduration_s = 0.1\ncontrol_on_s = 0.05\n")
    with pytest.raises(ScenarioError, match=r"\[plant\] fs_hz: 100000 Hz: .*85251 Hz with polled buses"):
        load_scenario(str(path))
