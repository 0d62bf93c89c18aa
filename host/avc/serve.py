"""`avc serve`: one program owns the board's port and shares it with several local
clients (monitor, record, the live view, scripts) over a local socket.

Clients speak the board's own framed protocol to the server, exactly as to the board.
The server forwards each request under a sequence number of its own (a client's
retransmission keeps its number, so the board still answers it from its cache), routes
each response back to the client that asked under that client's numbers, and sends
events to every client. The stream is shared: the board streams the union of the
channels the clients asked for, at the finest decimation they need, and each client
receives only its own channels at its own decimation. Frames damaged between board and
server cost a gap in every client's numbering, so loss stays visible to each of them.

The socket is TCP on 127.0.0.1 (pyserial opens it as socket://127.0.0.1:PORT); the
address is kept in a small file beside the user's cache so that a tool given the
board's device path finds the server when the device is busy.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import serial

from .link import protocol as proto
from .link.protocol import C, FrameError
from .link.stream import split_frame


def address_file(port: str) -> Path:
    """Where a server for this device keeps its address (one per device path)."""
    base = Path(os.environ.get("XDG_RUNTIME_DIR") or Path.home() / ".cache") / "avc"
    return base / ("serve-" + os.path.realpath(port).strip("/").replace("/", "_") + ".url")


def served_address(port: str) -> str | None:
    """The socket:// address of a running server for this device, if any."""
    path = address_file(port)
    try:
        url = path.read_text().strip()
    except OSError:
        return None
    host, _, number = url.removeprefix("socket://").partition(":")
    try:
        with socket.create_connection((host, int(number)), timeout=0.5):
            return url
    except (OSError, ValueError):
        return None


@dataclass
class Client:
    sock: socket.socket
    name: str
    seq: int = 0  # this client's outgoing frame numbering
    stream_mask: int = 0
    stream_decimation: int = 1
    stream_anchor: int | None = None  # tick the client's decimation counts from
    lock: threading.Lock = field(default_factory=threading.Lock)
    alive: bool = True

    def send(self, kind: int, command: int, payload: bytes, ack: int = 0, status: int = 0) -> None:
        with self.lock:
            self.seq = (self.seq + 1) & 0xFFFF
            data = proto.encode(kind, self.seq, command, payload, ack=ack, status=status)
            try:
                self.sock.sendall(data)
            except OSError:
                self.alive = False

    def skip(self, frames: int) -> None:
        with self.lock:
            self.seq = (self.seq + frames) & 0xFFFF


class Server:
    def __init__(self, port: str, listen_port: int = 0) -> None:
        self.port = port
        try:
            self.serial = serial.Serial(port, baudrate=115200, timeout=0.02, exclusive=True)
        except (serial.SerialException, OSError, ValueError) as exc:
            from .link import BoardError

            raise BoardError("open", "busy" if "lock" in str(exc).lower() else "no port", f"{port}: {exc}") from None
        self.listener = socket.create_server(("127.0.0.1", listen_port))
        self.url = f"socket://127.0.0.1:{self.listener.getsockname()[1]}"
        self.clients: list[Client] = []
        self.lock = threading.Lock()
        self.write_lock = threading.Lock()
        self.routes: dict[int, tuple[Client, int]] = {}  # server seq -> (client, client seq)
        self.known: dict[tuple[int, int, int], int] = {}  # (client id, client seq, crc) -> server seq
        self.seq = 0
        self.board_seq: int | None = None
        self.stream_now = (0, 1)
        self.stop = threading.Event()
        self.forwarded = 0
        self.damaged = 0

    # ---------------------------------------------------------------- board side

    def _board_write(self, kind: int, command: int, payload: bytes) -> int:
        with self.write_lock:
            self.seq = (self.seq + 1) & 0xFFFF
            self.serial.write(proto.encode(kind, self.seq, command, payload))
            return self.seq

    def _board_loop(self) -> None:
        splitter = proto.FrameSplitter()
        while not self.stop.is_set():
            try:
                data = self.serial.read(max(1, self.serial.in_waiting))
            except (serial.SerialException, OSError, TypeError):
                if self.stop.is_set():
                    return
                continue
            for chunk in splitter.feed(data):
                try:
                    frame = proto.decode(chunk)
                except FrameError:
                    self.damaged += 1
                    self._all(lambda c: c.skip(1))
                    continue
                if self.board_seq is not None:
                    step = (frame.seq - self.board_seq) & 0xFFFF
                    if 1 < step < 4096:  # frames lost on the wire: every client sees the gap
                        self._all(lambda c, n=step - 1: c.skip(n))
                self.board_seq = frame.seq
                self._from_board(frame)

    def _all(self, action: object) -> None:
        with self.lock:
            clients = list(self.clients)
        for c in clients:
            action(c)  # type: ignore[operator]

    def _from_board(self, frame: proto.Frame) -> None:
        if frame.kind == C["AVC_KIND_RESPONSE"]:
            with self.lock:
                route = self.routes.get(frame.ack)
            if route is not None:
                client, client_seq = route
                client.send(frame.kind, frame.command, frame.payload, ack=client_seq, status=frame.status)
            return
        if frame.kind == C["AVC_KIND_STREAM"]:
            with self.lock:
                clients = [c for c in self.clients if c.stream_mask]
            for c in clients:
                payload = self._stream_for(c, frame.payload)
                if payload is not None:
                    c.send(frame.kind, frame.command, payload)
            return
        self._all(lambda c: c.send(frame.kind, frame.command, frame.payload, ack=frame.ack, status=frame.status))

    def _stream_for(self, client: Client, payload: bytes) -> bytes | None:
        """The client's channels at its decimation from a frame of the shared stream."""
        parsed = split_frame(payload)
        if parsed is None:
            return None
        head: Any = parsed[0]
        values = parsed[1]
        mask, dec, n = int(head.channel_mask), int(head.decimation), int(head.n_samples)
        channels = [b for b in range(32) if mask >> b & 1]
        ticks = (int(head.first_tick) + dec * np.arange(n, dtype=np.int64)) & 0xFFFFFFFF
        if client.stream_anchor is None:
            client.stream_anchor = int(ticks[0]) if n else None
        keep = ((ticks - (client.stream_anchor or 0)) % client.stream_decimation) == 0
        cols = [channels.index(b) for b in range(32) if client.stream_mask >> b & 1 and b in channels]
        picked = values[keep][:, cols]
        if picked.shape[0] == 0:
            return None
        head.first_tick = int(ticks[keep][0])
        head.n_samples = picked.shape[0]
        head.decimation = client.stream_decimation
        head.channel_mask = client.stream_mask & mask
        return bytes(proto.ffi.buffer(head)) + picked.astype("<u2").tobytes()

    # ---------------------------------------------------------------- client side

    def _client_loop(self, client: Client) -> None:
        splitter = proto.FrameSplitter()
        try:
            while not self.stop.is_set() and client.alive:
                try:
                    data = client.sock.recv(65536)
                except OSError:
                    break
                if not data:
                    break
                for chunk in splitter.feed(data):
                    try:
                        frame = proto.decode(chunk)
                    except FrameError:
                        continue  # the client retries; nothing damaged goes to the board
                    if frame.kind != C["AVC_KIND_REQUEST"]:
                        continue
                    if frame.command == C["AVC_CMD_STREAM"]:
                        self._stream_request(client, frame)
                    else:
                        self._forward(client, frame)
        finally:
            with self.lock:
                if client in self.clients:
                    self.clients.remove(client)
            client.sock.close()
            self._restream()

    def _forward(self, client: Client, frame: proto.Frame) -> None:
        key = (id(client), frame.seq, zlib.crc32(frame.payload) ^ frame.command)
        with self.lock:
            server_seq = self.known.get(key)
        if server_seq is not None:  # a retransmission: the same number, the board's cache answers
            with self.write_lock:
                self.serial.write(proto.encode(frame.kind, server_seq, frame.command, frame.payload))
            return
        with self.write_lock:
            self.seq = (self.seq + 1) & 0xFFFF
            server_seq = self.seq
            with self.lock:
                self.routes[server_seq] = (client, frame.seq)
                self.known[key] = server_seq
                if len(self.known) > 4096:  # old requests are answered or given up long ago
                    for old in list(self.known)[:1024]:
                        self.routes.pop(self.known.pop(old), None)
            self.serial.write(proto.encode(frame.kind, server_seq, frame.command, frame.payload))
        self.forwarded += 1

    def _stream_request(self, client: Client, frame: proto.Frame) -> None:
        try:
            m = proto.unpack("avc_msg_stream_t", frame.payload)
        except FrameError:
            client.send(C["AVC_KIND_RESPONSE"], frame.command, b"", ack=frame.seq, status=C["AVC_LINK_ERR_LENGTH"])
            return
        if not 1 <= m.decimation <= 1000:
            client.send(C["AVC_KIND_RESPONSE"], frame.command, b"", ack=frame.seq, status=C["AVC_LINK_ERR_RANGE"])
            return
        client.stream_mask, client.stream_decimation, client.stream_anchor = (
            int(m.channel_mask),
            int(m.decimation),
            None,
        )
        self._restream()
        client.send(C["AVC_KIND_RESPONSE"], frame.command, b"", ack=frame.seq, status=C["AVC_LINK_OK"])

    def _restream(self) -> None:
        with self.lock:
            wanted = [(c.stream_mask, c.stream_decimation) for c in self.clients if c.stream_mask]
        mask = 0
        for m, _ in wanted:
            mask |= m
        decimation = math.gcd(*[d for _, d in wanted]) if wanted else 1
        if wanted and self.stream_now[0]:
            # While the stream runs its decimation may fall but never rise: a coarser one
            # would start the board's ticks on another phase, and a client still recording
            # (its samples anchored to the old phase) would get none of them.
            decimation = math.gcd(decimation, self.stream_now[1])
        if (mask, decimation) != self.stream_now:
            self.stream_now = (mask, decimation)
            self._board_write(C["AVC_KIND_REQUEST"], C["AVC_CMD_STREAM"],
                              proto.pack("avc_msg_stream_t", channel_mask=mask, decimation=decimation))  # fmt: skip

    # ---------------------------------------------------------------- running

    def serve_forever(self) -> None:
        path = address_file(self.port)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.url + "\n")
        board = threading.Thread(target=self._board_loop, name="avc-serve board", daemon=True)
        board.start()
        self.listener.settimeout(0.2)
        try:
            while not self.stop.is_set():
                try:
                    sock, peer = self.listener.accept()
                except TimeoutError:
                    continue
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                client = Client(sock, f"{peer[0]}:{peer[1]}")
                with self.lock:
                    self.clients.append(client)
                threading.Thread(target=self._client_loop, args=(client,), daemon=True).start()
        finally:
            self.stop.set()
            if self.stream_now[0]:
                self._board_write(C["AVC_KIND_REQUEST"], C["AVC_CMD_STREAM"],
                                  proto.pack("avc_msg_stream_t", channel_mask=0, decimation=1))  # fmt: skip
            try:
                if path.read_text().strip() == self.url:
                    path.unlink()
            except OSError:
                pass
            self.listener.close()
            board.join(timeout=1.0)
            self.serial.close()
