"""`avc` subcommands that talk to a board (or the virtual board): devices, flash,
monitor, record, config, control, rpm, identify, logs, virtual-board."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from .binding import IdentifySettings
from .cli_types import integer, number
from .inputs import InputError
from .native import constants

MAX_RPM = constants()["AVC_MAX_RPM"]  # the core's limit for the input speed


def _port(args: argparse.Namespace) -> str:
    """--port, or the first Teensy found."""
    from .link import find_boards

    if args.port is not None:
        return str(args.port)
    boards = find_boards()
    if not boards:
        raise InputError("no Teensy board found; give --port (a virtual board prints its port)")
    return str(boards[0].device)


def _board(args: argparse.Namespace) -> Any:
    from .link import Board

    return Board(_port(args), timeout_s=args.timeout)


def _cmd_serve(args: argparse.Namespace) -> int:
    from .serve import Server

    port = _port(args)
    server = Server(port, args.listen)
    print(
        f"serving {port} at {server.url}: other avc commands given --port {port} (or --port {server.url}) "
        "share it; Ctrl-C stops",
        flush=True,
    )
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


def _cmd_live(args: argparse.Namespace) -> int:
    from .live import serve

    with _board(args) as board:
        try:
            serve(board, args.http_port, not args.no_browser)
        except KeyboardInterrupt:
            pass
    return 0


def _cmd_devices(args: argparse.Namespace) -> int:
    from dataclasses import asdict

    from .link import find_boards

    boards = find_boards()
    if args.json:
        print(json.dumps([asdict(b) for b in boards], indent=2))
    elif not boards:
        print("no Teensy serial ports found (USB ID 16c0:0483 and friends)")
    for b in boards if not args.json else []:
        print(f"{b.device}  serial {b.serial_number or '?'}  {b.usb_type}  {b.description}")
    return 0


def _cmd_flash(args: argparse.Namespace) -> int:
    from .flash import FlashError, flash
    from .native.builder import repo_root

    root = repo_root()
    if root is None:
        print("avc: error: flashing builds the firmware from a source checkout; run it there", file=sys.stderr)
        return 2
    try:
        identity = flash(root, args.env, args.port)
    except FlashError as exc:
        print(f"avc: error: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(identity, indent=2) if args.json else f"flashed and identified: {identity}")
    return 0


def _cmd_monitor(args: argparse.Namespace) -> int:
    from .monitor import monitor

    with _board(args) as board:
        try:
            monitor(board, args.interval, args.count, as_json=args.json)
        except KeyboardInterrupt:
            pass
    return 0


def _cmd_record(args: argparse.Namespace) -> int:
    from .export import check_target
    from .link.stream import parse_channels
    from .record import record

    mask = parse_channels(args.channels)
    check_target(args.out)  # a wrong extension or folder is named before the board is touched
    if args.calibration and Path(args.out).suffix.lower() == ".npz":
        raise InputError("--calibration: an npz keeps the board's raw codes; export to .mf4, .uff, .wav, .mat or .csv")
    with _board(args) as board:
        rec = record(board, args.seconds, mask, args.decimation, args.out, not args.json, args.calibration)
    summary = {
        "out": str(rec.path),
        "samples": rec.samples,
        "lost_samples": rec.lost_samples,
        "board_stream_dropped": rec.board_stream_dropped,
        "board_ring_dropped": rec.board_ring_dropped,
        "gaps": rec.gaps[:20],
    }
    print(
        json.dumps(summary, indent=2)
        if args.json
        else f"wrote {rec.path}: {rec.samples} samples, {rec.lost_samples} lost "
        f"(board: stream dropped {rec.board_stream_dropped}, ring dropped {rec.board_ring_dropped})"
    )
    wanted = int(rec.seconds * rec.fs_hz / args.decimation)
    if rec.samples < wanted:  # the board (or a virtual one behind) gave less than asked in time
        print(f"avc: recorded {rec.samples} of {wanted} samples before the time limit", file=sys.stderr)
        return 1
    return 0 if rec.lost_samples == 0 else 1


def _cmd_config_get(args: argparse.Namespace) -> int:
    from .board_config import describe, to_toml

    with _board(args) as board:
        config = board.get_config()
    text = json.dumps(describe(config), indent=2) + "\n" if args.json else to_toml(config)
    if args.out:
        Path(args.out).write_text(text)
    print(text, end="")
    return 0


def _cmd_config_check(args: argparse.Namespace) -> int:
    from . import board_config
    from .native import ffi, lib

    running = ffi.new("avc_msg_config_t *")
    lib.avc_default_board_config(ffi.addressof(running, "board"))
    msg = board_config.load(args.file, running, out=sys.stderr)
    names = board_config.sensor_names(msg.board)
    what = "board settings"
    if "controller" in board_config.sections(args.file):
        c = msg.controller
        what += f" and a {['SISO', 'SIMO', 'switched', 'mixed', 'projected'][int(c.algorithm)]} controller"
    print(
        f"{args.file}: valid ({what}; {len(names)} sensors {', '.join(names)}, "
        f"{msg.board.fs_hz:g} Hz), checked by the firmware's own validators"
    )
    return 0


def _cmd_config_set(args: argparse.Namespace) -> int:
    from . import board_config
    from .link import BoardError
    from .link.protocol import C

    # The user's files first: a bad table is named before any board is touched.
    secondary = (
        board_config.load_table(args.secondary, _names(args.sensors), _names(args.actuators))
        if args.secondary
        else None
    )
    ratio = board_config.load_table(args.transmissibility) if args.transmissibility else None
    # Tables longer than the board holds keep the points its interpolation needs; say what it cost.
    from .table_fit import fit_to_board

    thinning = []
    if secondary is not None:
        freqs, values, thinned = fit_to_board(*secondary)
        secondary = (freqs, values)
        if thinned is not None:
            thinning.append(thinned.describe(args.secondary))
    if ratio is not None:
        freqs, values, thinned = fit_to_board(*ratio)
        ratio = (freqs, values)
        if thinned is not None:
            thinning.append(thinned.describe(args.transmissibility))
    with _board(args) as board:
        msg = board_config.load(args.file, board.get_config(), out=sys.stderr)
        pipelined = bool(msg.board.bus_pipeline)
        if args.secondary:
            _check_table_latency(args.secondary, pipelined)
        for table in (args.secondary, args.transmissibility):
            rate = board_config.table_rate(table) if table else None
            if rate is not None and abs(rate - msg.board.fs_hz) > 1e-3:
                from .inputs import InputError

                raise InputError(
                    f"{table}: measured at {rate:g} Hz, the board runs at {msg.board.fs_hz:g} Hz: the loop delay in "
                    "its phase would be wrong (identify again at this rate)"
                )
        for line in thinning:  # once the tables are known to suit this board
            print(line, file=sys.stderr)
        # A refused input is status 2, like every other, naming the file it came from.
        for table_file, table, staged, pipelined_flag in (
            (args.secondary, C["AVC_TABLE_SECONDARY"], secondary, pipelined),
            (args.transmissibility, C["AVC_TABLE_TRANSMISSIBILITY"], ratio, False),
        ):
            if staged is None:
                continue
            one_path = table == C["AVC_TABLE_TRANSMISSIBILITY"]
            try:
                board.write_table(table, staged[0], staged[1].reshape(-1, 1, 1) if one_path else staged[1],
                                  pipelined=pipelined_flag)  # fmt: skip
            except BoardError as exc:
                print(f"avc: error: {table_file}: the board refused the table: {exc}", file=sys.stderr)
                return 2
        board_only = "controller" not in board_config.sections(args.file) and secondary is None
        try:
            board.set_config(msg, use_transmissibility=ratio is not None, board_only=board_only)
        except BoardError as exc:
            # The board drops the tables sent for a configuration it refuses.
            sent = " and dropped the tables sent with it" if secondary is not None or ratio is not None else ""
            print(f"avc: error: {args.file}: the board kept its running configuration{sent}: {exc}", file=sys.stderr)
            return 2
    print("board settings applied (the controller as it was)" if board_only else "configuration applied")
    return 0


def _check_table_latency(table: str, pipelined: bool) -> None:
    """A table holds the loop latency it was measured with: two samples more with the
    pipelined buses. A table file says which (files without the key were measured polled).
    The board's own staged table is the board's to check: it refuses one measured the other
    way, and a board-only change under a configured controller."""
    from . import board_config
    from .inputs import InputError

    measured = board_config.table_pipeline(table)
    if measured != pipelined:
        name = {True: "true", False: "false"}
        raise InputError(
            f"{table}: measured with bus_pipeline = {name[measured]}, the board will run with "
            f"{name[pipelined]}: two samples of loop latency apart, its phase would be wrong "
            "(identify again with this setting)"
        )


def _names(text: str | None) -> list[str] | None:
    return text.split(",") if text else None


def _cmd_control(args: argparse.Namespace) -> int:
    with _board(args) as board:
        board.control(args.action)
    return 0


def _cmd_rpm(args: argparse.Namespace) -> int:
    with _board(args) as board:
        board.set_rpm(args.rpm, args.gear)
    return 0


def _cmd_gear(args: argparse.Namespace) -> int:
    with _board(args) as board:
        board.set_gear(args.gear)
    return 0


def _cmd_identify(args: argparse.Namespace) -> int:
    from . import board_config, identify

    # Checked before the sweep (minutes at the defaults), not after it.
    if Path(args.out).suffix.lower() != ".npz":
        raise InputError(f"--out {args.out}: the table is written as .npz; name it so")
    plot_path = Path(args.plot or Path(args.out).with_suffix(".png"))
    if plot_path.suffix.lower() not in (".png", ".pdf", ".svg"):
        raise InputError(f"--plot {plot_path}: give a .png, .pdf or .svg file")
    for target in (Path(args.out), plot_path):
        if not target.parent.is_dir():
            raise InputError(f"{target}: the folder {target.parent} does not exist")

    settings = IdentifySettings(
        actuator=args.actuator,
        n_actuators=args.n_actuators,
        points=args.points,
        f_start_hz=args.f_start,
        f_stop_hz=args.f_stop,
        amplitude_v=args.amplitude,
        settle_s=args.settle,
        measure_s=args.measure,
        apply=args.apply,
        log_spacing=not args.linear,
    )
    with _board(args) as board:
        freqs, h = identify.run(board, settings, progress=not args.json)
        cfg = board.get_config()
        channels = list(cfg.board.sensor_channel)[: cfg.board.n_sensors]
        sensors, actuators = board_config.sensor_names(cfg.board), board_config.actuator_names(cfg.board)
        identify.save(
            args.out, freqs, h, float(cfg.board.fs_hz), channels, sensors, actuators, bool(cfg.board.bus_pipeline)
        )
    plot = str(plot_path)
    identify.plot(plot, freqs, h, sensors, actuators)
    summary = {"out": args.out, "plot": plot, "points": int(freqs.size), "shape": list(h.shape)}
    print(json.dumps(summary, indent=2) if args.json else f"wrote {args.out} {h.shape} and {plot}")
    return 0


def _cmd_logs_list(args: argparse.Namespace) -> int:
    with _board(args) as board:
        files = board.log_list()
    if args.json:
        print(json.dumps([{"name": n, "bytes": s} for n, s in files], indent=2))
    for name, size in files if not args.json else []:
        print(f"{size:>12}  {name}")
    return 0


def _cmd_logs_pull(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    with _board(args) as board:
        sizes = dict(board.log_list())
        for name in args.names:
            if name not in sizes:
                print(f"avc: error: no log {name!r} on the board (avc logs list shows them)", file=sys.stderr)
                return 2
            with tqdm(total=sizes[name], unit="B", unit_scale=True, desc=name, disable=args.json) as bar:
                data = board.log_read(name, progress=bar.update)
            (out_dir / name).write_bytes(data)
            if not args.json:
                print(f"pulled {name} ({len(data)} bytes) to {out_dir}")
    return 0


def _cmd_logs_delete(args: argparse.Namespace) -> int:
    with _board(args) as board:
        for name in args.names:
            board.log_delete(name)
    return 0


def _cmd_logs_start(args: argparse.Namespace) -> int:
    if not 1 <= len(args.name.encode()) <= 31:
        raise InputError(f"{args.name[:40]!r}: a log name is a plain file name of 1 to 31 characters")
    with _board(args) as board:
        board.log_start(args.name)
    print(f"logging to {args.name} on the board's card (avc logs stop closes it)")
    return 0


def _cmd_logs_stop(args: argparse.Namespace) -> int:
    with _board(args) as board:
        board.log_stop()
    print("log closed")
    return 0


def _cmd_logs_convert(args: argparse.Namespace) -> int:
    from .export import check_target, format_of, write
    from .inputs import InputError
    from .logs import read_log
    from .logs.convert import to_csv, to_npz, to_series

    if args.to is None:  # the format --out names, else npz
        args.to = format_of(args.out) if args.out else "npz"
    log = read_log(args.file)
    out = Path(args.out or Path(args.file).with_suffix("." + args.to))
    if format_of(out) != args.to:
        raise InputError(f"--out {out}: a .{args.to} file is written for --to {args.to}; name it so")
    check_target(out)
    if args.calibration and args.to in ("npz", "csv"):
        raise InputError(f"--calibration: --to {args.to} keeps the log's volts; use mf4, uff, wav or mat")
    if args.to in ("npz", "csv"):
        (to_npz if args.to == "npz" else to_csv)(log, out)
    else:
        try:
            write(to_series(log, args.calibration), out)
        except ValueError as exc:
            raise InputError(str(exc)) from None
    summary = log.summary()
    if args.json:
        print(json.dumps({"out": str(out), **summary}, indent=2, default=str))
    else:
        print(
            f"wrote {out}: {summary['samples']} samples in {summary['blocks']} blocks; "
            f"lost blocks {summary['lost_blocks'] or 'none'}; damaged byte ranges {summary['damaged_ranges'] or 'none'}"
            f"; dropouts declared by the board {summary['dropouts'] or 'none'}"
        )
    if not (log.intact and log.end is not None):
        # Everything intact was converted; the exit status says that something was not.
        lost = "its end is missing (not closed: a power cut?)" if log.intact else "records were lost or damaged"
        print(f"avc: {args.file}: converted every intact record, but {lost}; see avc logs check", file=sys.stderr)
        return 1
    return 0


def _cmd_logs_check(args: argparse.Namespace) -> int:
    from .logs import read_log

    log = read_log(args.file)
    print(json.dumps(log.summary(), indent=2, default=str))
    # Whole: nothing lost, repeated or damaged, and closed cleanly (a power cut's file is
    # readable but its end is missing).
    return 0 if log.intact and log.end is not None else 1


def _cmd_virtual_board(args: argparse.Namespace) -> int:
    from avc_sim.model import ModelError, load_model
    from avc_sim.speed import BenchProfile, ProfileError, load_profile

    from .virtual_board import VirtualBoardOptions, run_cli

    profile = None
    if args.profile is not None:
        if args.speed == "host":
            raise InputError("--profile: the bench runs a profile only with --speed tach or can (host: avc rpm)")
        try:
            n_gears = len(load_model(args.plant).gears.pinion_teeth)
        except ModelError as exc:
            raise InputError(f"--plant: {exc}") from None
        if args.profile == "runup":
            profile = BenchProfile.runup()
        elif args.profile.startswith("steady:"):
            try:
                rpm_text, gear_text = args.profile[7:].split(",")
                rpm, gear = float(rpm_text), int(gear_text)
            except ValueError:
                raise InputError(f"--profile {args.profile}: expected steady:RPM,GEAR") from None
            if not (0 <= rpm <= MAX_RPM and 0 <= gear <= n_gears):
                raise InputError(f"--profile {args.profile}: rpm 0..{MAX_RPM} and gear 0..{n_gears}")
            profile = BenchProfile.steady(rpm, gear)
        else:
            try:
                profile = load_profile(args.profile, n_gears)
            except ProfileError as exc:
                raise InputError(str(exc)) from None
    from .scenario import board_rate_problem

    rate_problem = board_rate_problem(args.fs, args.bus_pipeline, "--bus-pipeline (two samples more loop latency)")
    if rate_problem is not None:
        raise InputError(f"--fs {rate_problem}")
    options = VirtualBoardOptions(
        log_dir=Path(args.log_dir),
        bus_pipeline=args.bus_pipeline,
        model=args.plant,
        serial=args.serial,
        realtime=not args.fast,
        fs_hz=args.fs,
        speed=args.speed,
        profile=profile,
        tach_pulses_per_rev=args.tach_pulses,
    )
    return run_cli(options, args.seconds, Path(args.port_file) if args.port_file else None)


def _port_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", help="serial port (default: the first Teensy found; a virtual board prints its own)")
    p.add_argument(
        "--timeout", type=number(0.05, 60.0, "s"), default=1.0, help="seconds per try of a request (default 1)"
    )
    p.add_argument("--json", action="store_true", help="print JSON")


def register(sub: Any) -> None:
    devices = sub.add_parser(
        "devices",
        help="list connected Teensy boards by USB ID",
        description="List serial ports of Teensy boards (PJRC USB vendor ID 0x16C0).",
    )
    devices.add_argument("--json", action="store_true")
    devices.set_defaults(func=_cmd_devices)

    fl = sub.add_parser(
        "flash",
        help="build and upload the firmware (PlatformIO), then identify the board",
        description="pio run -e ENV -t upload with the build identity set to git describe, then "
        "wait for the board and check it reports that build.",
    )
    fl.add_argument("--env", default="teensy41")
    fl.add_argument("--port", help="upload port")
    fl.add_argument("--json", action="store_true")
    fl.set_defaults(func=_cmd_flash)

    srv = sub.add_parser(
        "serve",
        help="own the board's port and share it with other avc commands",
        description="Open the board's port for this program alone and serve its requests, events and stream "
        "to several local clients (avc monitor, record, live, scripts) over a socket on 127.0.0.1. A command "
        "given the device path while the server runs finds the server by itself; each client gets its own "
        "stream channels and decimation.",
    )
    srv.add_argument("--port", help="serial port (default: the first Teensy found)")
    srv.add_argument("--listen", type=integer(0, 65535), default=0, help="TCP port on 127.0.0.1 (default: any free)")
    srv.set_defaults(func=_cmd_serve)

    live = sub.add_parser(
        "live",
        help="a live view of the board in the browser",
        description="Serve a page on 127.0.0.1 that updates five times a second from the board's stream and "
        "status: each harmonic's level at each sensor against time and rpm, the spectrum with the mesh orders "
        "marked, the drive against its limit, state and faults, and start/stop/clear buttons.",
    )
    _port_args(live)
    live.add_argument("--http-port", type=integer(1, 65535), default=5006, help="page port (default 5006)")
    live.add_argument("--no-browser", action="store_true", help="do not open a browser")
    live.set_defaults(func=_cmd_live)

    mon = sub.add_parser(
        "monitor",
        help="what the controller does: levels per harmonic and sensor, drive, faults, counters",
        description="Poll the board's status: per harmonic its frequency and its level at each sensor before "
        "control and now (dB in the sensor's unit), the drive against its limit, failed sensors, the guard, "
        "faults with their meaning, the speed source, link, chip and log counters. --json prints one JSON "
        "object per update (for scripts).",
    )
    _port_args(mon)
    mon.add_argument(
        "--interval", type=number(0.05, 3600.0, "s"), default=0.5, help="seconds between updates (default 0.5)"
    )
    mon.add_argument("--count", type=integer(1, 10**9), help="stop after this many updates (default: until Ctrl-C)")
    mon.set_defaults(func=_cmd_monitor)

    rec = sub.add_parser(
        "record",
        help="stream channels to a file (npz, mf4, uff, wav, mat, csv)",
        description="Stream the board's channels to a file chosen by its extension: .npz keeps the raw codes, "
        "volts, ticks and operating points; .mf4, .uff, .wav, .mat and .csv hold the sensors by name in their "
        "units, the drives in amplifier volts, rpm and gear. Exit 1 if any sample was lost or fewer arrived "
        "than asked.",
    )
    _port_args(rec)
    rec.add_argument("--seconds", type=number(0.001, 86400.0, "s"), default=10.0, help="how long (default 10 s)")
    rec.add_argument("--channels", default="all", help="e.g. adc0-7,dac0-1 (default all)")
    rec.add_argument("--decimation", type=integer(1, 1000), default=1, help="every n-th sample (default 1)")
    rec.add_argument(
        "--out",
        default="recording.npz",
        help="output file, format by extension: .npz (everything raw), .mf4, .uff, .wav, .mat, .csv "
        "(sensors in their units, drives in amplifier volts, rpm and gear; default recording.npz)",
    )
    rec.add_argument(
        "--calibration",
        action="append",
        default=[],
        metavar="SENSOR=FILE",
        help="SENSOR=FILE: an avc calibrate mfc result that turns that sensor's volts into m/s^2 over the "
        "calibration's band (outside it the channel is zero); repeat per sensor",
    )
    rec.set_defaults(func=_cmd_record)

    config = sub.add_parser("config", help="get or set the board's configuration")
    config_sub = config.add_subparsers(dest="config_command", metavar="ACTION", required=True)
    get = config_sub.add_parser(
        "get",
        help="print the running configuration as TOML (avc config set takes it back)",
        description="Print the board's running [board], [gearbox], [speed] and [controller] settings as "
        "TOML in the keys `avc config set` reads, so `avc config get > bench.toml` saves a bench set-up.",
    )
    _port_args(get)
    get.add_argument("--out", help="also write it to this file")
    get.set_defaults(func=_cmd_config_get)
    chk = config_sub.add_parser(
        "check",
        help="validate a configuration file offline",
        description="Check a bench TOML file without a board: every key and range, then the firmware's "
        "own board and controller validators through the C ABI (on top of the board's defaults).",
    )
    chk.add_argument("file", help="a bench file (TOML): [board], [gearbox], [speed], [controller]")
    chk.set_defaults(func=_cmd_config_check)
    put = config_sub.add_parser(
        "set",
        help="apply a TOML configuration (and tables)",
        description="Apply [board], [gearbox], [speed] and [controller] settings from a TOML file "
        "(examples/bench.toml; the keys of avc config get). The board validates everything first; a "
        "rejected configuration leaves the running one.",
    )
    _port_args(put)
    put.add_argument("file", help="a bench file (TOML): [board], [gearbox], [speed], [controller]")
    put.add_argument("--secondary", help="secondary-path npz (avc identify / avc frf output, or a plant export)")
    put.add_argument("--sensors", help="with a plant export: its point names for the rows")
    put.add_argument("--actuators", help="with a plant export: its candidate names for the columns")
    put.add_argument("--transmissibility", help="transmissibility npz (projected error)")
    put.set_defaults(func=_cmd_config_set)

    ctl = sub.add_parser("control", help="start, stop or clear faults of the controller")
    _port_args(ctl)
    ctl.add_argument("action", choices=["start", "stop", "clear"])
    ctl.set_defaults(func=_cmd_control)

    rpm = sub.add_parser(
        "rpm",
        help="tell the board the input speed (and gear), when the host is its speed source",
        description="Send the input shaft speed, and with --gear the engaged gear, to a board whose speed "
        "source is the host (board.speed.source = host). A board on a tachometer or CAN refuses the speed "
        "and says so; give it the gear alone with `avc gear`.",
    )
    _port_args(rpm)
    rpm.add_argument("rpm", type=number(0.0, MAX_RPM, "1/min"), help="input shaft speed, 1/min")
    rpm.add_argument(
        "--gear", type=integer(0, 10), help="engaged gear, 0 for not known (default: the gear stays as it is)"
    )
    rpm.set_defaults(func=_cmd_rpm)
    gear = sub.add_parser(
        "gear",
        help="tell the board the engaged gear (whatever gives the speed)",
        description="Send only the engaged gear; the board refuses a gear its gearbox (board.gearbox) does not "
        "have, and refuses any when the gear comes from a CAN signal.",
    )
    _port_args(gear)
    gear.add_argument("gear", type=integer(0, 10), help="engaged gear, 0 for not known")
    gear.set_defaults(func=_cmd_gear)

    ident = sub.add_parser(
        "identify",
        help="run the on-board secondary-path identification",
        description="Stepped sine with synchronous demodulation on the board (docs/TOOLS.md 1); "
        "the table is saved (npz) and plotted, and with --apply becomes the controller's.",
    )
    _port_args(ident)
    ident.add_argument("--actuator", type=integer(0, 1), default=0)
    ident.add_argument("--n-actuators", type=integer(1, 2), default=1)
    ident.add_argument(
        "--points",
        type=integer(2, 1024),
        default=1024,
        help="frequency points; 1024, the table's maximum, puts them 0.29 % apart from 300 to 6000 Hz (log "
        "spacing), within the half-power band of modes damped at 0.15 % and more",
    )
    ident.add_argument("--f-start", type=number(1.0, 100000.0, "Hz"), default=300.0)
    ident.add_argument("--f-stop", type=number(1.0, 100000.0, "Hz"), default=6000.0)
    ident.add_argument("--linear", action="store_true", help="linear instead of log spacing")
    ident.add_argument(
        "--amplitude", type=number(0.001, 500.0, "V"), default=20.0, help="drive amplitude, amplifier volts"
    )
    ident.add_argument(
        "--settle", type=number(0.0, 60.0, "s"), default=0.1, help="seconds before each measurement (default 0.1)"
    )
    ident.add_argument(
        "--measure", type=number(0.001, 60.0, "s"), default=0.1, help="seconds of correlation per point (default 0.1)"
    )
    ident.add_argument("--apply", action="store_true", help="hand the result to the configured controller")
    ident.add_argument("--out", default="secondary_path.npz")
    ident.add_argument("--plot", help="plot file (default: next to --out)")
    ident.set_defaults(func=_cmd_identify)

    logs = sub.add_parser("logs", help="list, pull, delete, convert or check SD logs")
    logs_sub = logs.add_subparsers(dest="logs_command", metavar="ACTION", required=True)
    ls = logs_sub.add_parser("list", help="files on the board's card")
    _port_args(ls)
    ls.set_defaults(func=_cmd_logs_list)
    pull = logs_sub.add_parser("pull", help="download logs")
    _port_args(pull)
    pull.add_argument("names", nargs="+")
    pull.add_argument("--out", default="logs")
    pull.set_defaults(func=_cmd_logs_pull)
    delete = logs_sub.add_parser("delete", help="delete logs on the card")
    _port_args(delete)
    delete.add_argument("names", nargs="+")
    delete.set_defaults(func=_cmd_logs_delete)
    start = logs_sub.add_parser("start", help="start an SD log on the board")
    _port_args(start)
    start.add_argument("name", help="file name on the card, e.g. run01.avl (an existing one is refused)")
    start.set_defaults(func=_cmd_logs_start)
    stop = logs_sub.add_parser("stop", help="close the running SD log")
    _port_args(stop)
    stop.set_defaults(func=_cmd_logs_stop)
    conv = logs_sub.add_parser(
        "convert",
        help="log file to npz, CSV, MDF4, UFF 58, WAV or .mat",
        description="npz and CSV keep every raw field with units and metadata; mf4 (ASAM MDF 4.10), uff "
        "(universal file type 58 time records), wav (32-bit float, one scale for all channels) and mat "
        "hold the sensors by name in their units, the drives in amplifier volts, rpm and gear.",
    )
    conv.add_argument("file", help="an .avclog from the board's card (avc logs pull)")
    conv.add_argument(
        "--to",
        choices=["npz", "csv", "mf4", "uff", "wav", "mat"],
        help="output format (default: from --out's extension, else npz)",
    )
    conv.add_argument("--out", help="output file (default: the log's name with the format's extension)")
    conv.add_argument(
        "--calibration",
        action="append",
        default=[],
        metavar="SENSOR=FILE",
        help="SENSOR=FILE: an avc calibrate mfc result that turns that sensor's volts into m/s^2 over the "
        "calibration's band (outside it the channel is zero); repeat per sensor",
    )
    conv.add_argument("--json", action="store_true")
    conv.set_defaults(func=_cmd_logs_convert)
    check = logs_sub.add_parser(
        "check",
        help="report what a log holds and what was lost (exit 1 if damaged or not closed cleanly)",
        description="Print what a log holds and exactly what it lost: damaged byte ranges, lost records and "
        "blocks with their sample ranges, duplicates, out-of-order data, another file's records in reused "
        "clusters, the unwritten tail of a power cut. Exit 0 only for a whole, cleanly closed log.",
    )
    check.add_argument("file", help="an .avclog from the board's card (avc logs pull)")
    check.set_defaults(func=_cmd_logs_check)

    vb = sub.add_parser(
        "virtual-board",
        help="the firmware and the simulated gearbox behind a serial port",
        description="Run the firmware's native build with the simulator behind a pseudo-terminal "
        "and print its port; every board command works against it (flash excepted).",
    )
    vb.add_argument("--log-dir", default="virtual-sd", help="directory that serves as the SD card")
    vb.add_argument(
        "--plant", help="modal model JSON, or housing-demo (default: the demonstration gearbox, housing and gear train)"
    )
    vb.add_argument("--seconds", type=number(0.001, 1e7, "s"), help="stop after this much simulated time")
    vb.add_argument("--port-file", help="also write the port name to this file")
    vb.add_argument("--serial", type=integer(0, 2**32 - 1), default=1, help="serial number it reports")
    vb.add_argument("--fast", action="store_true", help="do not pace to real time")
    vb.add_argument(
        "--fs",
        type=number(5000.0, 200000.0, "Hz"),
        default=20000.0,
        help="sample rate (the plant is built for it; default 20000)",
    )
    vb.add_argument(
        "--bus-pipeline",
        action="store_true",
        help="start with the board setting bus_pipeline = true: the SPI frames overlap the computation, "
        "up to 100 kHz with 8 channels, two samples more loop latency",
    )
    vb.add_argument(
        "--speed",
        choices=["host", "tach", "can"],
        default="host",
        help="the board's speed source: host (avc rpm drives the gearbox; default), or the simulated bench's "
        "tachometer or CAN frames (the bench runs --profile)",
    )
    vb.add_argument(
        "--profile",
        help="with --speed tach or can: runup (3rd gear, 1000 to 5000 1/min in 90 s; default), "
        "steady:RPM,GEAR, or a CSV of time_s, rpm, gear rows",
    )
    vb.add_argument(
        "--tach-pulses",
        type=number(1.0, 1000.0, "pulses per revolution"),
        default=1.0,
        help="the bench tachometer's pulses per input-shaft revolution (default 1)",
    )
    vb.set_defaults(func=_cmd_virtual_board)
