"""The virtual board: the firmware's main-loop application and sample path (native
library) with the simulated gearbox, behind a pseudo-terminal that the host opens like
a Teensy's USB serial port. Samples advance in real time (paced by the wall clock).

Speed: with --speed host the rpm and gear the host sets drive the simulated mesh, as
before a bench gives a speed signal. With --speed tach or can the simulated bench runs
its own profile (a run-up by default) and sends tachometer edges and CAN frames (the
bench DBC shipped with the simulator) to the board's capture and CAN inputs; the board
starts with that source selected and the gearbox described, and tracks the speed itself.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
import tty
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from avc_sim.excitation import gear_at
from avc_sim.kernel import VirtualBoardKernel, default_board
from avc_sim.live import LivePrimary
from avc_sim.model import load_model
from avc_sim.runner import MOUNTING_POINTS, build_plant, model_gearbox
from avc_sim.speed import BenchProfile, SpeedSignals, Tachometer, bench_dbc

from .binding import bench_source
from .native import ffi, lib


@dataclass
class VirtualBoardOptions:
    log_dir: Path
    model: str | None = None
    sensors: tuple[str, ...] = MOUNTING_POINTS
    actuators: tuple[str, ...] = ("P10",)
    torque_nm: float = 100.0
    broadband_n_rms: float = 0.02
    serial: int = 1
    fs_hz: float = 20000.0  # the plant is discretised at this rate, and the board samples at it
    block_s: float = 0.005  # simulated per wall-clock step
    poll_every: int = 20  # samples between main-loop passes (1 ms at 20 kHz)
    realtime: bool = True
    speed: str = "host"  # the board's speed source at start: host, tach or can
    profile: BenchProfile | None = None  # what the bench does (tach, can); default: the run-up
    tach_pulses_per_rev: float = 1.0
    bus_pipeline: bool = False  # the board's pipelined buses from the start (rates above the polled 80 kHz)


class VirtualBoard:
    def __init__(self, options: VirtualBoardOptions) -> None:
        self.options = options
        options.log_dir.mkdir(parents=True, exist_ok=True)
        model = load_model(options.model)
        fs = options.fs_hz
        self.plant = build_plant(model, fs, options.sensors, options.actuators)
        self.primary = LivePrimary(self.plant, options.torque_nm, options.broadband_n_rms)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # binary link: no echo, no line discipline, no CR/LF mapping
        self.port = os.ttyname(self._slave)
        build = ffi.string(lib.avc_version()).decode()
        # The bench: its own profile and signals when it gives the speed.
        self.profile = options.profile or BenchProfile.runup()
        self.exc = self.profile.excitation(options.torque_nm) if options.speed != "host" else None
        self.signals = SpeedSignals(tachometer=Tachometer(pulses_per_rev=options.tach_pulses_per_rev))
        board = default_board()
        board.bus_pipeline = int(options.bus_pipeline)
        model_gearbox(model).fill(board.gearbox)
        # The simulated points by name, as a bench file would give them.
        board.n_sensors = len(options.sensors)
        for s, name in enumerate(options.sensors):
            board.sensor_info[s].name = name.encode()
        for a, name in enumerate(options.actuators):
            board.actuator_name[a] = name.encode()
        source = bench_source(
            options.speed,
            bench_dbc(),
            "BenchSpeed.InputShaftSpeed",
            "BenchSpeed.EngagedGear",
            tach_pulses_per_rev=options.tach_pulses_per_rev,
        )
        source.fill(board.speed)
        self.kernel = VirtualBoardKernel(
            self.plant.kernel, fs, self._master, str(options.log_dir), options.serial, build, board
        )
        self.late_steps = 0
        self.samples = 0
        self._stop = threading.Event()

    def stop(self) -> None:
        self._stop.set()

    def serve(self, duration_s: float | None = None) -> None:
        """Run until stop() (or duration_s of simulated time); the log is closed cleanly."""
        start = time.monotonic()
        simulated = 0.0
        try:
            while not self._stop.is_set() and (duration_s is None or simulated < duration_s):
                fs = self.kernel.fs_hz
                n = max(1, int(round(self.options.block_s * fs)))
                if self.exc is None:
                    block = self.primary.block(n, self.kernel.rpm, self.kernel.gear or 3)
                else:
                    t0, t1 = self.samples / fs, (self.samples + n) / fs
                    mid = 0.5 * (t0 + t1)
                    rpm = float(self.exc.rpm.at(np.array([mid]))[0])
                    block = self.primary.block(n, rpm, int(gear_at(self.exc, mid)[0]))
                    self.kernel.schedule_edges(self.signals.edges(self.exc, t0, t1))
                    self.kernel.schedule_can(self.signals.frames(self.exc, t0, t1), self.signals.can.bitrate)
                if block.shape[0] != n:
                    raise RuntimeError("primary block size")
                self.kernel.run(block, self.options.poll_every)
                self.samples += n
                simulated += n / fs
                if self.options.realtime:
                    ahead = start + simulated - time.monotonic()
                    if ahead > 0:
                        time.sleep(ahead)
                    elif ahead < -0.25:
                        # Far behind (machine stalled): re-anchor instead of racing, and say so.
                        self.late_steps += 1
                        start = time.monotonic() - simulated
        finally:
            self.kernel.shutdown()

    def close(self) -> None:
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


@contextlib.contextmanager
def serving(options: VirtualBoardOptions) -> Iterator[VirtualBoard]:
    """A virtual board serving in a thread of this process (scripts, tests); stopped,
    with its log closed, on leaving the block."""
    board = VirtualBoard(options)
    thread = threading.Thread(target=board.serve, daemon=True, name="virtual board")
    thread.start()
    try:
        yield board
    finally:
        board.stop()
        thread.join()
        board.close()


def run_cli(options: VirtualBoardOptions, duration_s: float | None, port_file: Path | None) -> int:
    board = VirtualBoard(options)
    print(f"virtual board on {board.port} (logs in {options.log_dir}); Ctrl-C stops", flush=True)
    if port_file is not None:
        port_file.write_text(board.port + "\n")

    def _stop(signum: int, frame: object) -> None:
        board.stop()

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    board.serve(duration_s)
    st = board.kernel.status()
    chips = board.kernel.counters()
    print(
        f"stopped after {board.samples} samples; ring dropped {st.ring_dropped}, stream dropped {st.stream_dropped}, "
        f"late steps {board.late_steps}; chip protocol errors {chips.adc_protocol_errors + chips.dac_protocol_errors}, "
        f"timing violations {chips.timing_violations}",
        file=sys.stderr,
    )
    board.close()
    return 0


class VirtualBoardProcess:
    """`avc virtual-board` as a user runs it: its own process, a real pty."""

    def __init__(self, log_dir: Path, extra: tuple[str, ...] = ()) -> None:
        log_dir.parent.mkdir(parents=True, exist_ok=True)
        port_file = log_dir.parent / f"{log_dir.name}.port"
        port_file.unlink(missing_ok=True)
        self.proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "avc.cli",
                "virtual-board",
                "--log-dir",
                str(log_dir),
                "--port-file",
                str(port_file),
                *extra,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        deadline = time.monotonic() + 60
        while not port_file.exists() or not port_file.read_text().strip():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(
                    f"virtual board did not start: {self.proc.stderr.read() if self.proc.stderr else ''}"
                )
            time.sleep(0.05)
        self.port = port_file.read_text().strip()
        self.log_dir = log_dir

    def stop(self) -> str:
        self.proc.terminate()
        try:
            _, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err
