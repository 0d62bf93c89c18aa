"""Talking to the board (or the virtual board) over its serial port.

``protocol`` frames and structs (the layouts come from shared/avc/protocol.h through
cffi), ``board`` the request/response client with its reader thread, ``discovery``
the USB lookup, ``stream`` the live-sample assembler.
"""

from .board import Board, BoardError, LinkTimeout
from .discovery import BoardPort, find_boards
from .protocol import Frame, FrameError

__all__ = ["Board", "BoardError", "BoardPort", "Frame", "FrameError", "LinkTimeout", "find_boards"]
