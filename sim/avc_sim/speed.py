"""The test bench's speed signals from its rpm profile: tachometer edge times and CAN
frames, as the board's capture pin and CAN controller receive them.

Tachometer: an edge each time the input shaft has turned another 1 / pulses_per_rev
(the exact inverse of the profile's angle), with Gaussian timing jitter (rms) and
optionally a missing-tooth wheel (the last teeth of each revolution absent).
CAN: a frame every period_s from a random phase, carrying the speed (and gear) of
latency_s before it was sent, encoded by cantools from a DBC (quantised to the signal's
resolution as the bench's own encoder does), arriving after its bits at the bus's
bitrate; frames may be lost; another message of the bench shares the bus.
Silences: spans with neither edges nor frames (a sensor unplugged, a gateway reset).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from avc.native import constants

from .excitation import Excitation, GearMesh, RpmProfile, gear_at

MAX_RPM = constants()["AVC_MAX_RPM"]  # the firmware's limit for the input speed


def bench_dbc() -> Path:
    """The simulated bench's DBC (speed and gear, and a torque message the board ignores)."""
    return Path(str(resources.files("avc_sim") / "data" / "bench.dbc"))


@dataclass(frozen=True)
class Tachometer:
    pulses_per_rev: float = 1.0
    jitter_s: float = 1e-6  # rms, Gaussian
    missing_teeth: int = 0  # a 60-2 wheel: pulses_per_rev 60, missing_teeth 2
    seed: int = 11


@dataclass(frozen=True)
class CanBench:
    dbc: str | None = None  # None: the simulated bench's (bench_dbc())
    message: str = "BenchSpeed"
    speed_signal: str = "InputShaftSpeed"
    gear_signal: str | None = "EngagedGear"
    period_s: float = 0.01
    latency_s: float = 0.002  # age of the values when the frame is sent
    loss: float = 0.0  # probability that a frame never arrives
    bitrate: int = 500000
    other_message: str | None = "BenchTorque"  # also on the bus, at the same period
    seed: int = 12


@dataclass
class SpeedSignals:
    """What the simulated bench sends; the board's source is chosen separately."""

    tachometer: Tachometer = field(default_factory=Tachometer)
    can: CanBench = field(default_factory=CanBench)
    silences: tuple[tuple[float, float], ...] = ()  # (start_s, stop_s): nothing arrives

    def __post_init__(self) -> None:
        self._db: Any = None
        self._rng_tach = np.random.default_rng(self.tachometer.seed)
        self._rng_can = np.random.default_rng(self.can.seed)
        self._can_phase = float(self._rng_can.uniform(0.0, self.can.period_s))
        self._counter = 0

    def database(self) -> Any:
        if self._db is None:
            import cantools

            self._db = cantools.database.load_file(str(self.can.dbc or bench_dbc()))
        return self._db

    def _silent(self, t: np.ndarray) -> np.ndarray:
        quiet = np.zeros(t.shape, dtype=bool)
        for start, stop in self.silences:
            quiet |= (t >= start) & (t < stop)
        return quiet

    def edges(self, exc: Excitation, t0: float, t1: float) -> np.ndarray:
        """Edge times of the pulses due in [t0, t1) (by their exact time; jitter may move
        one a little across the boundary, never twice or not at all), increasing."""
        tach = self.tachometer
        ppr = tach.pulses_per_rev
        z0, z1 = (float(v) for v in exc.rpm.revolutions_at(np.array([t0, t1])))
        k = np.arange(int(np.ceil(z0 * ppr)), int(np.ceil(z1 * ppr)) + 1)
        k = k[k > 0]
        if tach.missing_teeth > 0:
            teeth = int(round(ppr))
            k = k[k % teeth < teeth - tach.missing_teeth]
        exact = exc.rpm.times_at_revolutions(k / ppr)
        exact = exact[np.isfinite(exact) & (exact >= t0) & (exact < t1)]
        exact = exact[~self._silent(exact)]
        if tach.jitter_s > 0 and exact.size:
            exact = exact + tach.jitter_s * self._rng_tach.standard_normal(exact.size)
        return np.sort(exact)

    def frames(self, exc: Excitation, t0: float, t1: float) -> list[tuple[float, int, bool, bytes]]:
        """(arrival time, id, extended, data) of the frames arriving in [t0, t1): the speed
        message every period, and the bench's other message half a period after each."""
        can = self.can
        db = self.database()
        out: list[tuple[float, int, bool, bytes]] = []
        messages = [(db.get_message_by_name(can.message), self._can_phase, True)]
        if can.other_message:
            messages.append((db.get_message_by_name(can.other_message), self._can_phase + 0.5 * can.period_s, False))
        for message, phase, carries_speed in messages:
            wire_s = (47 + 8 * message.length) / can.bitrate  # a classic frame's bits, before stuffing
            first = max(int(np.ceil((t0 - wire_s - phase) / can.period_s)), 0)
            last = int(np.ceil((t1 - wire_s - phase) / can.period_s))
            sent = phase + can.period_s * np.arange(first, max(last, first))
            arrive = sent + wire_s
            keep = (arrive >= t0) & (arrive < t1) & ~self._silent(arrive)
            if carries_speed:
                keep &= self._rng_can.random(sent.size) >= can.loss
            at = np.maximum(sent - can.latency_s, 0.0)
            rpm = exc.rpm.at(at)
            gear = gear_at(exc, at)
            for i in np.flatnonzero(keep):
                values: dict[str, float] = {}
                for sig in message.signals:
                    if carries_speed and sig.name == can.speed_signal:
                        values[sig.name] = float(rpm[i])
                    elif carries_speed and can.gear_signal is not None and sig.name == can.gear_signal:
                        values[sig.name] = int(gear[i])
                    else:
                        values[sig.name] = self._counter % 256 if carries_speed else 0  # a rolling counter, torques
                if carries_speed:
                    self._counter += 1
                data = message.encode(values, strict=False)
                out.append((float(arrive[i]), int(message.frame_id), bool(message.is_extended_frame), bytes(data)))
        out.sort(key=lambda f: f[0])
        return out


@dataclass(frozen=True)
class BenchProfile:
    """What the test bench does over time: a piecewise-linear speed and gear steps."""

    rpm: RpmProfile
    gear: int = 3
    gear_changes: tuple[tuple[float, int], ...] = ()

    @staticmethod
    def runup() -> BenchProfile:
        """3rd gear, 1000 to 5000 1/min in 90 s, then held."""
        return BenchProfile(RpmProfile((0.0, 90.0, 1e9), (1000.0, 5000.0, 5000.0)), 3)

    @staticmethod
    def steady(rpm: float, gear: int) -> BenchProfile:
        return BenchProfile(RpmProfile.steady(rpm), gear)

    def excitation(self, torque_nm: float) -> Excitation:
        return Excitation(
            mesh=GearMesh(gear=self.gear, torque_nm=torque_nm), rpm=self.rpm, gear_changes=self.gear_changes
        )


class ProfileError(ValueError):
    """A profile file that cannot be used; the message names the file, line and column."""


def load_profile(path: str | Path, n_gears: int) -> BenchProfile:
    """A CSV of time_s, rpm, gear rows (a header line allowed): the speed interpolated
    between rows and held after the last, the gear from each row's time on."""
    path = Path(path)
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(f"{path}: cannot read it: {exc}") from None
    rows: list[tuple[float, float, int]] = []
    for number, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        cells = [c.strip() for c in text.split(",")]
        if len(cells) != 3:
            raise ProfileError(f"{path}: line {number}: expected time_s, rpm, gear; got {line!r}")
        try:
            t, rpm, gear_value = float(cells[0]), float(cells[1]), float(cells[2])
        except ValueError:
            if not rows and number == 1:
                continue  # a header
            raise ProfileError(f"{path}: line {number}: not numbers: {line!r}") from None
        if not (np.isfinite(t) and 0.0 <= t <= 1e7):
            raise ProfileError(f"{path}: line {number}: time_s {cells[0]}: expected 0 .. 1e7 s")
        if rows and t < rows[-1][0]:
            raise ProfileError(f"{path}: line {number}: time_s {cells[0]} is before the line above")
        if not (np.isfinite(rpm) and 0.0 <= rpm <= MAX_RPM):
            raise ProfileError(f"{path}: line {number}: rpm {cells[1]}: expected 0 .. {MAX_RPM} 1/min")
        if gear_value != int(gear_value) or not 0 <= int(gear_value) <= n_gears:
            raise ProfileError(f"{path}: line {number}: gear {cells[2]}: expected 0 (neutral) .. {n_gears}")
        rows.append((t, rpm, int(gear_value)))
    if not rows:
        raise ProfileError(f"{path}: no rows of time_s, rpm, gear")
    times = tuple(r[0] for r in rows) + (max(rows[-1][0], 0.0) + 1e9,)
    speeds = tuple(r[1] for r in rows) + (rows[-1][1],)
    changes = tuple((t, g) for (t, _, g), (_, _, before) in zip(rows[1:], rows, strict=False) if g != before)
    return BenchProfile(RpmProfile(times, speeds), rows[0][2], changes)
