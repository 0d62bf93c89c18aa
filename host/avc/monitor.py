"""`avc monitor`: what the controller is doing, in the terminal or as JSON lines.

Per harmonic: its frequency, its level at each sensor before control started and now (dB
in the sensor's unit, from the board's lock-in meter), and the drive it takes against
the output chain's limit; failed sensors by name, the guard, faults with their meaning,
the speed source, and the link, chip and log counters. `snapshot` is the plain-data view
the JSON lines, the live view and the tests share.
"""

from __future__ import annotations

import json
import math
import sys
import time
from typing import Any, TextIO

from .binding import Fault, State
from .board_config import actuator_names, sensor_names, sensor_units
from .link import Board

SOURCES = {0: "host", 1: "tachometer", 2: "CAN"}

FAULT_MEANING = {
    "DIVERGENCE": "a controlled level rose above its level before control by the guard margin: faded out; check "
    "the secondary path (identify again) and the step size",
    "NOT_FINITE_INPUT": "a sensor sample was NaN or infinite",
    "NOT_FINITE_STATE": "the coefficients or the output became NaN or infinite: reset",
    "SENSOR_FAILED": "a sensor sat at a rail too long and was dropped: check its cable and conditioning",
    "NO_ERROR_SENSOR": "every sensor the algorithm needs has failed",
    "BUS": "an SPI transfer did not complete in time: the DAC was shut down at once; check the wiring",
    "SPEED_LOST": "the speed source fell silent or jumped: faded out; check the tachometer or CAN link",
}
STATE_MEANING = {
    "IDLE": "output at V_DC, levels tracked",
    "ARMING": "measuring the levels before control",
    "RUNNING": "adapting and driving",
    "FADING": "a fault: the output ramps to V_DC, adaptation frozen",
    "FAULTED": "output at V_DC, waiting for avc control clear and start",
}


def level_db(amplitude: float, unit: str, per_volt: float) -> float | None:
    """A tone's peak amplitude at the pin (V) as dB re 1 um/s^2 for accelerations, else
    re 1 of its unit (1 V for volts); None for no level."""
    value = amplitude * per_volt
    if not value > 0:
        return None
    reference = 1e-6 if unit == "m/s^2" else 1.0
    return 20.0 * math.log10(value / reference)


def db_label(unit: str) -> str:
    return "dB re 1 um/s^2" if unit == "m/s^2" else f"dB re 1 {unit}"


def snapshot(st: Any, config: Any) -> dict[str, Any]:
    """The status as plain data, sensors and actuators by name."""
    c = st.controller
    names = sensor_names(config.board)
    units = sensor_units(config.board)
    drives = actuator_names(config.board)
    n_harmonics = int(c.n_harmonics) if st.configured else 0
    harmonics = []
    for n in range(n_harmonics):
        levels = {}
        for s, name in enumerate(names):
            unit, vpu = units[s]
            per_volt = 1.0 / vpu if unit != "V" else 1.0
            before = level_db(float(st.harmonic_level_before_v[n][s]), unit, per_volt)
            now = level_db(float(st.harmonic_level_v[n][s]), unit, per_volt)
            levels[name] = {
                "before_db": before,
                "now_db": now,
                "change_db": None if before is None or now is None else now - before,
                "unit": db_label(unit),
            }
        harmonics.append(
            {
                "frequency_hz": float(c.frequencies_hz[n]),
                "active": bool(c.active_harmonics >> n & 1),
                "mu": float(c.mu[n]),
                # Path tracking: the estimate's phase against the table (0 without tracking).
                "path_phase_error_deg": float(c.path_phase_error_deg[n]),
                "step_scale": float(c.step_scale[n]),
                "levels": levels,
            }
        )
    n_actuators = int(config.controller.n_actuators) if st.configured else 0
    limit = float(st.drive_limit_v)
    faults = [f.name for f in Fault if f.value and int(c.faults) & f.value]
    return {
        "time": time.time(),
        "samples": int(st.samples),
        "state": State(int(c.state)).name.lower(),
        "state_meaning": STATE_MEANING[State(int(c.state)).name],
        "configured": bool(st.configured),
        "faults": [{"name": f.lower(), "meaning": FAULT_MEANING.get(f or "", "")} for f in faults if f],
        "failed_sensors": [names[s] for s in range(len(names)) if c.failed_sensors >> s & 1],
        "output_gain": float(c.output_gain),
        "guard": {
            "objective_db_re_1v2": 10 * math.log10(max(float(c.objective_level), 1e-30)),
            "before_db_re_1v2": 10 * math.log10(float(c.objective_level_before))
            if c.objective_level_before > 0
            else None,
        },
        "rpm": float(c.rpm),
        "gear": int(c.gear),
        "harmonics": harmonics,
        "drives": [
            {
                "name": drives[a] if a < len(drives) else f"a{a}",
                "amplitude_v": float(st.drive_amplitude_v[a]),
                "limit_v": limit,
                "headroom_v": limit - float(st.drive_amplitude_v[a]),
                "saturated": bool(c.saturated >> a & 1),
            }
            for a in range(n_actuators)
        ],
        "sensor_rms_v": {name: math.sqrt(max(float(st.level_v2[s]), 0.0)) for s, name in enumerate(names)},
        "speed": {
            "source": SOURCES.get(int(st.speed.source), str(st.speed.source)),
            "valid": bool(st.speed.valid),
            "rpm": float(st.speed.rpm),
            "rate_rpm_s": float(st.speed.rate_rpm_s),
            "gear": int(st.speed.gear),
            **{
                k: int(getattr(st.speed, k))
                for k in (
                    "events",
                    "lost",
                    "jumps",
                    "dropped",
                    "glitches",
                    "missing",
                    "bad_values",
                    "foreign_frames",
                    "bad_length_frames",
                    "bus_errors",
                )
            },  # fmt: skip
        },
        "board": {
            "fs_hz": float(config.board.fs_hz),
            "bus_pipeline": bool(config.board.bus_pipeline),
            "load": float(st.load),
            **{
                k: int(getattr(st, k))
                for k in (
                    "missed_ticks",
                    "late_samples",
                    "max_cycles",
                    "flagged_samples",
                    "adc_id_errors",
                    "dac_shutdowns",
                    "bus_timeouts",
                    "ring_dropped",
                    "stream_dropped",
                )
            },  # fmt: skip
        },
        "link": {k: int(getattr(st.link, k)) for k, _ in _fields("avc_link_counters_t")},
        "log": {
            "state": ["idle", "recording", "failed"][int(st.log_state)],
            **{
                k: int(getattr(st, k))
                for k in ("log_records", "log_bytes", "log_dropouts", "log_write_errors", "log_syncs")
            },  # fmt: skip
        },
    }


def _fields(ctype: str) -> list[tuple[str, Any]]:
    from .native import ffi

    return list(ffi.typeof(ctype).fields)


def _db(value: float | None) -> str:
    return "   --" if value is None else f"{value:6.1f}"


def format_snapshot(snap: dict[str, Any], identity: dict[str, Any]) -> str:
    lines = [
        f"{identity['board']} fw {identity['firmware_version']} ({identity['build']})  "
        f"fs {snap['board']['fs_hz']:.0f} Hz  buses {'pipelined' if snap['board']['bus_pipeline'] else 'polled'}  "
        f"samples {snap['samples']}  "
        f"load {100 * snap['board']['load']:.1f} %",
        f"controller {'configured' if snap['configured'] else 'not configured'}: {snap['state']} "
        f"({snap['state_meaning']})  output gain {snap['output_gain']:.2f}  at {snap['rpm']:.1f} 1/min, "
        f"gear {snap['gear']}",
    ]
    for fault in snap["faults"]:
        lines.append(f"  FAULT {fault['name']}: {fault['meaning']}")
    if snap["failed_sensors"]:
        lines.append(f"  failed sensors: {', '.join(snap['failed_sensors'])}")
    guard = snap["guard"]
    lines.append(
        f"guard: objective {guard['objective_db_re_1v2']:.1f} dB re 1 V^2 (before control "
        f"{_db(guard['before_db_re_1v2']).strip()})"
    )
    sp = snap["speed"]
    line = (
        f"speed from {sp['source']}: {'valid' if sp['valid'] else 'NOT VALID'}  {sp['rpm']:.1f} 1/min  "
        f"{sp['rate_rpm_s']:+.1f} 1/min/s  gear {sp['gear']}"
    )
    if sp["source"] != "host":
        line += f"  events {sp['events']} lost {sp['lost']} jumps {sp['jumps']} dropped {sp['dropped']}"
        if sp["source"] == "tachometer":
            line += f" glitches {sp['glitches']} missing {sp['missing']}"
        else:
            line += (
                f" bad values {sp['bad_values']} foreign {sp['foreign_frames']} bad length "
                f"{sp['bad_length_frames']} bus errors {sp['bus_errors']}"
            )
    lines.append(line)
    if snap["harmonics"]:
        head = "".join(
            f"  {h['frequency_hz']:8.1f} Hz{'' if h['active'] else ' off':4}      " for h in snap["harmonics"]
        )
        lines.append(f"{'sensor':8}{head}")
        lines.append(f"{'':8}" + "  before    now change" * len(snap["harmonics"]))
        first = snap["harmonics"][0]["levels"]
        for name in first:
            cells = "".join(
                f"  {_db(h['levels'][name]['before_db'])} {_db(h['levels'][name]['now_db'])} "
                f"{_db(h['levels'][name]['change_db'])}"
                for h in snap["harmonics"]
            )
            lines.append(f"{name:8}{cells}   {first[name]['unit']}")
    for d in snap["drives"]:
        share = 100 * d["amplitude_v"] / d["limit_v"] if d["limit_v"] > 0 else float("nan")
        lines.append(
            f"drive {d['name']}: {d['amplitude_v']:.2f} V peak of {d['limit_v']:.1f} V ({share:.0f} %), "
            f"headroom {d['headroom_v']:.2f} V{'  SATURATED' if d['saturated'] else ''}"
        )
    lines.append("sensor rms (mV): " + "  ".join(f"{n} {1e3 * v:.3f}" for n, v in snap["sensor_rms_v"].items()))
    b = snap["board"]
    lines.append(
        f"overruns {b['missed_ticks']}  late {b['late_samples']}  cycles max {b['max_cycles']}  flagged "
        f"{b['flagged_samples']}  adc id errors {b['adc_id_errors']}  dac shutdowns {b['dac_shutdowns']}  "
        f"bus timeouts {b['bus_timeouts']}  ring dropped {b['ring_dropped']}  stream dropped {b['stream_dropped']}"
    )
    link = snap["link"]
    lines.append("link " + "  ".join(f"{k.replace('_', ' ')} {v}" for k, v in link.items()))
    log = snap["log"]
    lines.append(
        f"log {log['state']}  records {log['log_records']}  bytes {log['log_bytes']}  dropouts "
        f"{log['log_dropouts']}  write errors {log['log_write_errors']}  syncs {log['log_syncs']}"
    )
    return "\n".join(lines)


def monitor(
    board: Board, interval_s: float = 0.5, count: int | None = None, out: TextIO = sys.stdout, as_json: bool = False
) -> None:
    identity = board.identify()
    shown = 0
    clear = out.isatty() and not as_json
    while count is None or shown < count:
        st = board.status()
        config = board.get_config()  # names, units and shapes as they are now
        snap = snapshot(st, config)
        host = board.counters
        snap["host"] = {"frames": host.frames, "errors": dict(host.errors), "gaps": host.seq_gaps,
                        "retries": host.retries}  # fmt: skip
        if as_json:
            out.write(json.dumps(snap) + "\n")
        else:
            text = format_snapshot(snap, identity)
            text += (
                f"\nhost: {host.frames} frames, errors {dict(host.errors)}, gaps {host.seq_gaps}, "
                f"retries {host.retries}"
            )
            out.write(("\x1b[H\x1b[2J" if clear else "") + text + "\n")
        out.flush()
        shown += 1
        if count is None or shown < count:
            time.sleep(interval_s)
