"""Closed-loop runs: the system-level model block for block (docs/ARCHITECTURE.md, the simulator): UUT (modal
housing with the actuators coupled), sensor chain, the firmware controller through its
own drivers and word-level chips, power amplifier, actuator.

Timing convention (also of the exported secondary path): ``actuator_volts[k]`` is the
amplifier output the controller set at sample k (held until k + 1, the DAC's zero-order
hold), ``sensor_volts[k]`` what the ADC read at sample k, bias removed. A command at k
first shows in the sensor reading at k + 1. With the board's pipelined buses
(``bus_pipeline``) both are in the step's terms, as the board's records are:
``sensor_volts[k]`` the data step k used (converted at k - 1), ``actuator_volts[k]`` what
step k commanded (on the pins from k + 1); a command at k then shows at k + 3.
"""

from __future__ import annotations

import hashlib
import time
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import ThreadpoolController
from tqdm import tqdm

from avc.binding import ControllerConfig, Gearbox, SpeedSource
from avc.native import constants, ffi

from .actuator import ImaParams, Joint
from .drift import Drift
from .excitation import DisplacementSynthesis, Excitation
from .kernel import KernelPlant, KernelSession
from .model import ModalModel, load_model
from .plant import DiscreteModal, continuous_modal, coupled_state_space, discretise, eigen
from .sensor import SensorChain, conditioning_filter
from .speed import SpeedSignals

MOUNTING_POINTS = ("MPF1", "MPF2", "MPF3", "MPB1", "MPB2", "MPB3", "MPB4")


@dataclass
class Amplifier:
    gain: float = 45.0
    min_v: float = 0.0
    max_v: float = 150.0
    operating_v: float = 60.0  # V_DC: the actuator's DC working point
    dac_vref_v: float = 3.3


@dataclass
class Scenario:
    model: ModalModel | str | Path | None = None
    fs_hz: float = 20000.0
    duration_s: float = 2.0
    control_on_s: float = 0.25
    sensors: tuple[str, ...] = MOUNTING_POINTS
    actuators: tuple[str, ...] = ("P10",)
    excitation: Excitation = field(default_factory=Excitation)
    controller: ControllerConfig | None = None
    path_phase_error_deg: float = 0.0  # fault: the controller's table rotated by this
    path_gain_error: float = 1.0
    sensor_faults: dict[str, tuple[str, float]] = field(default_factory=dict)  # name -> (kind, at_s)
    actuator_dead_s: dict[str, float] = field(default_factory=dict)
    chain: SensorChain = field(default_factory=SensorChain)
    amplifier: Amplifier = field(default_factory=Amplifier)
    ima: ImaParams = field(default_factory=ImaParams)
    table_points: int = 1024
    coefficient_decimation: int = 20
    # The board's speed source (None: the exact rpm of the profile, as a host would send
    # it) and what the simulated bench sends it (tachometer edges, CAN frames).
    board_speed: SpeedSource | None = None
    bench_signals: SpeedSignals = field(default_factory=SpeedSignals)
    restart_s: tuple[float, ...] = ()  # clear faults and start again (avc control clear, start)
    drift: Drift | None = None  # the structure's slow change while it runs
    # The controller's table as measured (freqs (F,), H (F, ns, na)), e.g. by the simulated
    # stepped sine of avc_sim.identification; None: the plant's exact discrete path.
    table: tuple[np.ndarray, np.ndarray] | None = None
    # The board's pipelined buses (board setting bus_pipeline): two samples more latency in
    # the loop, and in the exact table.
    bus_pipeline: bool = False


@dataclass
class Plant:
    """Everything built from the model for one sensor and actuator set."""

    model: ModalModel
    fs_hz: float
    sensors: tuple[str, ...]
    actuators: tuple[str, ...]
    chain: SensorChain
    amplifier: Amplifier
    kernel: KernelPlant
    primary_response: Any  # ContinuousModal: forces at the excitation points -> sensor displacement
    discrete: Any  # DiscreteModal: actuator volts -> sensor displacement

    def secondary(
        self, freqs_hz: np.ndarray, drift: Drift | None = None, at_s: float = 0.0, bus_pipeline: bool = False
    ) -> np.ndarray:
        """Exact discrete secondary path in sensor volts per actuator volt, (F, ns, na); with
        a drift, the path as it is at at_s; with the board's pipelined buses, their
        AVC_PIPELINE_DELAY_SAMPLES of latency included (the path the controller sees)."""
        disc = self.discrete
        if drift is not None and disc.evals is not None:
            lam, beta = drift.discrete(disc.evals, disc.beta, self.fs_hz, float(drift.progress(at_s)))
            disc = DiscreteModal(lam, beta, disc.c, self.fs_hz, disc.evals)
        freqs = np.asarray(freqs_hz, dtype=float)
        mech = disc.frf(freqs)
        volts = mech * (self.chain.volts_per_m * self.chain.response(freqs, self.fs_hz))[:, None, None]
        if bus_pipeline:
            volts = volts * np.exp(-2j * np.pi * freqs * PIPELINE_DELAY_SAMPLES / self.fs_hz)[:, None, None]
        return volts


PLANT_CACHE_SIZE = 8
TACH_EDGES_PER_PIECE = 4096
PIPELINE_DELAY_SAMPLES = constants()["AVC_PIPELINE_DELAY_SAMPLES"]  # the board's pipelined buses
_blas: ThreadpoolController | None = None


def one_blas_thread() -> Any:
    """BLAS held to one thread while the block runs. The controller finds the BLAS
    libraries once (about 2 ms a time otherwise): numpy's and scipy's, loaded by the
    imports above."""
    global _blas
    if _blas is None:
        _blas = ThreadpoolController()
    return _blas.limit(limits=1, user_api="blas")


_plant_cache: OrderedDict[tuple[Any, ...], Plant] = OrderedDict()


def clear_plant_cache() -> None:
    _plant_cache.clear()


def model_fingerprint(model: ModalModel) -> str:
    """A digest of everything a plant is built from in a model: modes, shapes, points."""
    digest = hashlib.sha256()
    for array in (model.freqs_hz, model.damping, model.shapes):
        a = np.ascontiguousarray(array, dtype=np.float64)
        digest.update(str(a.shape).encode())
        digest.update(a.tobytes())
    digest.update(repr([(p.name, p.kind, p.housing) for p in model.points]).encode())
    return digest.hexdigest()


def build_plant(
    model: ModalModel,
    fs_hz: float,
    sensors: tuple[str, ...],
    actuators: tuple[str, ...],
    chain: SensorChain | None = None,
    amplifier: Amplifier | None = None,
    ima: ImaParams | None = None,
    joints: dict[str, Joint] | None = None,
) -> Plant:
    """joints: the actuator joint per housing half (default actuator.JOINTS). Plants are
    kept by content (the model's modes, shapes and points, the rate, the sensors and
    actuators, chain, amplifier, actuator and joints), so that runs of one set-up (the
    demonstration's cases, a bench's repeats) decompose the coupled system once. A plant
    is not changed after it is built (a drift works on copies), so sharing it is safe."""
    chain = chain or SensorChain()
    amplifier = amplifier or Amplifier()
    key = (
        model_fingerprint(model), float(fs_hz), tuple(sensors), tuple(actuators), repr(chain), repr(amplifier),
        repr(ima or ImaParams()), repr(sorted((joints or {}).items())),
    )  # fmt: skip
    cached = _plant_cache.get(key)
    if cached is not None:
        _plant_cache.move_to_end(key)
        # The caller's own model and amplifier (the one mutable part): changing them later
        # cannot reach the cached plant its key describes. The chain is frozen.
        return replace(cached, model=model, amplifier=replace(amplifier))
    # One BLAS thread: a threaded decomposition rounds otherwise (1e-9 here), and a plant
    # must be the same bits whether a run or a caller outside one built it.
    with one_blas_thread():
        plant = _build_plant(model, fs_hz, tuple(sensors), tuple(actuators), chain, amplifier, ima, joints)
    _plant_cache[key] = replace(plant, amplifier=replace(amplifier))
    while len(_plant_cache) > PLANT_CACHE_SIZE:
        _plant_cache.popitem(last=False)
    return plant


def _build_plant(
    model: ModalModel,
    fs_hz: float,
    sensors: tuple[str, ...],
    actuators: tuple[str, ...],
    chain: SensorChain,
    amplifier: Amplifier,
    ima: ImaParams | None,
    joints: dict[str, Joint] | None,
) -> Plant:
    ss = coupled_state_space(model, list(actuators), ima or ImaParams(), joints)
    outputs = model.indices(list(sensors))
    na = len(actuators)
    decomposed = eigen(ss)
    disc = discretise(ss, fs_hz, outputs, decomposed)
    disc.beta = disc.beta[:, :na]  # the kernel's inputs are the actuator voltages
    for array in (disc.lam, disc.beta, disc.c):
        array.flags.writeable = False  # its responses are kept (DiscreteModal.frf); the kernel shares them
    excitation_inputs = [na + i for i in model.indices(model.excitation_points)]
    primary = continuous_modal(ss, outputs, excitation_inputs, decomposed)
    kernel = KernelPlant(
        lam=disc.lam,
        beta=disc.beta,
        c=disc.c * chain.volts_per_m,
        sos=chain.sos(fs_hz),
        bias_v=chain.bias_v,
        adc_vref_v=chain.adc_vref_v,
        dac_vref_v=amplifier.dac_vref_v,
        amp_gain=amplifier.gain,
        amp_min_v=amplifier.min_v,
        amp_max_v=amplifier.max_v,
        operating_v=amplifier.operating_v,
        adc_channel=list(range(len(sensors))),
    )
    return Plant(model, fs_hz, sensors, actuators, chain, amplifier, kernel, primary, disc)


class PrimaryVolts:
    """The open-loop disturbance at the sensors in volts (conditioned, noise added, no
    bias), in consecutive pieces that join to the numbers one piece of the whole run
    gives. The conditioning is applied in the frequency domain: the chain's discrete
    response (what the kernel's filters give in steady state) at every steady tone and
    noise frequency, and at a sweeping order's instantaneous frequency (as the structure's
    response is taken there). A filter in the time domain cost as much as the tones, and
    its start from rest is not a disturbance the gearbox makes. The sensor noise comes
    from its generator in order."""

    def __init__(
        self, plant: Plant, excitation: Excitation, n: int, noise_seed: int = 7, drift: Drift | None = None
    ) -> None:
        chain, fs_hz, n_sensors = plant.chain, plant.fs_hz, len(plant.sensors)
        self._displacement = DisplacementSynthesis(
            plant.model, plant.primary_response, excitation, fs_hz, n,
            output_filter=conditioning_filter(chain, fs_hz, n_sensors), drift=drift,
        )  # fmt: skip
        self._noise_v = chain.noise_v_rms
        self._rng = np.random.default_rng(noise_seed)
        self.n_sensors = n_sensors

    def next(self, count: int) -> np.ndarray:
        v = self._displacement.next(count).astype(np.float32)
        v += self._noise_v * self._rng.standard_normal(v.shape, dtype=np.float32)
        return v


class PrimaryPieces:
    """A run's disturbance made on a worker thread, piece after piece in the loop's order
    and as fast as it goes, into one array: wait(k) returns piece k once it is made.
    Leaving the block cancels what is not started and joins the worker; a piece that
    failed raises its error in wait, and the pieces after it raise at once unmade."""

    def __init__(self, synthesis: PrimaryVolts, n: int, spans: list[tuple[int, int]], beside_loop: bool = True) -> None:
        self._synthesis = synthesis
        self._beside_loop = beside_loop
        self._spans = spans
        self.volts = np.empty((n, synthesis.n_sensors), dtype=np.float32)
        self.synthesis_s = 0.0  # the worker's time making pieces
        self.waiting_s = 0.0  # the loop's time waiting for them
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="avc-primary")
        self._made: list[Future[None]] = []
        self._failed = False

    def _make(self, start: int, stop: int) -> None:
        if self._failed:
            raise RuntimeError("not made: an earlier piece of the disturbance failed")
        t = time.perf_counter()
        try:
            self.volts[start:stop] = self._synthesis.next(stop - start)
        except BaseException:
            self._failed = True  # the synthesis is sequential: nothing after it can be right
            raise
        self.synthesis_s += time.perf_counter() - t

    def __enter__(self) -> PrimaryPieces:
        # One worker takes the pieces in order: the synthesis is sequential (its generators
        # move as they are read).
        self._made = [self._pool.submit(self._make, a, b) for a, b in self._spans]
        if not self._beside_loop:
            try:
                for made in self._made:
                    made.exception()  # all made (or failed) before the loop starts; wait raises
            except BaseException:  # Ctrl-C while waiting: __exit__ will not run
                self._pool.shutdown(wait=True, cancel_futures=True)
                raise
        return self

    def wait(self, piece: int) -> np.ndarray:
        t = time.perf_counter()
        self._made[piece].result()
        self.waiting_s += time.perf_counter() - t
        start, stop = self._spans[piece]
        return self.volts[start:stop]

    def __exit__(self, *exc: object) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def primary_volts(
    plant: Plant, excitation: Excitation, n: int, noise_seed: int = 7, drift: Drift | None = None
) -> np.ndarray:
    """Open-loop disturbance at the sensors in volts (conditioned, noise added, no bias)."""
    return PrimaryVolts(plant, excitation, n, noise_seed, drift).next(n)


def model_gearbox(model: ModalModel) -> Gearbox:
    """The model's gearbox as the controller and the board describe it."""
    g = model.gears
    return Gearbox(tuple(g.pinion_teeth), tuple(g.wheel_teeth), g.final_pinion_teeth, g.final_wheel_teeth)


def _boundaries(scenario: Scenario, n: int, chunk: int) -> list[int]:
    """Chunk starts: every chunk samples, and every gear change and restart, so each
    happens at its own sample."""
    fs = scenario.fs_hz
    events = [int(round(t * fs)) for t, _ in scenario.excitation.gear_changes]
    events += [int(round(t * fs)) for t in scenario.restart_s]
    # Rounded first: an event in the last half sample rounds to n and starts no piece.
    return sorted(set(range(0, n, chunk)) | {k for k in events if 0 < k < n})


def table_grid(fs_hz: float, points: int, exact: list[float]) -> np.ndarray:
    """Controller table frequencies: a uniform grid with the scenario's fixed tones on it."""
    grid = np.linspace(100.0, 0.45 * fs_hz, points - len(exact))
    return np.unique(np.concatenate([grid, np.asarray(exact, dtype=float)]))


@dataclass
class SimResult:
    fs_hz: float
    sensor_names: list[str]
    actuator_names: list[str]
    sensor_volts: np.ndarray
    actuator_volts: np.ndarray
    primary_volts: np.ndarray
    control_on_s: float
    coefficients: np.ndarray
    coefficient_times_s: np.ndarray
    state: np.ndarray
    counters: dict[str, int]
    table_freqs_hz: np.ndarray
    secondary: np.ndarray
    multiplications_per_sample: int
    timing_s: dict[str, float]
    plant: Plant | None = None
    fault_log: list[tuple[float, int]] = field(default_factory=list)
    # At the coefficient times: the rpm, gear and frequencies the controller followed.
    operating: np.ndarray = field(default_factory=lambda: np.zeros((0, 2), np.float32))
    speed_status: dict[str, float] = field(default_factory=dict)
    bus_pipeline: bool = False

    def save_npz(self, path: str | Path) -> None:
        op = self.operating
        np.savez_compressed(
            path,
            fs_hz=self.fs_hz,
            bus_pipeline=np.bool_(self.bus_pipeline),
            rpm=op[:, 0] if op.size else np.zeros(0, np.float32),
            gear=op[:, 1].astype(np.uint8) if op.size else np.zeros(0, np.uint8),
            frequencies_hz=op[:, 2:] if op.size else np.zeros((0, 0), np.float32),
            operating_times_s=self.coefficient_times_s,
            sensor_names=np.array(self.sensor_names),
            actuator_names=np.array(self.actuator_names),
            sensor_volts=self.sensor_volts,
            actuator_volts=self.actuator_volts,
            primary_volts=self.primary_volts,
            control_on_s=self.control_on_s,
            coefficients=self.coefficients,
            coefficient_times_s=self.coefficient_times_s,
            state=self.state,
        )


def check_run(scenario: Scenario, chunk_s: float, drive: np.ndarray | None) -> int:
    """What run() cannot work with, refused before anything is built: one line each.
    Returns the run's samples."""
    n = round(scenario.duration_s * scenario.fs_hz) if np.isfinite(scenario.duration_s * scenario.fs_hz) else 0
    if not n >= 1:
        raise ValueError(
            f"duration_s: expected at least one sample at {scenario.fs_hz:g} Hz, got {scenario.duration_s}"
        )
    if not (np.isfinite(chunk_s) and chunk_s > 0):
        raise ValueError(f"chunk_s: expected a finite time above 0 s, got {chunk_s}")
    if scenario.coefficient_decimation < 1:
        raise ValueError(f"coefficient_decimation: expected 1 or more samples, got {scenario.coefficient_decimation}")
    if not 1 <= len(scenario.sensors) <= constants()["AVC_MAX_SENSORS"]:
        raise ValueError(f"sensors: expected 1 to {constants()['AVC_MAX_SENSORS']}, got {len(scenario.sensors)}")
    if drive is not None and np.shape(drive) != (n, len(scenario.actuators)):
        raise ValueError(f"drive: expected {n} samples x {len(scenario.actuators)} actuators, got {np.shape(drive)}")
    return int(n)


def run(
    scenario: Scenario,
    progress: bool = False,
    chunk_s: float = 0.5,
    drive: np.ndarray | None = None,
    transmissibility: tuple[np.ndarray, np.ndarray] | None = None,
    disturbance_beside_loop: bool = True,
) -> SimResult:
    """Run a scenario. drive: open-loop actuator volts (n_samples, n_actuators) around V_DC
    instead of the controller (identification runs); scenario.controller must be None.
    disturbance_beside_loop: make the disturbance while the loop runs (False: all of it
    first, so the loop has the cores to itself, as a benchmark of the loop alone wants).
    transmissibility: (freqs_hz, T_vp) for a projected-error controller."""
    # BLAS on one thread for the whole run, set-up included: the matrices here are small,
    # and a threaded call leaves OpenBLAS's workers spinning for a while after it, on the
    # cores the loop and the disturbance's worker need (on two cores that cost both of
    # them a third of their speed).
    with one_blas_thread():
        return _run(scenario, progress, chunk_s, drive, transmissibility, disturbance_beside_loop)


def _run(
    scenario: Scenario,
    progress: bool,
    chunk_s: float,
    drive: np.ndarray | None,
    transmissibility: tuple[np.ndarray, np.ndarray] | None,
    disturbance_beside_loop: bool,
) -> SimResult:
    n = check_run(scenario, chunk_s, drive)
    timing: dict[str, float] = {}
    t0 = time.perf_counter()
    model = scenario.model if isinstance(scenario.model, ModalModel) else load_model(scenario.model)
    plant = build_plant(
        model, scenario.fs_hz, scenario.sensors, scenario.actuators, scenario.chain, scenario.amplifier, scenario.ima
    )
    timing["plant_s"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    synthesis = PrimaryVolts(plant, scenario.excitation, n, drift=scenario.drift)
    timing["primary_s"] = time.perf_counter() - t1  # its set-up; the pieces add their time below
    t = np.arange(n) / scenario.fs_hz
    rpm = scenario.excitation.rpm.at(t).astype(np.float32) if scenario.excitation.mesh is not None else None
    drift = scenario.drift
    if drift is not None:
        chunk_s = min(chunk_s, max(drift.duration_s / 200.0, 0.01))  # the plant moves in small steps
    chunk = max(1, int(chunk_s * scenario.fs_hz))
    pieces: list[dict[str, np.ndarray]] = []
    speed = scenario.board_speed
    own_source = speed is not None and speed.source != "host"
    # The bench's signals from their seeds for every run (their generators move as they
    # are read): a scenario run twice gives one result.
    signals = replace(scenario.bench_signals)
    if own_source and speed is not None and speed.source == "tach":
        # A piece's edges must fit the virtual tachometer's schedule (8192 entries,
        # virtual_speed.hpp): at most half of it per piece.
        profile_rpm = rpm if rpm is not None else scenario.excitation.rpm.at(t)
        peak_hz = float(np.max(np.abs(profile_rpm))) / 60.0 * signals.tachometer.pulses_per_rev
        if peak_hz > 0:
            chunk = min(chunk, max(1, int(TACH_EDGES_PER_PIECE / peak_hz * scenario.fs_hz)))
    fs = scenario.fs_hz
    gear_changes = {int(round(t * fs)): g for t, g in scenario.excitation.gear_changes}
    restarts = {int(round(t * fs)) for t in scenario.restart_s}
    starts = _boundaries(scenario, n, chunk)
    spans = list(zip(starts, starts[1:] + [n], strict=True))
    index = {name: i for i, name in enumerate(scenario.sensors)}
    faults = {index[name]: (kind, int(at * scenario.fs_hz)) for name, (kind, at) in scenario.sensor_faults.items()}
    dead = {scenario.actuators.index(name): int(at * scenario.fs_hz) for name, at in scenario.actuator_dead_s.items()}
    # The loop is one thread of C; the disturbance is synthesised piece by piece on a
    # second thread, ahead of the loop. Beside the loop the worker starts now, so its
    # first piece is made while the tables and the session are set up; made before the
    # loop, it starts once they are (a bad controller setting is then told at once).
    primary = PrimaryPieces(synthesis, n, spans, disturbance_beside_loop)
    with ExitStack() as stack:
        if disturbance_beside_loop:
            stack.enter_context(primary)
        exact = (
            list(scenario.controller.fixed_hz or [])
            if scenario.controller is not None and scenario.controller.orders is None
            else []
        )
        if scenario.table is not None:
            freqs = np.asarray(scenario.table[0], dtype=float)
            secondary = plant.secondary(freqs, bus_pipeline=scenario.bus_pipeline)
            measured = np.asarray(scenario.table[1])
        else:
            freqs = table_grid(scenario.fs_hz, scenario.table_points, exact)
            secondary = measured = plant.secondary(freqs, bus_pipeline=scenario.bus_pipeline)
        table = measured * scenario.path_gain_error * np.exp(1j * np.deg2rad(scenario.path_phase_error_deg))
        session = KernelSession(
            plant.kernel,
            scenario.controller,
            (freqs, table) if scenario.controller else None,
            transmissibility=transmissibility,
            enable_sample=int(scenario.control_on_s * scenario.fs_hz),
            sensor_faults=faults,
            actuator_dead=dead,
            bus_pipeline=scenario.bus_pipeline,
        )
        if own_source and speed is not None and scenario.controller is not None:
            session.use_speed_source(speed, model_gearbox(model), signals.can.bitrate)
        if not disturbance_beside_loop:
            stack.enter_context(primary)
        fault_log: list[tuple[float, int]] = []  # (time at the end of a chunk, the faults latched then)
        kernel_s = 0.0
        t2 = time.perf_counter()
        with tqdm(
            total=n, unit="sample", unit_scale=True, disable=not progress,
            desc="closed loop" if scenario.controller is not None else "open loop",
        ) as bar:  # fmt: skip
            for piece, (start, stop) in enumerate(spans):
                if start in gear_changes:
                    session.set_gear(gear_changes[start])  # the host's post (CAN brings its own)
                if start in restarts:
                    session.restart()
                if drift is not None and plant.discrete.evals is not None:
                    level = float(drift.progress(0.5 * (start + stop) / fs))
                    session.set_modes(*drift.discrete(plant.discrete.evals, plant.discrete.beta, fs, level))
                if own_source and speed is not None:
                    t_from, t_to = start / fs, stop / fs
                    if speed.source == "tach":
                        session.schedule_edges(signals.edges(scenario.excitation, t_from, t_to))
                    else:
                        session.schedule_can(signals.frames(scenario.excitation, t_from, t_to))
                ready = primary.wait(piece)
                t_kernel = time.perf_counter()
                pieces.append(
                    session.run(
                        ready,
                        None if rpm is None else rpm[start:stop],
                        None if drive is None else drive[start:stop],
                        decimation=scenario.coefficient_decimation,
                    )
                )
                kernel_s += time.perf_counter() - t_kernel
                bar.update(stop - start)
                if scenario.controller is not None:
                    latched = int(session.controller_status().faults)
                    if latched != (fault_log[-1][1] if fault_log else 0):
                        fault_log.append((stop / fs, latched))
    timing["loop_s"] = time.perf_counter() - t2
    timing["closed_loop_s"] = kernel_s
    timing["primary_s"] += primary.synthesis_s
    timing["waiting_s"] = primary.waiting_s
    joined = {key: np.concatenate([p[key] for p in pieces]) for key in pieces[0]}
    # Coefficients were decimated per chunk: their sample times follow each chunk's start.
    coeff_times = np.concatenate(
        [
            (start + np.arange(p["coefficients"].shape[0]) * scenario.coefficient_decimation) / scenario.fs_hz
            for (start, _), p in zip(spans, pieces, strict=True)
        ]
    )
    mults = session.multiplications_per_sample
    timing["total_s"] = time.perf_counter() - t0
    return SimResult(
        fs_hz=scenario.fs_hz,
        sensor_names=list(scenario.sensors),
        actuator_names=list(scenario.actuators),
        sensor_volts=joined["sensor_volts"],
        actuator_volts=joined["actuator_volts"],
        primary_volts=primary.volts,
        control_on_s=scenario.control_on_s,
        coefficients=joined["coefficients"],
        coefficient_times_s=coeff_times,
        state=joined["state"],
        counters=session.counters(),
        table_freqs_hz=freqs,
        secondary=secondary,
        multiplications_per_sample=mults,
        timing_s=timing,
        plant=plant,
        fault_log=fault_log,
        operating=joined["operating"],
        speed_status=_speed_status(session) if own_source and scenario.controller is not None else {},
        bus_pipeline=scenario.bus_pipeline,
    )


def _speed_status(session: KernelSession) -> dict[str, float]:
    s = session.speed_status()
    return {name: float(getattr(s, name)) for name, _ in ffi.typeof("avc_speed_status_t").fields}
