"""What the board's stepped-sine identification is asked for (the fields of its start
request), with the defaults `avc identify` uses; the simulator's identification takes the
same defaults, so the two cannot part."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class IdentifySettings:
    actuator: int = 0
    n_actuators: int = 1
    points: int = 1024  # the table's maximum: 0.29 % apart from 300 to 6000 Hz
    f_start_hz: float = 300.0
    f_stop_hz: float = 6000.0
    log_spacing: bool = True
    amplitude_v: float = 20.0
    settle_s: float = 0.1  # lightly damped modes (0.5 % at 1 kHz) need ~30 ms per e-fold
    measure_s: float = 0.1
    apply: bool = False
