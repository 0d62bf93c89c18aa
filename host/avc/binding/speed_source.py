"""Where the board takes the speed and gear from (avc_speed_config_t), and CAN signal
layouts read from the bench's DBC file with cantools.

A DBC signal maps onto the board's avc_can_signal_t field for field: the message's frame
id, extended flag and length (dlc), the signal's start bit as the DBC writes it (the
least significant bit for Intel byte order, the most significant for Motorola), its
length, byte order, signedness, scale and offset. The board decodes the frame with its
own code; tests/python/test_speed.py checks it against cantools' decoding.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..inputs import InputError
from ..schema import Num, OneOf, Spec, Text

# The [speed] keys a bench file and a scenario share: the board's own settings. A bench
# file adds the inline CAN layouts, a scenario the simulated bench's signals.
SPEED_SCHEMA: dict[str, Spec] = {
    "source": Text(("host", "tach", "can")),
    "timeout_s": Num(0.01, 10.0, "s"),
    "max_rate_rpm_s": Num(1.0, 100000.0, "1/min per s"),
    "tracking_s": Num(0.001, 1.0, "s"),
    "tach_pulses_per_rev": Num(1.0, 1000.0, "pulses per revolution", whole=True),
    "tach_glitch_fraction": Num(0.05, 0.9),
    "can_bitrate": OneOf(tuple(Num(b, b, "bit/s", integer=True) for b in (125000, 250000, 500000, 1000000))),
    "can_latency_s": Num(0.0, 0.5, "s"),
    "dbc": Text(),
    "speed_signal": Text(),
    "gear_signal": Text(),
}

SOURCES = {"host": 0, "tach": 1, "can": 2}
SOURCE_NAMES = {v: k for k, v in SOURCES.items()}


@dataclass(frozen=True)
class CanSignalLayout:
    frame_id: int
    dlc: int
    start_bit: int
    length: int
    byte_order: str  # "intel" (DBC @1, little endian) or "motorola" (@0, big endian)
    is_signed: bool = False
    scale: float = 1.0
    offset: float = 0.0
    extended: bool = False
    name: str = ""

    def fill(self, c: Any) -> None:
        """Into a C avc_can_signal_t (enabled)."""
        c.frame_id = int(self.frame_id)
        c.extended = 1 if self.extended else 0
        c.dlc = int(self.dlc)
        c.start_bit = int(self.start_bit)
        c.length = int(self.length)
        c.byte_order = 1 if self.byte_order == "intel" else 0
        c.is_signed = 1 if self.is_signed else 0
        c.scale = float(self.scale)
        c.offset = float(self.offset)
        c.enabled = 1


def layout_of(message: Any, signal: Any, where: str) -> CanSignalLayout:
    """A cantools message and signal as the board's layout; InputError for what a classic
    CAN board cannot decode (multiplexed, floating point, longer than 32 bits, CAN FD)."""
    name = f"{message.name}.{signal.name}"
    if message.length > 8 or getattr(message, "is_fd", False):
        raise InputError(
            f"{where}: {name}: a CAN FD frame of {message.length} bytes; the board reads classic CAN (<= 8)"
        )
    if getattr(signal, "is_multiplexer", False) or getattr(signal, "multiplexer_ids", None):
        raise InputError(f"{where}: {name}: a multiplexed signal, which the board does not decode")
    if getattr(signal, "is_float", False):
        raise InputError(f"{where}: {name}: a floating-point signal; the board decodes integer signals")
    if not 1 <= signal.length <= 32:
        raise InputError(f"{where}: {name}: {signal.length} bits; the board decodes 1 to 32")
    return CanSignalLayout(
        frame_id=int(message.frame_id),
        dlc=int(message.length),
        start_bit=int(signal.start),
        length=int(signal.length),
        byte_order="intel" if signal.byte_order == "little_endian" else "motorola",
        is_signed=bool(signal.is_signed),
        scale=float(signal.scale),
        offset=float(signal.offset),
        extended=bool(message.is_extended_frame),
        name=name,
    )


def load_dbc(path: str | Path) -> Any:
    """A cantools database; InputError naming the file for anything it cannot read."""
    import cantools

    path = Path(path)
    try:
        return cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except FileNotFoundError:
        raise InputError(f"{path}: no such DBC file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot read it: {exc}") from None
    except Exception as exc:  # cantools raises its own parse errors of several kinds
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputError(f"{path}: not a DBC file cantools can read: {first}") from None


def dbc_signal(db: Any, name: str, where: str) -> CanSignalLayout:
    """A signal by "Message.Signal", or by its name alone when only one message has it."""
    message_name, _, signal_name = name.rpartition(".")
    found = []
    for message in db.messages:
        if message_name and message.name != message_name:
            continue
        for signal in message.signals:
            if signal.name == signal_name:
                found.append((message, signal))
    if not found:
        known = sorted(f"{m.name}.{s.name}" for m in db.messages for s in m.signals)
        raise InputError(f"{where}: no signal {name!r}; the DBC has {', '.join(known) or 'no signals'}")
    if len(found) > 1:
        raise InputError(f"{where}: {name!r} is in {len(found)} messages; name it as Message.Signal")
    return layout_of(found[0][0], found[0][1], where)


@dataclass(frozen=True)
class SpeedSource:
    """The board's speed settings; defaults are the firmware's (board_settings.cpp)."""

    source: str = "host"
    timeout_s: float = 0.25
    max_rate_rpm_s: float = 5000.0
    tracking_s: float = 0.02
    tach_pulses_per_rev: float = 1.0
    tach_glitch_fraction: float = 0.5
    can_bitrate: int = 500000
    can_latency_s: float = 0.002
    can_speed: CanSignalLayout | None = None
    can_gear: CanSignalLayout | None = None

    def fill(self, c: Any) -> None:
        """Into a C avc_speed_config_t; signals not given keep what c has (disabled for
        the gear, when the source is CAN and only the speed is named)."""
        if self.source not in SOURCES:
            raise InputError(f"speed.source: {self.source!r}; expected host, tach or can")
        c.source = SOURCES[self.source]
        for name in (
            "timeout_s",
            "max_rate_rpm_s",
            "tracking_s",
            "tach_pulses_per_rev",
            "tach_glitch_fraction",
            "can_latency_s",
        ):
            setattr(c, name, float(getattr(self, name)))
        c.can_bitrate = int(self.can_bitrate)
        if self.can_speed is not None:
            self.can_speed.fill(c.can_speed)
        if self.can_gear is not None:
            self.can_gear.fill(c.can_gear)
        elif self.can_speed is not None:
            c.can_gear.enabled = 0


def bench_source(
    source: str, dbc: str | Path, speed_signal: str, gear_signal: str | None, **settings: Any
) -> SpeedSource:
    """A SpeedSource with its CAN signals taken from a DBC."""
    db = load_dbc(dbc)
    speed = dbc_signal(db, speed_signal, str(dbc))
    gear = dbc_signal(db, gear_signal, str(dbc)) if gear_signal else None
    return SpeedSource(source=source, can_speed=speed, can_gear=gear, **settings)
