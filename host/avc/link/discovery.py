"""Finding Teensy boards by USB ID (PJRC's vendor ID 0x16C0; serial product IDs)."""

from __future__ import annotations

from dataclasses import dataclass

from serial.tools import list_ports

PJRC_VID = 0x16C0
# USB types of Teensyduino that present a CDC serial port (serial, dual, triple, serial+HID...).
TEENSY_SERIAL_PIDS = {0x0483: "serial", 0x048B: "dual serial", 0x048C: "triple serial", 0x0487: "serial + HID"}
TEENSY_BOOTLOADER_PID = 0x0478  # HalfKay: a board waiting to be flashed (no serial port)


@dataclass(frozen=True)
class BoardPort:
    device: str
    serial_number: str
    usb_type: str
    description: str


def find_boards() -> list[BoardPort]:
    found = []
    for port in list_ports.comports():
        if port.vid == PJRC_VID and port.pid in TEENSY_SERIAL_PIDS:
            found.append(
                BoardPort(port.device, port.serial_number or "", TEENSY_SERIAL_PIDS[port.pid], port.description)
            )
    return sorted(found, key=lambda p: p.device)
