"""--help says what every option takes: each option of every command shows a text, a
default or a range (the board's drive amplitude among them), and scripts' runs leave no
files where they were not asked for."""

from __future__ import annotations

import argparse
import subprocess
import sys

from avc.cli import build_parser
from avc.cli_types import HelpFormatter


def _commands(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, parser
    for action in parser._actions:  # noqa: SLF001 - argparse has no public walk
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            for name, sub in action.choices.items():
                yield from _commands(sub, (*path, name))


def test_every_option_of_every_command_says_what_it_takes() -> None:
    silent = []
    commands = list(_commands(build_parser()))
    assert len(commands) > 40
    for path, parser in commands:
        formatter = HelpFormatter(prog="avc")
        for action in parser._actions:  # noqa: SLF001
            if isinstance(action, argparse._SubParsersAction | argparse._HelpAction):  # noqa: SLF001
                continue
            if not action.option_strings:
                continue
            text = formatter._get_help_string(action) or ""  # noqa: SLF001
            if not text.strip():
                silent.append(f"avc {' '.join(path)} {action.option_strings[0]}")
    assert not silent, silent


def test_help_shows_defaults_units_and_ranges() -> None:
    def helptext(*args: str) -> str:
        out = subprocess.run([sys.executable, "-m", "avc.cli", *args, "--help"], capture_output=True, text=True)
        assert out.returncode == 0, out.stderr
        return " ".join(out.stdout.split())

    ident = helptext("identify")
    assert "drive amplitude, amplifier volts (0.001 .. 500 V; default 20.0)" in ident
    assert "--f-stop F_STOP 1 .. 100000 Hz; default 6000.0" in ident
    assert "input shaft speed, 1/min (0 .. 30000 1/min)" in helptext("rpm")
    version = subprocess.run([sys.executable, "-m", "avc.cli", "--version"], capture_output=True, text=True)
    assert version.returncode == 0 and version.stdout.startswith("avc ")


def test_a_json_run_of_the_conditioning_design_writes_no_plot(tmp_path) -> None:
    out = subprocess.run(
        [sys.executable, "-m", "avc.cli", "design", "conditioning", "--json"], capture_output=True, text=True,
        cwd=tmp_path,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    assert list(tmp_path.iterdir()) == []
    asked = subprocess.run(
        [sys.executable, "-m", "avc.cli", "design", "conditioning", "--json", "--plot", "c.png"],
        capture_output=True, text=True, cwd=tmp_path,
    )  # fmt: skip
    assert asked.returncode == 0 and (tmp_path / "c.png").stat().st_size > 1000
