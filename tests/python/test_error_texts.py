"""Every field name and reason the board can send fits its slot in avc_msg_config_error_t
whole (field[48], reason[76] with the terminator): a name cut at 47 characters told the
user nothing. The names are collected from the firmware sources the way they are passed
to the error helpers, so a new, longer one fails here."""

from __future__ import annotations

import re
from pathlib import Path

from avc.native import ffi

ROOT = Path(__file__).resolve().parents[2]
FIELD = ffi.sizeof(ffi.typeof("avc_msg_config_error_t").fields[5][1].type) - 1
REASON = ffi.sizeof(ffi.typeof("avc_msg_config_error_t").fields[6][1].type) - 1
SECTIONS = ("controller", "board", "ident", "log", "stream", "table")


def literals(pattern: str, files: list[Path]) -> set[str]:
    found: set[str] = set()
    for f in files:
        # Adjacent C string literals are one string: join them first.
        text = re.sub(r'"\s*\n\s*"', "", f.read_text())
        found |= set(re.findall(pattern, text))
    return found


def test_the_slots_are_what_the_protocol_says() -> None:
    assert ffi.typeof("avc_msg_config_error_t").fields[5][0] == "field" and FIELD == 47
    assert ffi.typeof("avc_msg_config_error_t").fields[6][0] == "reason" and REASON == 75


def test_every_field_name_fits_with_its_section() -> None:
    core = [ROOT / "firmware/core/src/validate.cpp"]
    app = sorted((ROOT / "firmware/app/src").glob("*.cpp"))
    # The core names fields as the first string argument of its checks and failures.
    names = literals(r'(?:fail|out_of_range|check_range|check_sensor)\([^"]*"([a-z_.]+)"', core)
    names |= literals(r'(?:field_error|range_error)\("([a-z_.]+)"', app)
    assert {"level_average_s", "guard_retake_fraction", "amplitude_v", "sensor_channel"} <= names
    too_long = sorted(f"{s}.{n}" for s in SECTIONS for n in names if len(f"{s}.{n}") > FIELD)
    assert not too_long


def test_every_reason_fits() -> None:
    app = sorted((ROOT / "firmware/app/src").glob("*.cpp"))
    reasons = literals(r'(?:field_error|range_error)\("[a-z_.]+",\s*(?:[^,"]*,\s*[^,"]*,\s*)?"([^"]+)"', app)
    reasons |= literals(r'case AVC_ERR_[A-Z_]+: return "([^"]+)";', [ROOT / "firmware/core/src/validate.cpp"])
    assert len(reasons) > 20
    too_long = sorted(r for r in reasons if len(r) > REASON)
    assert not too_long
