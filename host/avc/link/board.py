"""Request/response client of the board link (pyserial), with a reader thread.

Every request waits for its acknowledged result; a lost request or response is
retransmitted with the same sequence number (the board answers a retransmission from
its cache instead of acting twice). Stream frames go to subscribers, events to a log.
Damaged frames from the board are counted by reason and cost that frame only.
"""

from __future__ import annotations

import collections
import os
import random
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import serial

from avc.native import ffi

from . import protocol as proto
from .protocol import C, Frame, FrameError

StreamCallback = Callable[[Frame], None]


class BoardError(RuntimeError):
    """The board refused a request; ``status`` is its AVC_LINK_* name."""

    def __init__(self, command: str, status: str, detail: str = "") -> None:
        self.command = command
        self.status = status
        self.detail = detail
        super().__init__(f"{command}: {status}" + (f" ({detail})" if detail else ""))


class LinkTimeout(BoardError):
    pass


@dataclass
class HostLinkCounters:
    frames: int = 0
    bytes: int = 0
    errors: dict[str, int] = field(default_factory=lambda: collections.defaultdict(int))
    seq_gaps: int = 0  # board frames missing between good ones
    duplicates: int = 0  # a response the board sent again (its answer to a retried request)
    missing: list[int] = field(default_factory=list)  # sequence numbers of the missing frames (first 100000)
    retries: int = 0
    timeouts: int = 0


def _open(port: str) -> Any:
    """The port, opened for this program alone; a device another program holds is
    reached through its `avc serve` if one runs, else named as busy."""
    if port.startswith("socket://"):  # avc serve's socket (socket://127.0.0.1:PORT)
        return _SocketLink(port)
    try:
        return serial.Serial(port, baudrate=115200, timeout=0.02, exclusive=True)
    except (serial.SerialException, OSError, ValueError) as exc:
        if "lock" not in str(exc).lower() and "busy" not in str(exc).lower():
            raise BoardError("open", "no port", f"cannot open {port}: {exc}") from None
    from ..serve import served_address

    url = served_address(port)
    if url is None:
        raise BoardError(
            "open",
            "busy",
            f"{port} is in use by another program (avc monitor, record or a terminal?); close it, or run "
            f"`avc serve --port {port}` once and every avc command can share the board",
        )
    return _SocketLink(url)


class _SocketLink:
    """avc serve's socket with the few serial-port calls Board uses; a read returns what
    has arrived (pyserial's socket:// reads byte by byte when asked for what waits)."""

    def __init__(self, url: str) -> None:
        import socket

        host, _, number = url.removeprefix("socket://").partition(":")
        try:
            self._sock = socket.create_connection((host, int(number)), timeout=2.0)
        except (OSError, ValueError) as exc:
            raise BoardError("open", "no server", f"cannot reach {url}: {exc} (is avc serve running?)") from None
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock.settimeout(0.02)
        self.in_waiting = 0

    def read(self, size: int = 1) -> bytes:
        try:
            data = self._sock.recv(65536)
        except TimeoutError:
            return b""
        if not data:
            raise OSError("avc serve closed the connection")
        return data

    def write(self, data: bytes) -> int:
        self._sock.sendall(data)
        return len(data)

    def close(self) -> None:
        self._sock.close()


class Board:
    """One board on a serial port (USB CDC of a Teensy, or a virtual board's pty), or on
    the socket of an `avc serve` that shares one."""

    def __init__(self, port: str, timeout_s: float = 1.0, retries: int = 4) -> None:
        self.port = port
        self.timeout_s = timeout_s
        self.retries = retries
        self.counters = HostLinkCounters()
        self.events: collections.deque[Frame] = collections.deque(maxlen=1000)
        self._serial = _open(port)
        self._seq = random.randrange(1 << 16)  # a new session never matches the board's cached one
        self._lock = threading.Lock()
        self._responses: dict[int, Frame] = {}
        self._arrived = threading.Condition()
        self._subscribers: list[StreamCallback] = []
        self._last_board_seq: int | None = None
        self._splitter = proto.FrameSplitter()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read_loop, name=f"avc-link {port}", daemon=True)
        self._reader.start()

    # ------------------------------------------------------------ plumbing

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=2.0)
        self._serial.close()

    def __enter__(self) -> Board:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def subscribe(self, callback: StreamCallback) -> None:
        self._subscribers.append(callback)

    def unsubscribe(self, callback: StreamCallback) -> None:
        self._subscribers.remove(callback)

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._serial.read(max(1, self._serial.in_waiting))
            except (serial.SerialException, OSError, TypeError):
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            if not data:
                continue
            self.counters.bytes += len(data)
            before = self._splitter.oversize
            for chunk in self._splitter.feed(data):
                self._on_chunk(chunk)
            self.counters.errors["oversize"] += self._splitter.oversize - before

    def _on_chunk(self, chunk: bytes) -> None:
        try:
            frame = proto.decode(chunk)
        except FrameError as exc:
            self.counters.errors[exc.reason] += 1
            return
        self.counters.frames += 1
        if self._last_board_seq is not None:
            step = (frame.seq - self._last_board_seq) & 0xFFFF
            if step == 0 or step >= 0x8000:
                # Behind the newest: a cached response sent again. Not a gap, and the
                # newest sequence number stays the reference.
                self.counters.duplicates += 1
                self._dispatch(frame)
                return
            if step - 1 < 4096:  # a larger jump: the board restarted
                self.counters.seq_gaps += step - 1
                if len(self.counters.missing) < 100000:
                    self.counters.missing.extend((self._last_board_seq + k) & 0xFFFF for k in range(1, step))
        self._last_board_seq = frame.seq
        self._dispatch(frame)

    def _dispatch(self, frame: Frame) -> None:
        if frame.kind == C["AVC_KIND_RESPONSE"]:
            with self._arrived:
                self._responses[frame.ack] = frame
                self._arrived.notify_all()
        elif frame.kind == C["AVC_KIND_STREAM"]:
            for callback in list(self._subscribers):
                callback(frame)
        else:
            self.events.append(frame)

    def request(self, command: int, payload: bytes = b"", timeout_s: float | None = None) -> Frame:
        """Send a request and wait for its result; raises BoardError unless it is ok."""
        timeout = self.timeout_s if timeout_s is None else timeout_s
        with self._lock:
            self._seq = (self._seq + 1) & 0xFFFF
            seq = self._seq
            data = proto.encode(C["AVC_KIND_REQUEST"], seq, command, payload)
            for attempt in range(self.retries + 1):
                if attempt:
                    self.counters.retries += 1
                self._serial.write(data)
                deadline = time.monotonic() + timeout
                with self._arrived:
                    while seq not in self._responses:
                        left = deadline - time.monotonic()
                        if left <= 0:
                            break
                        self._arrived.wait(left)
                    frame = self._responses.pop(seq, None)
                if frame is not None:
                    break
            else:
                self.counters.timeouts += 1
                raise LinkTimeout(proto.command_name(command), "timeout", f"no answer after {self.retries + 1} tries")
        if frame.status != C["AVC_LINK_OK"]:
            raise BoardError(
                proto.command_name(command), proto.status_name(frame.status), proto.error_detail(frame.payload)
            )
        return frame

    # ------------------------------------------------------------ commands

    def identify(self) -> dict[str, Any]:
        m = proto.unpack("avc_msg_identity_t", self.request(C["AVC_CMD_IDENTIFY"]).payload)
        v = m.firmware_version
        return {
            "protocol_version": m.protocol_version,
            "firmware_version": f"{v >> 16}.{(v >> 8) & 0xFF}.{v & 0xFF}",
            "firmware": proto.text(m.firmware),
            "build": proto.text(m.build),
            "board": proto.text(m.board),
            "fs_hz": m.fs_hz,
            "adc_channels": m.adc_channels,
            "max_sensors": m.max_sensors,
            "max_actuators": m.max_actuators,
            "max_harmonics": m.max_harmonics,
            "max_table_points": m.max_table_points,
            "serial": m.serial,
        }

    def get_config(self) -> Any:
        """avc_msg_config_t (board, controller, flags = 1 when configured)."""
        return proto.unpack("avc_msg_config_t", self.request(C["AVC_CMD_GET_CONFIG"]).payload)

    def set_config(
        self, config: Any, use_transmissibility: bool = False, timeout_s: float = 3.0, board_only: bool = False
    ) -> None:
        """config: an avc_msg_config_t (from get_config, edited). Validated on the board;
        a rejected one leaves the running configuration in place. board_only: apply the
        board settings and leave the controller as it is (configured or not)."""
        config.flags = (C["AVC_SET_CONFIG_USE_TRANSMISSIBILITY"] if use_transmissibility else 0) | (
            C["AVC_SET_CONFIG_BOARD_ONLY"] if board_only else 0
        )
        self.request(C["AVC_CMD_SET_CONFIG"], bytes(ffi.buffer(config)), timeout_s=timeout_s)

    def write_table(self, table: int, freqs_hz: np.ndarray, values: np.ndarray, pipelined: bool = False) -> None:
        """values complex (n_points, rows, cols): staged on the board until SET_CONFIG.
        pipelined: the table was measured with bus_pipeline (the board refuses it under the
        other setting)."""
        freqs = np.asarray(freqs_hz, dtype=np.float32)
        h = np.asarray(values, dtype=np.complex64)
        if h.ndim != 3 or h.shape[0] != freqs.size:
            raise ValueError(f"table values must be (n_points, rows, cols) with n_points = {freqs.size}")
        n, rows, cols = h.shape
        step = C["AVC_TABLE_CHUNK_POINTS"]
        for first in range(0, n, step):
            count = min(step, n - first)
            head = proto.pack(
                "avc_msg_table_chunk_t", table=table, rows=rows, cols=cols, pipelined=int(pipelined), n_points=n,
                first_point=first, count=count,
            )  # fmt: skip
            body = np.empty((count, 1 + 2 * rows * cols), dtype=np.float32)
            body[:, 0] = freqs[first : first + count]
            cells = h[first : first + count].reshape(count, rows * cols)
            body[:, 1::2] = cells.real
            body[:, 2::2] = cells.imag
            self.request(C["AVC_CMD_TABLE_WRITE"], head + body.tobytes())

    def read_table(self, table: int) -> tuple[np.ndarray, np.ndarray]:
        freqs: list[np.ndarray] = []
        values: list[np.ndarray] = []
        first, total = 0, None
        while total is None or first < total:
            req = proto.pack("avc_msg_table_read_t", table=table, first_point=first, count=C["AVC_TABLE_CHUNK_POINTS"])
            payload = self.request(C["AVC_CMD_TABLE_READ"], req).payload
            c = proto.unpack("avc_msg_table_chunk_t", payload)
            total, rows, cols = c.n_points, c.rows, c.cols
            body = np.frombuffer(payload, dtype=np.float32, offset=ffi.sizeof("avc_msg_table_chunk_t"))
            body = body.reshape(c.count, 1 + 2 * rows * cols)
            freqs.append(body[:, 0].copy())
            values.append((body[:, 1::2] + 1j * body[:, 2::2]).reshape(c.count, rows, cols))
            first += c.count
        return np.concatenate(freqs).astype(float), np.concatenate(values).astype(complex)

    def set_rpm(self, rpm: float, gear: int | None = None) -> None:
        """The input speed (host speed source), and the gear if given (else it stays)."""
        flags = C["AVC_RPM_KEEP_GEAR"] if gear is None else 0
        self.request(C["AVC_CMD_SET_RPM"], proto.pack("avc_msg_rpm_t", rpm=rpm, gear=gear or 0, flags=flags))

    def set_gear(self, gear: int) -> None:
        """Only the engaged gear (0: not known), whatever gives the speed."""
        self.request(
            C["AVC_CMD_SET_RPM"], proto.pack("avc_msg_rpm_t", rpm=0.0, gear=gear, flags=C["AVC_RPM_GEAR_ONLY"])
        )

    def control(self, action: str) -> None:
        code = {"start": "AVC_CONTROL_START", "stop": "AVC_CONTROL_STOP", "clear": "AVC_CONTROL_CLEAR_FAULTS"}[action]
        self.request(C["AVC_CMD_CONTROL"], proto.pack("avc_msg_control_t", action=C[code]))

    def stream(self, channel_mask: int, decimation: int = 1, max_samples: int = 0) -> None:
        self.request(
            C["AVC_CMD_STREAM"],
            proto.pack("avc_msg_stream_t", channel_mask=channel_mask, decimation=decimation, max_samples=max_samples),
        )

    def ident_start(self, **fields: Any) -> None:
        self.request(C["AVC_CMD_IDENT_START"], proto.pack("avc_msg_ident_t", **fields))

    def ident_status(self) -> Any:
        return proto.unpack("avc_msg_ident_status_t", self.request(C["AVC_CMD_IDENT_STATUS"]).payload)

    def status(self) -> Any:
        """avc_msg_status_t: controller, sample loop, chips, link and log counters."""
        return proto.unpack("avc_msg_status_t", self.request(C["AVC_CMD_STATUS"]).payload)

    def reset_counters(self) -> None:
        self.request(C["AVC_CMD_RESET_COUNTERS"])

    def log_start(self, name: str, preallocate_bytes: int = 0, overwrite: bool = False) -> None:
        """Start an SD log; a file of that name is refused unless overwrite."""
        self.request(
            C["AVC_CMD_LOG_START"],
            proto.pack(
                "avc_msg_log_start_t",
                name=name,
                preallocate_bytes=preallocate_bytes,
                flags=C["AVC_LOG_START_OVERWRITE"] if overwrite else 0,
                nonce=int.from_bytes(os.urandom(4), "little"),
            ),
        )

    def log_stop(self) -> None:
        self.request(C["AVC_CMD_LOG_STOP"], timeout_s=3.0)

    def log_list(self) -> list[tuple[str, int]]:
        files: list[tuple[str, int]] = []
        index, total = 0, 1
        while index < total:
            try:
                payload = self.request(C["AVC_CMD_LOG_LIST"], proto.pack("avc_msg_log_list_t", index=index)).payload
            except BoardError as exc:
                if exc.status == "not_found":
                    break
                raise
            e = proto.unpack("avc_msg_log_entry_t", payload)
            files.append((proto.text(e.name), int(e.size)))
            total = e.total
            index += 1
        return sorted(files)

    def log_read(self, name: str, progress: Callable[[int], None] | None = None) -> bytes:
        head_size = ffi.sizeof("avc_msg_log_read_t")
        chunk = C["AVC_LINK_MAX_PAYLOAD"] - head_size
        out = bytearray()
        while True:
            req = proto.pack("avc_msg_log_read_t", name=name, offset=len(out), count=chunk)
            payload = self.request(C["AVC_CMD_LOG_READ"], req).payload
            got = proto.unpack("avc_msg_log_read_t", payload).count
            if got == 0:
                return bytes(out)
            out += payload[head_size : head_size + got]
            if progress is not None:
                progress(got)

    def log_delete(self, name: str) -> None:
        self.request(C["AVC_CMD_LOG_DELETE"], proto.pack("avc_msg_log_name_t", name=name))
