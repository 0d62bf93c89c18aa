"""cffi wrapper of the compiled closed-loop kernel (sim/kernel/avc_sim.h)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from avc.binding import ConfigError, ControllerConfig, Gearbox, NativeTable, SpeedSource, raise_for_code
from avc.native import ffi, lib, sim_lib

SENSOR_FAULTS = {"stuck-low": 1, "stuck-high": 2, "disconnected": 3}


def can_frames(frames: list[tuple[float, int, bool, bytes]]) -> Any:
    """(arrival s, id, extended, data) tuples as the kernel's avc_sim_can_frame_t array."""
    c = ffi.new("avc_sim_can_frame_t[]", len(frames))
    for i, (t, frame_id, extended, data) in enumerate(frames):
        c[i].t_s, c[i].id, c[i].extended, c[i].dlc = t, frame_id, 1 if extended else 0, min(len(data), 8)
        ffi.memmove(c[i].data, data[:8], min(len(data), 8))
    return c


def default_board() -> Any:
    """The firmware's default board settings (avc_board_config_t)."""
    return _default_board()


def _default_board() -> Any:
    """The firmware's default board settings (avc_board_config_t)."""
    b = ffi.new("avc_board_config_t *")
    lib.avc_default_board_config(b)
    return b


@dataclass
class KernelPlant:
    lam: np.ndarray  # (M,) complex
    beta: np.ndarray  # (M, na) complex, per actuator volt
    c: np.ndarray  # (ns, M) complex, sensor volts before conditioning
    sos: np.ndarray  # (n_sections, 6), the same for every sensor
    bias_v: float
    adc_vref_v: float
    dac_vref_v: float
    amp_gain: float
    amp_min_v: float
    amp_max_v: float
    operating_v: float
    adc_channel: list[int]


def aligned_storage(size: int, align: int) -> tuple[Any, int]:
    """Zeroed native memory for a struct of this size and alignment (cffi's own is only
    8- or 16-byte aligned): the buffer to keep alive, and the aligned address in it."""
    buffer = ffi.new("char[]", size + align)
    start = int(ffi.cast("uintptr_t", buffer))
    return buffer, -(-start // align) * align


def plant_struct(plant: KernelPlant, keep: list[Any], bus_pipeline: bool = False) -> Any:
    """The kernel's avc_sim_plant_t over arrays kept alive in keep; bus_pipeline: the
    board's pipelined buses (their latency included)."""
    ns, na = plant.c.shape[0], plant.beta.shape[1]
    p = ffi.new("avc_sim_plant_t *")
    p.n_modes, p.n_sensors, p.n_actuators = plant.lam.size, ns, na
    for name, arr in (
        ("lam_re", plant.lam.real),
        ("lam_im", plant.lam.imag),
        ("beta_re", plant.beta.real),
        ("beta_im", plant.beta.imag),
        ("c_re", plant.c.real),
        ("c_im", plant.c.imag),
        ("sos", np.tile(plant.sos[None], (ns, 1, 1))),
    ):
        buf = np.ascontiguousarray(arr, dtype=np.float64)
        keep.append(buf)
        setattr(p, name, ffi.from_buffer("double[]", buf))
    p.n_sections = plant.sos.shape[0]
    p.bias_v, p.adc_vref_v, p.dac_vref_v = plant.bias_v, plant.adc_vref_v, plant.dac_vref_v
    p.amp_gain, p.amp_min_v, p.amp_max_v, p.operating_v = (
        plant.amp_gain,
        plant.amp_min_v,
        plant.amp_max_v,
        plant.operating_v,
    )
    for i, ch in enumerate(plant.adc_channel):
        p.adc_channel[i] = ch
    p.bus_pipeline = int(bus_pipeline)
    keep.append(p)
    return p


def faults_struct(
    sensor_faults: dict[int, tuple[str, int]] | None = None, actuator_dead: dict[int, int] | None = None
) -> Any:
    """avc_sim_faults_t: sensor index -> (kind, first sample); actuator index -> sample it dies."""
    faults = ffi.new("avc_sim_faults_t *")
    for a in range(2):
        faults.actuator_dead_sample[a] = -1
    for s, (kind, sample) in (sensor_faults or {}).items():
        faults.sensor_fault[s] = SENSOR_FAULTS[kind]
        faults.sensor_fault_sample[s] = sample
    for a, sample in (actuator_dead or {}).items():
        faults.actuator_dead_sample[a] = sample
    return faults


class VirtualBoardKernel:
    """The virtual board in native memory: plant, chips and the board's full main-loop
    application (protocol, stream, logger) on a file descriptor and a log directory."""

    def __init__(
        self,
        plant: KernelPlant,
        fs_hz: float,
        link_fd: int,
        log_dir: str,
        serial: int = 1,
        build: str = "",
        board: Any = None,
    ) -> None:
        self.ns = plant.c.shape[0]
        self._keep: list[Any] = []
        p = plant_struct(plant, self._keep)
        faults = faults_struct()
        self._keep.append(faults)
        self._storage, address = aligned_storage(int(sim_lib.avc_vboard_size()), int(sim_lib.avc_vboard_align()))
        self._ptr = ffi.cast("avc_vboard_t *", address)
        err = ffi.new("avc_error_t *")
        log_dir_c = ffi.new("char[]", log_dir.encode())
        build_c = ffi.new("char[]", build.encode())
        board_c = ffi.NULL if board is None else board
        code = sim_lib.avc_vboard_init(self._ptr, p, faults, fs_hz, link_fd, log_dir_c, serial, build_c, board_c, err)
        raise_for_code(code, err)

    def run(self, primary: np.ndarray, poll_every: int = 20) -> None:
        block = np.ascontiguousarray(primary, dtype=np.float32)
        sim_lib.avc_vboard_run(self._ptr, block.shape[0], ffi.from_buffer("float[]", block), poll_every)

    def poll(self) -> None:
        sim_lib.avc_vboard_poll(self._ptr)

    @property
    def fs_hz(self) -> float:
        return float(sim_lib.avc_vboard_fs(self._ptr))

    @property
    def rpm(self) -> float:
        return float(sim_lib.avc_vboard_rpm(self._ptr))

    @property
    def gear(self) -> int:
        return int(sim_lib.avc_vboard_gear(self._ptr))

    def status(self) -> Any:
        s = ffi.new("avc_msg_status_t *")
        sim_lib.avc_vboard_status(self._ptr, s)
        return s

    def shutdown(self) -> None:
        sim_lib.avc_vboard_shutdown(self._ptr)

    def counters(self) -> Any:
        """The chips' protocol errors and data-sheet timing violations so far."""
        c = ffi.new("avc_sim_counters_t *")
        sim_lib.avc_vboard_counters(self._ptr, c)
        return c

    def board_config(self) -> Any:
        """The board settings in use (avc_board_config_t; the host may change them)."""
        b = ffi.new("avc_board_config_t *")
        sim_lib.avc_vboard_board_config(self._ptr, b)
        return b

    def schedule_edges(self, times_s: np.ndarray) -> None:
        t = np.ascontiguousarray(times_s, dtype=np.float64)
        if t.size:
            sim_lib.avc_vboard_schedule_edges(self._ptr, ffi.from_buffer("double[]", t), t.size)

    def schedule_can(self, frames: list[tuple[float, int, bool, bytes]], bitrate: int) -> None:
        sim_lib.avc_vboard_set_can_bus_bitrate(self._ptr, bitrate)
        if frames:
            sim_lib.avc_vboard_schedule_can(self._ptr, can_frames(frames), len(frames))


class KernelSession:
    """One closed-loop (or open-loop drive) simulation in native memory."""

    def __init__(
        self,
        plant: KernelPlant,
        controller: ControllerConfig | None = None,
        secondary_path: tuple[np.ndarray, np.ndarray] | None = None,
        transmissibility: tuple[np.ndarray, np.ndarray] | None = None,
        enable_sample: int = 0,
        sensor_faults: dict[int, tuple[str, int]] | None = None,
        actuator_dead: dict[int, int] | None = None,
        bus_pipeline: bool = False,
    ) -> None:
        self.ns, self.na = plant.c.shape[0], plant.beta.shape[1]
        self._keep: list[Any] = []
        p = plant_struct(plant, self._keep, bus_pipeline)
        faults = faults_struct(sensor_faults, actuator_dead)
        self._storage, address = aligned_storage(int(sim_lib.avc_sim_size()), int(sim_lib.avc_sim_align()))
        self._ptr = ffi.cast("avc_sim_t *", address)
        err = ffi.new("avc_error_t *")
        cfg_c = path_view = ratio_view = ffi.NULL
        self.n_harmonics = 0
        if controller is not None:
            cfg_c = controller.to_c()
            self.n_harmonics = int(cfg_c.n_harmonics)
            if secondary_path is None:
                raise ConfigError(10, "secondary_path", None, "a controller needs a secondary path")
            path = NativeTable(*secondary_path, (self.ns, self.na), "secondary_path")
            self._keep.append(path)
            path_view = path.view
            if transmissibility is not None:
                ratio = NativeTable(*transmissibility, (1, 1), "transmissibility")
                self._keep.append(ratio)
                ratio_view = ratio.view
        code = sim_lib.avc_sim_init(self._ptr, p, faults, cfg_c, path_view, ratio_view, enable_sample, err)
        self._keep += [faults, cfg_c]
        raise_for_code(code, err)
        # As configured: a sensor dropped during the run lowers the controller's own count.
        self.multiplications_per_sample = int(sim_lib.avc_sim_multiplications_per_sample(self._ptr))

    def run(
        self, primary: np.ndarray, rpm: np.ndarray | None = None, drive: np.ndarray | None = None, decimation: int = 20
    ) -> dict[str, Any]:
        n = primary.shape[0]
        primary = np.ascontiguousarray(primary, dtype=np.float32)
        out = {
            "sensor_volts": np.empty((n, self.ns), dtype=np.float32),
            "actuator_volts": np.empty((n, self.na), dtype=np.float32),
            "state": np.empty(n, dtype=np.uint8),
        }
        n_coeff = (n + decimation - 1) // decimation
        coeff = np.zeros((n_coeff, self.na, max(self.n_harmonics, 1), 2), dtype=np.float32)
        operating = np.zeros((n_coeff, 2 + max(self.n_harmonics, 1)), dtype=np.float32)
        rpm_ptr = ffi.NULL if rpm is None else ffi.from_buffer("float[]", np.ascontiguousarray(rpm, np.float32))
        drive_arr = None if drive is None else np.ascontiguousarray(drive, dtype=np.float32)
        drive_ptr = ffi.NULL if drive_arr is None else ffi.from_buffer("float[]", drive_arr)
        sim_lib.avc_sim_run(
            self._ptr,
            n,
            ffi.from_buffer("float[]", primary),
            rpm_ptr,
            drive_ptr,
            ffi.from_buffer("float[]", out["sensor_volts"]),
            ffi.from_buffer("float[]", out["actuator_volts"]),
            ffi.from_buffer("float[]", coeff) if self.n_harmonics else ffi.NULL,
            ffi.from_buffer("float[]", operating) if self.n_harmonics else ffi.NULL,
            decimation,
            ffi.from_buffer("uint8_t[]", out["state"]),
        )
        out["coefficients"] = coeff[:, :, : self.n_harmonics]
        out["operating"] = operating[:, : 2 + self.n_harmonics]
        return out

    def advance_plant(self, n: int, u: np.ndarray) -> np.ndarray:
        """The plant alone for n samples at held actuator volts u; the conditioned
        secondary volts of the last sample (benchmarks: the session is not run afterwards)."""
        held = np.ascontiguousarray(u, dtype=np.float64).reshape(self.na)
        last = np.zeros(self.ns)
        code = sim_lib.avc_sim_advance_plant(
            self._ptr, n, ffi.from_buffer("double[]", held), ffi.from_buffer("double[]", last)
        )
        if code != 0:
            raise ValueError(f"advance_plant: n = {n}, expected a sample count >= 0")
        return last

    def counters(self) -> dict[str, int]:
        c = ffi.new("avc_sim_counters_t *")
        sim_lib.avc_sim_counters(self._ptr, c)
        return {name: int(getattr(c, name)) for name, _ in ffi.typeof("avc_sim_counters_t").fields}

    def set_modes(self, lam: np.ndarray, beta: np.ndarray) -> None:
        """New eigenvalues (M,) and input vectors (M, na) of the same plant, its state kept."""
        arrays = [np.ascontiguousarray(x, dtype=np.float64) for x in (lam.real, lam.imag, beta.real, beta.imag)]
        ptrs = [ffi.from_buffer("double[]", x) for x in arrays]
        sim_lib.avc_sim_set_modes(self._ptr, *ptrs)

    def controller_status(self) -> Any:
        s = ffi.new("avc_status_t *")
        sim_lib.avc_sim_controller_status(self._ptr, s)
        return s

    def use_speed_source(self, source: SpeedSource, gearbox: Gearbox, can_bus_bitrate: int = 500000) -> None:
        """The firmware's own speed tracking (tachometer or CAN) instead of the rpm array."""
        speed = ffi.new("avc_speed_config_t *")
        ffi.memmove(speed, ffi.addressof(_default_board(), "speed"), ffi.sizeof("avc_speed_config_t"))
        source.fill(speed)
        box = ffi.new("avc_gearbox_t *")
        gearbox.fill(box)
        err = ffi.new("avc_error_t *")
        raise_for_code(sim_lib.avc_sim_set_speed_source(self._ptr, speed, box, can_bus_bitrate, err), err)
        self._keep += [speed, box]

    def schedule_edges(self, times_s: np.ndarray) -> None:
        t = np.ascontiguousarray(times_s, dtype=np.float64)
        taken = sim_lib.avc_sim_schedule_edges(self._ptr, ffi.from_buffer("double[]", t), t.size)
        if taken != t.size:
            raise RuntimeError(f"the edge schedule is full: {taken} of {t.size} edges taken (schedule less ahead)")

    def schedule_can(self, frames: list[tuple[float, int, bool, bytes]]) -> None:
        if not frames:
            return
        taken = sim_lib.avc_sim_schedule_can(self._ptr, can_frames(frames), len(frames))
        if taken != len(frames):
            raise RuntimeError(f"the CAN schedule is full: {taken} of {len(frames)} frames taken")

    def set_gear(self, gear: int) -> None:
        sim_lib.avc_sim_set_gear(self._ptr, int(gear))

    def restart(self) -> None:
        """Clear faults and enable again (avc control clear, then start)."""
        sim_lib.avc_sim_restart(self._ptr)

    def speed_status(self) -> Any:
        s = ffi.new("avc_speed_status_t *")
        sim_lib.avc_sim_speed_status(self._ptr, s)
        return s
