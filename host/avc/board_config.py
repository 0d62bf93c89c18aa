"""Board configuration files for `avc config set`: TOML with a [board] section (rates,
channel map: avc_board_config_t fields) and a [controller] section (ControllerConfig
fields, as in scenario files). Fields not given keep the board's running values
(board) or the core's defaults (controller). Tables come from an FRF npz.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .controller import ConfigError, ControllerConfig
from .link.protocol import to_dict
from .native import ffi
from .schema import ListOf, Num, Spec, check

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

BOARD_FIELDS = [name for name, _ in ffi.typeof("avc_board_config_t").fields if not name.startswith("reserved")]
CONTROLLER_FIELDS = [f.name for f in dataclasses.fields(ControllerConfig)]


class BoardConfigError(ValueError):
    pass


def _unknown(section: str, key: str, known: list[str]) -> BoardConfigError:
    close = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return BoardConfigError(f"[{section}] {key}: unknown setting{hint}; known: {', '.join(known)}")


# The board's fields with their physical ranges (the board checks them again; here the
# user gets the file and the key).
BOARD_SCHEMA: dict[str, Spec] = {
    "fs_hz": Num(1000.0, 200000.0, "Hz"),
    "adc_channels": Num(1, 8, integer=True),
    "n_sensors": Num(1, 8, integer=True),
    "sensor_channel": ListOf(Num(0, 7, integer=True), 1, 8),
    "adc_vref_v": Num(0.5, 5.0, "V"),
    "bias_v": Num(0.0, 5.0, "V"),
    "bias_time_s": Num(0.01, 3600.0, "s"),
    "log_block_samples": Num(1, 64, integer=True),
    "log_sync_blocks": Num(1, 100000, integer=True),
}


def load(path: str | Path, running: Any) -> Any:
    """An avc_msg_config_t from the file, on top of the running one (from get_config)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise BoardConfigError(f"{path}: {exc}") from None
    if not data:
        raise BoardConfigError(f"{path}: sets nothing; give [board] and/or [controller] settings")
    for section, body in data.items():
        if section not in ("board", "controller"):
            raise BoardConfigError(f"{path}: unknown section [{section}]; use [board] and [controller]")
        if not isinstance(body, dict):
            raise BoardConfigError(f"{path}: [{section}] must be a table of settings, not {body!r}")
    msg = ffi.new("avc_msg_config_t *")
    ffi.memmove(msg, ffi.buffer(running), ffi.sizeof("avc_msg_config_t"))
    board = data.get("board", {})
    for key, value in board.items():
        if key not in BOARD_FIELDS:
            raise _unknown("board", key, BOARD_FIELDS)
        problem = check(value, BOARD_SCHEMA[key])
        if problem is not None:
            raise BoardConfigError(f"{path}: [board] {key}: {problem}")
        if key == "sensor_channel":
            for i, ch in enumerate(value):
                msg.board.sensor_channel[i] = int(ch)
        else:
            setattr(msg.board, key, value)
    settings = data.get("controller")
    if settings is not None:
        for key in settings:
            if key not in CONTROLLER_FIELDS:
                raise _unknown("controller", key, CONTROLLER_FIELDS)
        settings = dict(settings)
        settings.setdefault("fs_hz", float(msg.board.fs_hz))
        try:
            c = ControllerConfig(**settings).to_c()
        except ConfigError as exc:
            raise BoardConfigError(f"{path}: [controller] {exc}") from None
        ffi.memmove(ffi.addressof(msg.controller), c, ffi.sizeof("avc_config_t"))
    return msg


def describe(config: Any) -> dict[str, Any]:
    """A get_config answer as plain data (JSON-ready)."""
    out = to_dict(config)
    out["configured"] = bool(out.pop("flags"))
    out["board"].pop("reserved", None)
    return out


def load_table(
    path: str | Path, sensors: list[str] | None = None, actuators: list[str] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(freqs_hz, H (F, rows, cols)) from an npz: `avc identify`'s (key H) or `avc frf`'s,
    or the simulator's export (key secondary, (F, points, candidates), pick names)."""
    from .inputs import open_npz

    with open_npz(path, "a table: avc identify or avc frf output, or an avc plant export") as z:
        if "kind" in z:
            raise z.fail(
                "kind", f"a {z.text('kind')} measurement (avc model measure: m/N), not a secondary path in V/V"
            )
        freqs = z.array("freqs_hz", ndim=1)
        if freqs.size < 2 or np.any(np.diff(freqs) <= 0) or freqs[0] < 0:
            raise z.fail("freqs_hz", "expected at least two strictly increasing frequencies from 0 Hz up")
        # A 0 Hz point (Welch estimates start there) means nothing to a tone controller.
        keep = freqs > 0
        if "H" in z:
            h = z.array("H", ndim=(1, 3), complex_ok=True)
            if h.shape[0] != freqs.size:
                raise z.fail("H", f"{h.shape[0]} rows for {freqs.size} frequencies")
            if h.ndim == 3 and (h.shape[1] > 8 or h.shape[2] > 2):
                raise z.fail("H", f"{h.shape[1]} x {h.shape[2]} paths: the board takes at most 8 sensors x 2 actuators")
            if not np.any(h):
                raise z.fail("H", "every path is zero: the controller would have no direction to adapt in")
            return freqs[keep].astype(float), h[keep]
        if "secondary" not in z:
            raise z.fail(None, "expected key H (avc identify, avc frf) or secondary (avc plant export)")
        points = z.names("point_names")
        cands = z.names("candidate_names")
        sec = z.array("secondary", ndim=3, complex_ok=True)
        if sec.shape != (freqs.size, len(points), len(cands)):
            raise z.fail("secondary", f"shape {sec.shape} does not match ({freqs.size}, {len(points)}, {len(cands)})")
    if not sensors or not actuators:
        raise BoardConfigError(f"{path}: an export needs --sensors and --actuators to pick its rows and columns")
    missing = [s for s in sensors if s not in points] + [a for a in actuators if a not in cands]
    if missing:
        raise BoardConfigError(
            f"{path}: {', '.join(missing)} not in the file (points: {', '.join(points)}; "
            f"candidates: {', '.join(cands)})"
        )
    rows = [points.index(s) for s in sensors]
    cols = [cands.index(a) for a in actuators]
    picked = sec[keep][:, rows][:, :, cols]
    if not np.any(picked):
        raise BoardConfigError(f"{path}: every selected path is zero")
    return freqs[keep].astype(float), picked


def table_rate(path: str | Path) -> float | None:
    """The sample rate a table was measured at (its loop delay is in its phase), if it says."""
    from .inputs import open_npz

    with open_npz(path, "a table") as z:
        return z.scalar("fs_hz", 1.0, 1e7, "Hz") if "fs_hz" in z else None
