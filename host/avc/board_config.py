"""Board configuration files for `avc config set`: TOML with

    [board]       rates, channel map, conditioning, log blocks (avc_board_config_t fields)
    [gearbox]     pinion_teeth = [...], wheel_teeth = [...], final_pinion_teeth, final_wheel_teeth
    [speed]       source = "host" | "tach" | "can", timeout_s, max_rate_rpm_s, tracking_s,
                  tach_pulses_per_rev, tach_glitch_fraction, can_bitrate, can_latency_s,
                  dbc = "bench.dbc" (beside this file; "simulated-bench" for the virtual
                  board's), speed_signal = "Message.Signal", gear_signal = "Message.Signal"
    [controller]  ControllerConfig fields, as in scenario files (orders follow the engaged
                  gear's mesh of [gearbox]: mesh = "gear" | "final" | "teeth")

Fields not given keep the board's running values (board, gearbox, speed) or the core's
defaults (controller). Every value is checked against its range here (file, section and
key named) and again by the board. Tables come from an FRF npz.
"""

from __future__ import annotations

import dataclasses
import difflib
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .controller import ConfigError, ControllerConfig, Gearbox
from .inputs import InputError
from .link.protocol import to_dict
from .native import ffi, lib
from .schema import ListOf, Num, OneOf, Spec, Text, check
from .speed_source import SOURCES, dbc_signal, load_dbc

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

BOARD_FIELDS = [
    name
    for name, _ in ffi.typeof("avc_board_config_t").fields
    if not name.startswith("reserved") and name not in ("gearbox", "speed")
]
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


TEETH = Num(1.0, 1000.0, "teeth")
GEARBOX_SCHEMA: dict[str, Spec] = {
    "pinion_teeth": ListOf(TEETH, 1, 10),
    "wheel_teeth": ListOf(TEETH, 1, 10),
    "final_pinion_teeth": TEETH,
    "final_wheel_teeth": TEETH,
}
SPEED_SCHEMA: dict[str, Spec] = {
    "source": Text(("host", "tach", "can")),
    "timeout_s": Num(0.01, 10.0, "s"),
    "max_rate_rpm_s": Num(1.0, 100000.0, "1/min per s"),
    "tracking_s": Num(0.001, 1.0, "s"),
    "tach_pulses_per_rev": Num(1.0, 1000.0, "pulses per revolution"),
    "tach_glitch_fraction": Num(0.05, 0.9),
    "can_bitrate": OneOf(tuple(Num(b, b, "bit/s", integer=True) for b in (125000, 250000, 500000, 1000000))),
    "can_latency_s": Num(0.0, 0.5, "s"),
    "dbc": Text(),
    "speed_signal": Text(),
    "gear_signal": Text(),
}
SECTIONS = ("board", "gearbox", "speed", "controller")


def _gearbox(body: dict[str, Any], msg: Any, path: Path) -> None:
    for key, value in body.items():
        if key not in GEARBOX_SCHEMA:
            raise _unknown("gearbox", key, list(GEARBOX_SCHEMA))
        problem = check(value, GEARBOX_SCHEMA[key])
        if problem is not None:
            raise BoardConfigError(f"{path}: [gearbox] {key}: {problem}")
    for key in GEARBOX_SCHEMA:
        if key not in body:
            raise BoardConfigError(f"{path}: [gearbox] {key}: missing; a gearbox needs all four keys")
    if len(body["pinion_teeth"]) != len(body["wheel_teeth"]):
        raise BoardConfigError(f"{path}: [gearbox] wheel_teeth: one wheel per pinion ({len(body['pinion_teeth'])})")
    gearbox = Gearbox(
        tuple(body["pinion_teeth"]), tuple(body["wheel_teeth"]), body["final_pinion_teeth"], body["final_wheel_teeth"]
    )
    gearbox.fill(msg.board.gearbox)


def _speed(body: dict[str, Any], msg: Any, path: Path) -> None:
    for key, value in body.items():
        if key not in SPEED_SCHEMA:
            raise _unknown("speed", key, list(SPEED_SCHEMA))
        problem = check(value, SPEED_SCHEMA[key])
        if problem is not None:
            raise BoardConfigError(f"{path}: [speed] {key}: {problem}")
    sp = msg.board.speed
    if "source" in body:
        sp.source = SOURCES[body["source"]]
    for key in ("timeout_s", "max_rate_rpm_s", "tracking_s", "tach_pulses_per_rev", "tach_glitch_fraction"):
        if key in body:
            setattr(sp, key, float(body[key]))
    if "can_latency_s" in body:
        sp.can_latency_s = float(body["can_latency_s"])
    if "can_bitrate" in body:
        sp.can_bitrate = int(body["can_bitrate"])
    names = [k for k in ("speed_signal", "gear_signal") if k in body]
    if names and "dbc" not in body:
        raise BoardConfigError(f"{path}: [speed] {names[0]}: name the dbc the signal is in")
    if "dbc" in body:
        if "speed_signal" not in body:
            raise BoardConfigError(f"{path}: [speed] speed_signal: missing; name it as Message.Signal of the dbc")
        if body["dbc"] == "simulated-bench":
            from avc_sim.speed import bench_dbc

            dbc = bench_dbc()
        else:
            dbc = path.parent / body["dbc"]
        try:
            db = load_dbc(dbc)
            dbc_signal(db, body["speed_signal"], f"{path}: [speed] speed_signal").fill(sp.can_speed)
            if "gear_signal" in body:
                dbc_signal(db, body["gear_signal"], f"{path}: [speed] gear_signal").fill(sp.can_gear)
            else:
                sp.can_gear.enabled = 0
        except InputError as exc:
            raise BoardConfigError(str(exc)) from None


def load(path: str | Path, running: Any) -> Any:
    """An avc_msg_config_t from the file, on top of the running one (from get_config)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise BoardConfigError(f"{path}: {exc}") from None
    if not data:
        raise BoardConfigError(f"{path}: sets nothing; give [board], [gearbox], [speed] and/or [controller] settings")
    for section, body in data.items():
        if section not in SECTIONS:
            raise BoardConfigError(f"{path}: unknown section [{section}]; use {', '.join(f'[{s}]' for s in SECTIONS)}")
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
    if "gearbox" in data:
        _gearbox(data["gearbox"], msg, path)
    if "speed" in data:
        _speed(data["speed"], msg, path)
    # The board's own verdict on the whole set, with the file's names for its fields.
    err = ffi.new("avc_msg_config_error_t *")
    if lib.avc_board_config_check(ffi.addressof(msg, "board"), err) != 0:
        field = ffi.string(err.field).decode()
        inside = field.startswith("board.")
        section, _, key = field.removeprefix("board.").rpartition(".") if inside else ("", "", field)
        where = f"[{section or 'board'}] {key}" if inside else field
        if section in ("speed.can_speed", "speed.can_gear"):
            where = f"[speed] {section.split('.')[1].replace('can_', '')}_signal ({key})"
        detail = ffi.string(err.reason).decode()
        limits = f" (allowed {err.lo:g} .. {err.hi:g})" if err.has_range else ""
        raise BoardConfigError(f"{path}: {where}: {detail}{limits}")
    settings = data.get("controller")
    if settings is not None:
        for key in settings:
            if key == "gearbox":
                raise BoardConfigError(f"{path}: [controller] gearbox: describe it once, in the [gearbox] section")
            if key not in CONTROLLER_FIELDS:
                raise _unknown("controller", key, CONTROLLER_FIELDS)
        settings = dict(settings)
        settings.setdefault("fs_hz", float(msg.board.fs_hz))
        box = msg.board.gearbox
        if box.n_gears > 0 and settings.get("mesh") != "teeth":
            settings.setdefault(
                "gearbox",
                Gearbox(
                    tuple(box.pinion_teeth[i] for i in range(box.n_gears)),
                    tuple(box.wheel_teeth[i] for i in range(box.n_gears)),
                    box.final_pinion_teeth,
                    box.final_wheel_teeth,
                ),
            )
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
