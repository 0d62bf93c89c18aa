"""Test helper: a link that damages bytes, and knows which frames it spoiled."""

from __future__ import annotations

import os
import random
import select
import threading
import time
import tty

import serial

from avc.virtual_board import VirtualBoardProcess

__all__ = ["FaultyLink", "VirtualBoardProcess"]


class FaultyLink:
    """A pty for the host, forwarding to the board's port and back, dropping or flipping
    each byte with probability rate (half each). Board-to-host frames are tracked so the
    test knows exactly which frames the host cannot have received intact."""

    def __init__(self, board_port: str, rate: float, seed: int = 1) -> None:
        self.rate = rate
        self.rng = random.Random(seed)
        self.board = serial.Serial(board_port, timeout=0)
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.enabled = True
        self.damaged_up = 0  # host -> board bytes damaged
        self.damaged_down = 0
        # board -> host frame accounting
        self.frame_index = 0
        self._frame_damaged = False
        self._frame = bytearray()
        self.lost_frames: set[int] = set()
        self.frame_seq: dict[int, int] = {}  # frame index -> board sequence number
        self._starts_clean = True
        self._last_out = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _damage(self, data: bytes, down: bool) -> bytes:
        out = bytearray()
        for b in data:
            hit = self.enabled and self.rng.random() < self.rate
            if down and not self._frame and b != 0:
                # A frame reaches the host whole only if what came out just before it
                # is a delimiter (a damaged one merges it with its neighbour).
                self._starts_clean = self._last_out == 0
            if down and hit:
                self._frame_damaged = True
            new = None if hit and self.rng.random() < 0.5 else (b ^ (1 << self.rng.randrange(8)) if hit else b)
            if hit:
                if down:
                    self.damaged_down += 1
                else:
                    self.damaged_up += 1
            if new is not None:
                out.append(new)
                if down:
                    self._last_out = new
            if down:
                if b != 0:
                    self._frame.append(b)
                else:  # the delimiter ends frame frame_index
                    if self._frame_damaged or not self._starts_clean:
                        self.lost_frames.add(self.frame_index)
                    self._note_seq()
                    self.frame_index += 1
                    self._frame_damaged = False
        return bytes(out)

    def _note_seq(self) -> None:
        from avc.link import protocol as proto

        try:
            self.frame_seq[self.frame_index] = proto.decode(bytes(self._frame)).seq
        except proto.FrameError:
            pass
        self._frame.clear()

    def lost_seqs(self) -> list[int]:
        """Sequence numbers whose first transmission did not arrive whole. (A response the
        board sends again repeats an old number: the host treats it as a duplicate.)"""
        first: dict[int, int] = {}
        for index in sorted(self.frame_seq):
            first.setdefault(self.frame_seq[index], index)
        return sorted(seq for seq, index in first.items() if index in self.lost_frames)

    def _run(self) -> None:
        board_fd = self.board.fileno()
        while not self._stop.is_set():
            ready, _, _ = select.select([board_fd, self.master], [], [], 0.05)
            if board_fd in ready:
                data = os.read(board_fd, 65536)
                if data:
                    self._write(self.master, self._damage(data, True))
            if self.master in ready:
                try:
                    data = os.read(self.master, 65536)
                except OSError:
                    data = b""
                if data:
                    self._write(board_fd, self._damage(data, False))

    @staticmethod
    def _write(fd: int, data: bytes) -> None:
        view = memoryview(data)
        while view:
            try:
                n = os.write(fd, view)
            except BlockingIOError:
                time.sleep(0.001)
                continue
            view = view[n:]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.board.close()
        for fd in (self.master, self._slave):
            os.close(fd)
