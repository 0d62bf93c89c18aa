"""Board configuration files for `avc config set`, `avc config check` and `avc config get`:
TOML with

    [board]       rates, channel map, conditioning, log blocks (avc_board_config_t fields);
                  sensors = ["MPF1", ...] (names, in sensor order; n_sensors follows),
                  sensor_channel = [...] (the ADC channel of each), sensor_unit = ["m/s^2", ...],
                  sensor_v_per_unit = [...] (sensitivity at the ADC pin, V per unit; 0: volts),
                  actuators = ["P10"] (names; the controller drives one per name, DAC A then B)
    [gearbox]     pinion_teeth = [...], wheel_teeth = [...], final_pinion_teeth, final_wheel_teeth
    [speed]       source = "host" | "tach" | "can", timeout_s, max_rate_rpm_s, tracking_s,
                  tach_pulses_per_rev, tach_glitch_fraction, can_bitrate, can_latency_s,
                  dbc = "bench.dbc" (beside this file; "simulated-bench" for the virtual
                  board's), speed_signal = "Message.Signal", gear_signal = "Message.Signal";
                  or the layouts themselves: can_speed = {frame_id = ..., dlc = 8, start_bit = ...,
                  length = ..., byte_order = "intel" | "motorola", signed = false, scale = ..., offset = ...}
    [controller]  the same section as in scenario files (avc.controller_settings): sensors by
                  name, harmonics_hz or orders of a mesh of [gearbox]

Fields not given keep the board's running values (board, gearbox, speed) or the core's
defaults (controller). Every value is checked against its range here (file, section and
key named) and again by the board's own validator (through the C ABI here, on the board
when applied). A scenario file's simulator sections ([plant], [run], [excitation], ...)
are named and left out. Tables come from an FRF npz.
"""

from __future__ import annotations

import difflib
import sys
from pathlib import Path
from typing import Any

import numpy as np

from . import controller_settings
from .binding import SOURCES, ConfigError, ControllerConfig, Gearbox, NativeTable, dbc_signal, load_dbc, raise_for_code
from .binding import SPEED_SCHEMA as BENCH_SPEED_SCHEMA
from .channels import is_channel_name
from .inputs import InputError
from .link.protocol import C, to_dict
from .native import ffi, lib
from .schema import Flag, ListOf, Num, Spec, Table, Text, check, misplaced_key_problem

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

NAMED = ("sensors", "sensor_unit", "sensor_v_per_unit", "actuators")
BOARD_FIELDS = [
    name
    for name, _ in ffi.typeof("avc_board_config_t").fields
    if not name.startswith("reserved") and name not in ("gearbox", "speed", "sensor_info", "actuator_name")
] + list(NAMED)


class BoardConfigError(ValueError):
    pass


def _unknown(path: Path, section: str, key: str, known: list[str]) -> BoardConfigError:
    close = difflib.get_close_matches(key, known, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    return BoardConfigError(f"{path}: [{section}] {key}: unknown setting{hint}; known: {', '.join(known)}")


# The board's fields with their physical ranges (the board checks them again; here the
# user gets the file and the key).
BOARD_SCHEMA: dict[str, Spec] = {
    "fs_hz": Num(1000.0, 200000.0, "Hz", whole=True),  # the sample timer makes whole rates only
    "adc_channels": Num(1, 8, integer=True),
    "n_sensors": Num(1, 8, integer=True),
    "sensor_channel": ListOf(Num(0, 7, integer=True), 1, 8),
    "adc_vref_v": Num(0.5, 5.0, "V"),
    "bias_v": Num(0.0, 5.0, "V"),
    "bias_time_s": Num(0.01, 3600.0, "s"),
    # The SPI frames overlap the computation: two samples more loop latency (the table
    # must hold it: identify again), up to the ADC frames' rate instead of the polled limit.
    "bus_pipeline": Flag(),
    "log_block_samples": Num(1, 64, integer=True),
    "log_sync_blocks": Num(1, 100000, integer=True),
    "sensors": ListOf(Text(), 1, 8),
    "sensor_unit": ListOf(Text(), 1, 8),
    "sensor_v_per_unit": ListOf(Num(0.0, 1e6, "V per unit"), 1, 8),
    "actuators": ListOf(Text(), 1, 2),
}
SIMULATOR_SECTIONS = ("plant", "run", "sensors", "actuators", "excitation", "faults", "drive")


TEETH = Num(1.0, 1000.0, "teeth", whole=True)
GEARBOX_SCHEMA: dict[str, Spec] = {
    "pinion_teeth": ListOf(TEETH, 1, 10),
    "wheel_teeth": ListOf(TEETH, 1, 10),
    "final_pinion_teeth": TEETH,
    "final_wheel_teeth": TEETH,
}
SPEED_SCHEMA: dict[str, Spec] = dict(BENCH_SPEED_SCHEMA)
SIGNAL_SCHEMA: dict[str, Spec] = {
    "frame_id": Num(0, 2**29 - 1, integer=True),
    "extended": Num(0, 1, integer=True),
    "dlc": Num(1, 8, integer=True),
    "start_bit": Num(0, 63, integer=True),
    "length": Num(1, 32, integer=True),
    "byte_order": Text(("intel", "motorola")),
    "signed": Num(0, 1, integer=True),
    "scale": Num(-1e9, 1e9),
    "offset": Num(-1e9, 1e9),
}
SPEED_SCHEMA["can_speed"] = Table(SIGNAL_SCHEMA, ("frame_id", "dlc", "start_bit", "length", "byte_order", "scale"))
SPEED_SCHEMA["can_gear"] = SPEED_SCHEMA["can_speed"]
SECTIONS = ("board", "gearbox", "speed", "controller")
SECTION_KEYS: dict[str, Any] = {
    "board": BOARD_FIELDS,
    "gearbox": GEARBOX_SCHEMA,
    "speed": SPEED_SCHEMA,
    "controller": controller_settings.SCHEMA,
}


def _gearbox(body: dict[str, Any], msg: Any, path: Path) -> None:
    for key, value in body.items():
        if key not in GEARBOX_SCHEMA:
            raise _unknown(path, "gearbox", key, list(GEARBOX_SCHEMA))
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
            raise _unknown(path, "speed", key, list(SPEED_SCHEMA))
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
    for key in ("can_speed", "can_gear"):
        if key in body:
            if "dbc" in body:
                raise BoardConfigError(f"{path}: [speed] {key}: give the dbc and signal names or the layout, not both")
            _layout(body[key], getattr(sp, key))
    if "can_speed" in body and "can_gear" not in body:
        sp.can_gear.enabled = 0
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
            message = str(exc)
            if not message.startswith(str(path)):
                message = f"{path}: [speed] dbc: {message}"
            raise BoardConfigError(message) from None


def _layout(table: dict[str, Any], signal: Any) -> None:
    signal.frame_id = int(table["frame_id"])
    signal.extended = int(table.get("extended", 1 if table["frame_id"] > 0x7FF else 0))
    signal.dlc = int(table["dlc"])
    signal.start_bit = int(table["start_bit"])
    signal.length = int(table["length"])
    signal.byte_order = C["AVC_CAN_INTEL"] if table["byte_order"] == "intel" else C["AVC_CAN_MOTOROLA"]
    signal.is_signed = int(table.get("signed", 0))
    signal.scale = float(table["scale"])
    signal.offset = float(table.get("offset", 0.0))
    signal.enabled = 1


def _text(target: Any, value: str, path: Path, key: str, index: int) -> None:
    raw = value.encode("ascii", "replace")
    if len(raw) >= len(target):
        raise BoardConfigError(f"{path}: [board] {key}[{index}]: {value!r} is longer than {len(target) - 1} characters")
    ffi.memmove(target, raw + b"\0" * (len(target) - len(raw)), len(target))


def _board(board: dict[str, Any], msg: Any, path: Path) -> None:
    for key, value in board.items():
        if key not in BOARD_FIELDS:
            raise _unknown(path, "board", key, BOARD_FIELDS)
        problem = check(value, BOARD_SCHEMA[key])
        if problem is not None:
            raise BoardConfigError(f"{path}: [board] {key}: {problem}")
        if key == "sensor_channel":
            for i, ch in enumerate(value):
                msg.board.sensor_channel[i] = int(ch)
        elif key not in NAMED:
            setattr(msg.board, key, int(value) if isinstance(value, bool) else value)
    b = msg.board
    for key in ("sensors", "actuators"):
        for i, name in enumerate(board.get(key, [])):
            if not name or "\0" in name:
                raise BoardConfigError(f"{path}: [board] {key}[{i}]: {name!r}: a name of 1 to 11 letters or digits")
            if is_channel_name(name):
                raise BoardConfigError(
                    f"{path}: [board] {key}[{i}]: {name!r} is the name of another channel in recordings and exports "
                    "(rpm, gear, time, adcN, dacN, drive_...); choose another"
                )
    if "sensors" in board:
        names = board["sensors"]
        if "n_sensors" in board and board["n_sensors"] != len(names):
            raise BoardConfigError(f"{path}: [board] n_sensors: {board['n_sensors']}, but {len(names)} sensors named")
        if len(set(names)) != len(names):
            raise BoardConfigError(f"{path}: [board] sensors: names repeat")
        b.n_sensors = len(names)
        for s in range(C["AVC_MAX_SENSORS"]):
            _text(b.sensor_info[s].name, names[s] if s < len(names) else "", path, "sensors", s)
    n = int(b.n_sensors)
    for key in ("sensor_channel", "sensor_unit", "sensor_v_per_unit"):
        if key in board and len(board[key]) != n:
            raise BoardConfigError(f"{path}: [board] {key}: {len(board[key])} values for {n} sensors")
    for s, unit in enumerate(board.get("sensor_unit", [])):
        if "\0" in unit:
            raise BoardConfigError(f"{path}: [board] sensor_unit[{s}]: {unit!r}: a unit without NUL characters")
        _text(b.sensor_info[s].unit, unit, path, "sensor_unit", s)
    for s, v in enumerate(board.get("sensor_v_per_unit", [])):
        b.sensor_info[s].volts_per_unit = float(v)
    if "sensor_unit" in board or "sensor_v_per_unit" in board:
        for s in range(n):
            unit = ffi.string(b.sensor_info[s].unit).decode()
            if unit not in ("", "V") and not b.sensor_info[s].volts_per_unit > 0:
                raise BoardConfigError(
                    f"{path}: [board] sensor_v_per_unit[{s}]: 0 reads the sensor in volts, but its unit is {unit!r}; "
                    'give its sensitivity in V per unit, or the unit "V"'
                )
    if "actuators" in board:
        names = board["actuators"]
        if len(set(names)) != len(names):
            raise BoardConfigError(f"{path}: [board] actuators: names repeat")
        both = sorted({n.casefold() for n in names} & {n.casefold() for n in sensor_names(b)})
        if both:
            raise BoardConfigError(f"{path}: [board] actuators: {both[0]!r} is a sensor's name too")
        for a in range(C["AVC_MAX_ACTUATORS"]):
            _text(b.actuator_name[a], names[a] if a < len(names) else "", path, "actuators", a)


def sensor_names(board: Any) -> list[str]:
    """The sensors' names on a board configuration; s<index> where none was given."""
    return [ffi.string(board.sensor_info[s].name).decode() or f"s{s}" for s in range(int(board.n_sensors))]


def actuator_names(board: Any) -> list[str]:
    """The named actuators; one unnamed actuator (a0) if none was named."""
    names = [ffi.string(board.actuator_name[a]).decode() for a in range(C["AVC_MAX_ACTUATORS"])]
    return [n for n in names if n] or ["a0"]


def sensor_units(board: Any) -> list[tuple[str, float]]:
    """(unit, volts per unit) of each sensor; ("V", 1.0) where no sensitivity was given."""
    out = []
    for s in range(int(board.n_sensors)):
        info = board.sensor_info[s]
        unit = ffi.string(info.unit).decode()
        out.append((unit or "V", float(info.volts_per_unit)) if info.volts_per_unit > 0 else ("V", 1.0))
    return out


def sections(path: str | Path) -> list[str]:
    """The sections a (loadable) file has."""
    return list(tomllib.loads(Path(path).read_text(encoding="utf-8-sig")))


def load(path: str | Path, running: Any, out: Any = None) -> Any:
    """An avc_msg_config_t from the file, on top of the running one (from get_config)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # -sig: editors that write a BOM
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise BoardConfigError(f"{path}: {exc}") from None
    if not data:
        raise BoardConfigError(f"{path}: sets nothing; give [board], [gearbox], [speed] and/or [controller] settings")
    for section, body in data.items():
        if not isinstance(body, dict):
            problem = misplaced_key_problem(section, body, SECTION_KEYS, SECTIONS + SIMULATOR_SECTIONS)
            raise BoardConfigError(f"{path}: {problem}")
    skipped = [section for section in data if section in SIMULATOR_SECTIONS]
    for section in data:
        if section in skipped:
            continue
        if section not in SECTIONS:
            raise BoardConfigError(f"{path}: unknown section [{section}]; use {', '.join(f'[{s}]' for s in SECTIONS)}")
    if skipped and not set(data) & set(SECTIONS):
        raise BoardConfigError(f"{path}: a scenario without [controller] or [speed]: nothing for the board")
    if skipped and out is not None:
        print(
            f"{path}: {' '.join(f'[{s}]' for s in skipped)} describe the simulated run, not the board: left out",
            file=out,
        )
    msg = ffi.new("avc_msg_config_t *")
    ffi.memmove(msg, ffi.buffer(running), ffi.sizeof("avc_msg_config_t"))
    _board(data.get("board", {}), msg, path)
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
        # The board's per-channel fields as the file spells them.
        file_key = {"sensor_info.name": "sensors", "sensor_info.unit": "sensor_unit",
                    "sensor_info.volts_per_unit": "sensor_v_per_unit", "actuator_name": "actuators"}  # fmt: skip
        short = field.removeprefix("board.")
        if short in file_key:
            where = f"[board] {file_key[short]}" + (f"[{err.index}]" if err.index >= 0 else "")
        detail = ffi.string(err.reason).decode()
        limits = f" (allowed {err.lo:g} .. {err.hi:g})" if err.has_range else ""
        raise BoardConfigError(f"{path}: {where}: {detail}{limits}")
    settings = data.get("controller")
    if settings is not None:
        names = sensor_names(msg.board)
        scenario_names = data.get("sensors", {}).get("names") if isinstance(data.get("sensors"), dict) else None
        if scenario_names and not any(msg.board.sensor_info[s].name[0] != b"\0" for s in range(len(names))):
            names = [str(n) for n in scenario_names][: len(names)]  # a scenario's names for an unnamed board
        box = msg.board.gearbox
        gearbox = (
            Gearbox(
                tuple(box.pinion_teeth[i] for i in range(box.n_gears)),
                tuple(box.wheel_teeth[i] for i in range(box.n_gears)),
                box.final_pinion_teeth,
                box.final_wheel_teeth,
            )
            if box.n_gears > 0
            else None
        )

        def fail(section: str, key: str | None, problem: str) -> BoardConfigError:
            return BoardConfigError(f"{path}: [{section}]" + (f" {key}" if key else "") + f": {problem}")

        cfg = controller_settings.parse(
            settings, names, len(actuator_names(msg.board)), float(msg.board.fs_hz), gearbox, fail
        )
        try:
            c = cfg.to_c()
        except ConfigError as exc:
            raise BoardConfigError(f"{path}: [controller] {exc}") from None
        _core_check(c, path)
        ffi.memmove(ffi.addressof(msg.controller), c, ffi.sizeof("avc_config_t"))
        msg.controller.gearbox = msg.board.gearbox
    return msg


def _core_check(c: Any, path: Path) -> None:
    """The core's validator (avc_validate, as the board runs it) on the whole controller set."""
    freqs = np.array([1.0, 0.5 * float(c.fs_hz)])
    path_table = NativeTable(freqs, np.full((2, int(c.n_sensors), int(c.n_actuators)), 0.1 + 0j),
                             (int(c.n_sensors), int(c.n_actuators)), "secondary")  # fmt: skip
    ratio = NativeTable(freqs, np.ones(2, dtype=complex), (1, 1), "transmissibility")
    err = ffi.new("avc_error_t *")
    code = lib.avc_validate(c, path_table.view, ratio.view if int(c.algorithm) == 4 else ffi.NULL, err)
    try:
        raise_for_code(code, err)
    except ConfigError as exc:
        key = controller_settings.FILE_KEY.get(exc.field, exc.field)
        raise BoardConfigError(f"{path}: [controller] {key}: {str(exc).split(': ', 1)[-1]}") from None


def _num(value: float) -> float | int:
    """A float32 setting as the shortest decimal that reads back to the same float32."""
    v = float(value)
    return int(v) if v.is_integer() and abs(v) < 2**31 else float(str(np.float32(v)))


def _signal_table(sig: Any) -> dict[str, Any]:
    return {
        "frame_id": int(sig.frame_id),
        "extended": int(sig.extended),
        "dlc": int(sig.dlc),
        "start_bit": int(sig.start_bit),
        "length": int(sig.length),
        "byte_order": "intel" if sig.byte_order == C["AVC_CAN_INTEL"] else "motorola",
        "signed": int(sig.is_signed),
        "scale": _num(sig.scale),
        "offset": _num(sig.offset),
    }


def to_tables(config: Any) -> dict[str, Any]:
    """A get_config answer as the TOML tables `load` takes back to the same settings."""
    b = config.board
    n = int(b.n_sensors)
    board: dict[str, Any] = {
        key: _num(getattr(b, key)) for key in BOARD_SCHEMA if key not in NAMED and key != "sensor_channel"
    }
    board["sensor_channel"] = [int(b.sensor_channel[s]) for s in range(n)]
    board["bus_pipeline"] = bool(b.bus_pipeline)
    if any(b.sensor_info[s].name[0] != b"\0" for s in range(n)):
        board["sensors"] = sensor_names(b)
    board["sensor_unit"] = [ffi.string(b.sensor_info[s].unit).decode() for s in range(n)]
    board["sensor_v_per_unit"] = [_num(b.sensor_info[s].volts_per_unit) for s in range(n)]
    actuators = [ffi.string(b.actuator_name[a]).decode() for a in range(C["AVC_MAX_ACTUATORS"])]
    if any(actuators):
        board["actuators"] = [a for a in actuators if a]
    out: dict[str, Any] = {"board": board}
    box = b.gearbox
    if box.n_gears > 0:
        out["gearbox"] = {
            "pinion_teeth": [_num(box.pinion_teeth[i]) for i in range(box.n_gears)],
            "wheel_teeth": [_num(box.wheel_teeth[i]) for i in range(box.n_gears)],
            "final_pinion_teeth": _num(box.final_pinion_teeth),
            "final_wheel_teeth": _num(box.final_wheel_teeth),
        }
    sp = b.speed
    source = {v: k for k, v in SOURCES.items()}[int(sp.source)]
    speed: dict[str, Any] = {"source": source}
    for key in ("timeout_s", "max_rate_rpm_s", "tracking_s", "tach_pulses_per_rev", "tach_glitch_fraction",
                "can_bitrate", "can_latency_s"):  # fmt: skip
        speed[key] = _num(getattr(sp, key))
    for key in ("can_speed", "can_gear"):
        if getattr(sp, key).enabled:
            speed[key] = _signal_table(getattr(sp, key))
    out["speed"] = speed
    if config.flags:
        cfg = ControllerConfig.from_c(config.controller)
        table = controller_settings.to_table(cfg, sensor_names(b))
        out["controller"] = {k: _num(v) if isinstance(v, float) else v for k, v in table.items()}
    return out


def to_toml(config: Any) -> str:
    """`avc config get` as a file `avc config set` takes back unchanged."""
    import tomli_w

    head = "# avc config get: the board's running settings; `avc config set` takes this file back.\n"
    if not config.flags:
        head += "# The controller is not configured: add a [controller] section.\n"
    return head + tomli_w.dumps(to_tables(config))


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
        if np.count_nonzero(keep) < 2:
            raise z.fail("freqs_hz", "expected at least two frequencies above 0 Hz (a 0 Hz point is left out)")
        if "H" in z:
            h = z.array("H", ndim=(1, 3), complex_ok=True)
            if h.shape[0] != freqs.size:
                raise z.fail("H", f"{h.shape[0]} rows for {freqs.size} frequencies")
            if h.ndim == 3 and (h.shape[1] > 8 or h.shape[2] > 2):
                raise z.fail("H", f"{h.shape[1]} x {h.shape[2]} paths: the board takes at most 8 sensors x 2 actuators")
            if h.ndim == 1:
                h = h.reshape(-1, 1, 1)  # one path
            problem = _float32_problem(h[keep])
            if problem is not None:
                raise z.fail("H", problem)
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
    problem = _float32_problem(picked)
    if problem is not None:
        raise BoardConfigError(f"{path}: key 'secondary', the selected paths: {problem}")
    return freqs[keep].astype(float), picked


# The board keeps tables as float32: normal numbers from about 1.2e-38 to 3.4e38.
FLOAT32_SMALLEST = float(np.finfo(np.float32).tiny)
FLOAT32_LARGEST = float(np.finfo(np.float32).max)


def _float32_problem(h: np.ndarray) -> str | None:
    size = np.abs(h)
    if np.any(size > FLOAT32_LARGEST) or np.any((size > 0) & (size < FLOAT32_SMALLEST)):
        return f"values beyond the board's float32 (magnitudes 0 or {FLOAT32_SMALLEST:.1e} .. {FLOAT32_LARGEST:.1e})"
    if not np.any(size):
        return "every path is zero: the controller would have no direction to adapt in"
    return None


def table_pipeline(path: str | Path) -> bool:
    """Whether a table was measured with the board's pipelined buses (key bus_pipeline;
    files without it come from polled boards or tools that predate the setting)."""
    from .inputs import open_npz

    with open_npz(path, "a table") as z:
        if "bus_pipeline" not in z:
            return False
        value = z.scalar("bus_pipeline", 0, 1)
        if value not in (0.0, 1.0):
            raise z.fail("bus_pipeline", f"expected true or false (1 or 0), got {value:g}")
        return value == 1.0


def table_rate(path: str | Path) -> float | None:
    """The sample rate a table was measured at (its loop delay is in its phase), if it says."""
    from .inputs import open_npz

    with open_npz(path, "a table") as z:
        return z.scalar("fs_hz", 1.0, 1e7, "Hz") if "fs_hz" in z else None
