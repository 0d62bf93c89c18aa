"""`avc flash`: build and upload the firmware with PlatformIO, then check that the board
that comes back reports the build that was flashed."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
from pathlib import Path

from .link import Board, find_boards


class FlashError(RuntimeError):
    pass


def build_id(root: Path) -> str:
    try:
        out = subprocess.run(
            ["git", "describe", "--always", "--dirty"], cwd=root, capture_output=True, text=True, check=True
        )
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def flash(root: Path, env: str = "teensy41", port: str | None = None, wait_s: float = 20.0) -> dict[str, object]:
    pio = shutil.which("pio") or shutil.which("platformio")
    if pio is None:
        raise FlashError("PlatformIO not found: pip install platformio (it downloads the Teensy platform on first use)")
    expected = build_id(root)
    env_vars = dict(os.environ, AVC_BUILD_ID=expected)
    command = [pio, "run", "-e", env, "-t", "upload"]
    if port:
        command += ["--upload-port", port]
    result = subprocess.run(command, cwd=root, env=env_vars, check=False)
    if result.returncode != 0:
        raise FlashError(f"{' '.join(command)} failed with exit code {result.returncode}")
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline:
        boards = find_boards()
        if boards:
            with Board(port or boards[0].device) as board:
                identity = board.identify()
            if identity["build"] != expected:
                raise FlashError(f"board reports build {identity['build']!r}, flashed {expected!r}")
            return identity
        time.sleep(0.5)
    raise FlashError(f"no Teensy serial port appeared within {wait_s:.0f} s of the upload")
