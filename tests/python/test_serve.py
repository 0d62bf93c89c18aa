"""One board, several programs: without a server the second program is told the port is
busy; with `avc serve` a monitor and two recordings of different channels and
decimations run at once through the real pty, none loses a sample, and where they share
a channel and a tick they hold the very same code (the board sent it once)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from vboard_helpers import VirtualBoardProcess

from avc.link import Board, BoardError


def avc(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def vboard(tmp_path_factory):
    board = VirtualBoardProcess(tmp_path_factory.mktemp("sd") / "card")
    yield board
    board.stop()


def test_a_second_program_is_told_the_port_is_busy(vboard) -> None:
    with Board(vboard.port):
        result = avc("monitor", "--port", vboard.port, "--count", "1")
    assert result.returncode == 2
    assert "in use by another program" in result.stderr and "avc serve" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def test_avc_serve_shares_the_board_between_a_monitor_and_two_recordings(vboard, tmp_path) -> None:
    server = subprocess.Popen(
        [sys.executable, "-m", "avc.cli", "serve", "--port", vboard.port],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        line = server.stdout.readline() if server.stdout else ""
        assert "socket://127.0.0.1:" in line, line + (server.stderr.read() if server.stderr else "")
        assert avc("rpm", "--port", vboard.port, "3000", "--gear", "3").returncode == 0
        a, b = tmp_path / "a.npz", tmp_path / "b.npz"
        clients = [
            subprocess.Popen(
                [
                    sys.executable,
                    "-m",
                    "avc.cli",
                    "record",
                    "--port",
                    vboard.port,
                    "--seconds",
                    "2",  # the limit (3 x seconds + 5 s) tolerates a board 5.5x slower than real time
                    "--channels",
                    channels,
                    "--decimation",
                    decimation,
                    "--out",
                    str(out),
                    "--json",
                ],
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )  # fmt: skip
            for channels, decimation, out in (("adc0-3", "1", a), ("adc2-7,dac0", "4", b))
        ]
        monitor = avc("monitor", "--port", vboard.port, "--json", "--interval", "0.2", "--count", "5")
        results = [c.communicate(timeout=60) for c in clients]
    finally:
        server.terminate()
        server.communicate(timeout=10)
    for (out, err), c in zip(results, clients, strict=True):
        assert c.returncode == 0, err
        assert json.loads(out)["lost_samples"] == 0
    assert monitor.returncode == 0, monitor.stderr
    snaps = [json.loads(line) for line in monitor.stdout.splitlines()]
    assert len(snaps) == 5 and all(s["speed"]["rpm"] == 3000.0 and s["speed"]["gear"] == 3 for s in snaps)
    assert all(s["board"]["fs_hz"] == 20000.0 and s["board"]["bus_pipeline"] is False for s in snaps)
    with np.load(a) as za, np.load(b) as zb:
        ta, tb = za["tick"], zb["tick"]
        assert ta.size == 2 * 20000 and tb.size == 2 * 5000
        assert np.all(np.diff(ta) == 1) and np.all(np.diff(tb) == 4)
        assert list(za["channel_names"]) == ["adc0", "adc1", "adc2", "adc3"]
        assert list(zb["channel_names"]) == ["adc2", "adc3", "adc4", "adc5", "adc6", "adc7", "dac0"]
        common, ia, ib = np.intersect1d(ta, tb, return_indices=True)
        assert common.size > 1000
        np.testing.assert_array_equal(za["codes"][ia, 2:4], zb["codes"][ib, 0:2])
    # With the server gone the port is free again.
    assert avc("monitor", "--port", vboard.port, "--count", "1").returncode == 0


def test_a_server_address_nobody_listens_on_is_named(tmp_path) -> None:
    with pytest.raises(BoardError, match="is avc serve running"):
        Board("socket://127.0.0.1:1")
