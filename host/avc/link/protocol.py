"""Frames of the board link (shared/avc/protocol.h): COBS(header | payload | crc32) 0x00.

Struct layouts, sizes and constants are read from the shared header through cffi, so
the host cannot drift from the firmware. COBS is the ``cobs`` package; the CRC is
``zlib.crc32`` (the firmware's table CRC is the same IEEE polynomial, tested).
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass
from typing import Any

from cobs import cobs

from avc.native import constants, ffi

C = constants()
HEADER_TYPE = "avc_frame_header_t"
HEADER_SIZE = ffi.sizeof(HEADER_TYPE)
assert HEADER_SIZE == C["AVC_LINK_HEADER_SIZE"]

_LINK_ERRORS = {
    value: name[len("AVC_LINK_ERR_") :].lower() for name, value in C.items() if name.startswith("AVC_LINK_ERR_")
}
_COMMANDS = {value: name[len("AVC_CMD_") :].lower() for name, value in C.items() if name.startswith("AVC_CMD_")}


def status_name(code: int) -> str:
    return "ok" if code == 0 else _LINK_ERRORS.get(code, f"status {code}")


def command_name(code: int) -> str:
    return _COMMANDS.get(code, f"command {code}")


class FrameError(ValueError):
    """A received frame failed a check; ``reason`` is the AVC_LINK_ERR_* name."""

    def __init__(self, reason: str, detail: str) -> None:
        self.reason = reason
        super().__init__(f"{reason}: {detail}")


@dataclass(frozen=True)
class Frame:
    kind: int
    seq: int
    ack: int
    command: int
    status: int
    payload: bytes


def pack(ctype: str, **fields: Any) -> bytes:
    """A shared-header struct as bytes, fields set by name (strings become char arrays)."""
    obj = ffi.new(f"{ctype} *")
    for name, value in fields.items():
        if isinstance(value, str):
            value = value.encode()
        setattr(obj, name, value)
    return bytes(ffi.buffer(obj))


def unpack(ctype: str, data: bytes, offset: int = 0) -> Any:
    """A shared-header struct read from bytes (a cffi object; fields by name)."""
    size = ffi.sizeof(ctype)
    if len(data) - offset < size:
        raise FrameError("length", f"{ctype} needs {size} bytes, got {len(data) - offset}")
    obj = ffi.new(f"{ctype} *")
    ffi.memmove(obj, data[offset : offset + size], size)
    return obj


def error_detail(payload: bytes) -> str:
    """The board's reason for refusing a request (avc_msg_config_error_t), as one phrase:
    the field in full, what is wrong, and the allowed range when the field has one."""
    if len(payload) != ffi.sizeof("avc_msg_config_error_t"):
        return ""
    e = unpack("avc_msg_config_error_t", payload)
    where = text(e.field) + (f"[{e.index}]" if e.index >= 0 else "")
    reason = text(e.reason)
    detail = where + (f": {reason}" if reason else "")
    if e.has_range:
        detail += f" (allowed {e.lo:.6g} .. {e.hi:.6g})"
    return detail


def text(field: Any) -> str:
    """A char-array field as str."""
    return bytes(ffi.string(field)).decode(errors="replace")


def encode(kind: int, seq: int, command: int, payload: bytes = b"", ack: int = 0, status: int = 0) -> bytes:
    if len(payload) > C["AVC_LINK_MAX_PAYLOAD"]:
        raise ValueError(f"payload of {len(payload)} bytes exceeds AVC_LINK_MAX_PAYLOAD ({C['AVC_LINK_MAX_PAYLOAD']})")
    header = pack(
        HEADER_TYPE,
        version=C["AVC_PROTOCOL_VERSION"],
        kind=kind,
        seq=seq & 0xFFFF,
        ack=ack & 0xFFFF,
        command=command,
        status=status,
        length=len(payload),
    )
    body = header + payload
    return cobs.encode(body + zlib.crc32(body).to_bytes(4, "little")) + b"\x00"


def decode(encoded: bytes) -> Frame:
    """One frame from the bytes between two delimiters; FrameError says what is wrong."""
    try:
        raw = cobs.decode(encoded)
    except cobs.DecodeError as exc:
        raise FrameError("cobs", str(exc)) from None
    if len(raw) < HEADER_SIZE + 4:
        raise FrameError("length", f"{len(raw)} bytes is shorter than a header and CRC")
    body, crc = raw[:-4], int.from_bytes(raw[-4:], "little")
    if zlib.crc32(body) != crc:
        raise FrameError("crc", "checksum mismatch")
    h = unpack(HEADER_TYPE, body)
    if h.version != C["AVC_PROTOCOL_VERSION"]:
        raise FrameError("version", f"protocol version {h.version}, this host speaks {C['AVC_PROTOCOL_VERSION']}")
    if h.length != len(body) - HEADER_SIZE:
        raise FrameError("length", f"header says {h.length} payload bytes, frame has {len(body) - HEADER_SIZE}")
    return Frame(h.kind, h.seq, h.ack, h.command, h.status, body[HEADER_SIZE:])


class FrameSplitter:
    """Cuts a byte stream at 0x00 delimiters; a frame longer than the maximum is dropped
    whole (counted), so one damaged delimiter costs at most two frames."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._discarding = False
        self.oversize = 0

    def feed(self, data: bytes) -> list[bytes]:
        out: list[bytes] = []
        limit = C["AVC_LINK_MAX_ENCODED"]
        start = 0
        while True:
            end = data.find(b"\x00", start)
            if end < 0:
                self._buf += data[start:]
                if len(self._buf) > limit:
                    self._buf.clear()
                    self._discarding = True
                return out
            self._buf += data[start:end]
            if self._discarding:
                self.oversize += 1
            elif self._buf:
                out.append(bytes(self._buf))
            self._buf.clear()
            self._discarding = False
            start = end + 1


def to_dict(obj: Any) -> Any:
    """A cffi struct (or array, or scalar) as plain Python: dicts, lists, str for char[]."""
    if not isinstance(obj, ffi.CData):
        return obj
    t = ffi.typeof(obj)
    if t.kind == "pointer":
        obj, t = obj[0], t.item
    if t.kind == "struct":
        return {name: to_dict(getattr(obj, name)) for name, _ in t.fields}
    if t.kind == "array":
        if t.item.cname == "char":
            return bytes(ffi.string(obj)).decode(errors="replace")
        return [to_dict(obj[i]) for i in range(t.length)]
    return obj
