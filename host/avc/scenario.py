"""Scenario files (TOML) for `avc sim run`: read, check every key, build the run.

Every section and key is listed in SCHEMA with its type; anything else is an error that
names the file, the section and key, and what is allowed. Values the controller core
rejects come back the same way (the core is the single judge of controller settings).
Nothing runs until the whole file has been checked and the controller configured.

    [plant]       file = "model.json" | "housing-demo" (default: the demonstration gearbox), fs_hz = 20000
    [run]         duration_s = 2.0, control_on_s = 0.3, restart_s = [...] (clear faults, start again)
    [sensors]     names = ["MPF1", ...]           (default: the seven mounting points)
    [actuators]   positions = ["P10"]
    [excitation]  tones_hz = [...], tone_force_n = 3.0 | [...]   (rig tones)
                  gear = 3, torque_nm = 100, rpm = 3000 | rpm_profile = "runup" | [[t, rpm], ...]
                  harmonics = [1, 2, 3], final_drive_harmonics = [1, 2], broadband_n_rms = 0.01, seed = 1,
                  gear_changes = [[t_s, gear], ...], rpm_fluctuation_percent = 0.5 (RMS, of the speed),
                  rpm_fluctuation_hz = 2 (its bandwidth)
    [speed]       the board's speed source and what the simulated bench sends it:
                  source = "host" (the exact rpm) | "tach" | "can", timeout_s, max_rate_rpm_s, tracking_s,
                  tach_pulses_per_rev, tach_glitch_fraction, tach_jitter_s, missing_teeth,
                  can_bitrate, can_period_s, can_latency_s, can_loss, dbc, speed_signal, gear_signal,
                  silences = [[start_s, stop_s], ...]
    [controller]  algorithm = "siso" | "simo" | "switched" | "mixed" | "projected"
                  harmonics_hz = [...] (fixed) | orders = [...] (rpm-synchronous), mesh = "gear" (the
                  engaged gear's mesh, default) | "final" (the final drive) | "teeth" | [... per order]
                  weights = "equal" | "path" | [...], tau_s, mu, leakage, siso_sensor = "MPB1",
                  switch_order = [...names], switch_period_s, mix_groups = [[...names]],
                  projected_measured = "MPB4", projected_virtual = "MPF1",
                  guard_margin_db, guard_time_s, fade_time_s, v_dc, v_min, v_max, ...
                  (the same section as a bench file's: avc.controller_settings lists every key)
    [faults]      sensors = [{name = "MPB2", kind = "stuck-low" | "stuck-high" | "disconnected", at_s = 1.0}]
                  actuators_dead = [{name = "P10", at_s = 1.0}], path_phase_error_deg, path_gain_error
    [drift]       the structure changing while it runs, linearly from start_s over duration_s:
                  frequency_percent = -2.0 (every mode), damping_percent, actuator_gain = 0.8 (at the end)
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from avc_sim.drift import Drift
from avc_sim.excitation import Broadband, Excitation, FluctuatingRpm, GearMesh, RpmProfile, Tones, gear_at
from avc_sim.model import ModalModel, ModelError, load_model, model_path
from avc_sim.runner import MOUNTING_POINTS, Scenario, model_gearbox
from avc_sim.speed import CanBench, SpeedSignals, Tachometer, bench_dbc

from . import controller_settings
from .binding import SPEED_SCHEMA, ConfigError, Controller, ControllerConfig, SpeedSource, dbc_signal, load_dbc
from .inputs import InputError
from .native import constants, ffi, lib
from .schema import Flag, ListOf, Num, OneOf, Spec, Table, Text, check, misplaced_key_problem

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

EXAMPLES = Path(__file__).parent / "scenarios"
MAX_RPM = constants()["AVC_MAX_RPM"]  # the core's limit for the input speed

# Every key with its kind and physical range (avc.schema): a value outside is refused with
# the file, the section, the key and what was expected, before anything runs.
SECONDS = Num(0.0, 600.0, "s")
NAME = Text()
NAMES = ListOf(NAME, 1, 8)
FORCE = Num(0.0, 10000.0, "N")
SCHEMA: dict[str, dict[str, Spec]] = {
    "plant": {"file": Text(), "fs_hz": Num(5000.0, 200000.0, "Hz", whole=True), "bus_pipeline": Flag()},
    "run": {"duration_s": Num(1e-3, 600.0, "s"), "control_on_s": SECONDS, "restart_s": ListOf(SECONDS, 1, 20)},
    "sensors": {"names": NAMES},
    "actuators": {"positions": ListOf(NAME, 1, 2)},
    "excitation": {
        "tones_hz": ListOf(Num(0.1, 100000.0, "Hz"), 1, 16),
        "tone_force_n": OneOf((FORCE, ListOf(FORCE, 1, 16))),
        "gear": Num(1, 10, integer=True),
        "torque_nm": Num(0.0, 5000.0, "N m"),
        "rpm": Num(0.0, MAX_RPM, "1/min"),
        "rpm_profile": OneOf((Text(("runup",)), ListOf(ListOf(Num(0.0, 1e6), 2, 2), 2))),
        "harmonics": ListOf(Num(1, 50, integer=True), 1, 16),
        "final_drive_harmonics": ListOf(Num(1, 50, integer=True), 0, 16),
        "broadband_n_rms": Num(0.0, 1000.0, "N"),
        "seed": Num(0, 2**31 - 1, integer=True),
        "gear_changes": ListOf(ListOf(Num(0.0, 600.0), 2, 2), 1, 20),
        # The drive line's speed fluctuation: RMS share of the speed, below a bandwidth.
        "rpm_fluctuation_percent": Num(0.0, 10.0, "% RMS"),
        "rpm_fluctuation_hz": Num(0.1, 50.0, "Hz"),
    },
    "speed": {
        **SPEED_SCHEMA,
        # The simulated bench: what the tachometer and the CAN bus deliver.
        "tach_jitter_s": Num(0.0, 1e-3, "s"),
        "missing_teeth": Num(0, 10, integer=True),
        "can_period_s": Num(0.001, 1.0, "s"),
        "can_loss": Num(0.0, 1.0),
        "silences": ListOf(ListOf(SECONDS, 2, 2), 1, 20),
    },
    "controller": controller_settings.SCHEMA,
    "faults": {
        "sensors": ListOf(
            Table(
                {"name": NAME, "kind": Text(("stuck-low", "stuck-high", "disconnected")), "at_s": SECONDS},
                ("name", "kind"),
            ),
            0,
            8,
        ),
        "actuators_dead": ListOf(Table({"name": NAME, "at_s": SECONDS}, ("name",)), 0, 2),
        "path_phase_error_deg": Num(-360.0, 360.0, "deg"),
        "path_gain_error": Num(0.0, 100.0),
    },
    "drift": {
        "start_s": SECONDS,
        "duration_s": Num(1e-3, 600.0, "s"),
        "frequency_percent": Num(-20.0, 20.0, "%"),
        "damping_percent": Num(-90.0, 500.0, "%"),
        "actuator_gain": Num(0.01, 2.0, "x"),
    },
    # Open-loop band-limited noise on the actuators instead of a controller (FRF runs).
    "drive": {
        "noise_v_rms": Num(1e-3, 40.0, "V"),
        "band_hz": ListOf(Num(0.0, 100000.0, "Hz"), 2, 2),
        "seed": Num(0, 2**31 - 1, integer=True),
    },
}
SENSOR_FAULT_KINDS = ("stuck-low", "stuck-high", "disconnected")
CORE_FIELD = {"fixed_hz": "harmonics_hz", "initial_rpm": "orders"}


class ScenarioError(ValueError):
    """A scenario file that cannot run; the message names the file, section and key."""


@dataclass
class LoadedScenario:
    path: Path
    scenario: Scenario
    model: ModalModel
    raw: dict[str, Any]

    def drive(self) -> np.ndarray | None:
        """The [drive] noise, (n_samples, n_actuators) amplifier volts around V_DC, or None."""
        body = self.raw.get("drive")
        if body is None:
            return None
        from scipy import signal

        sc = self.scenario
        n = int(round(sc.duration_s * sc.fs_hz))
        lo, hi = body.get("band_hz", [200.0, 0.45 * sc.fs_hz])
        b, a = signal.butter(4, [lo, hi], btype="band", fs=sc.fs_hz)
        rng = np.random.default_rng(int(body.get("seed", 5)))
        x = signal.lfilter(b, a, rng.standard_normal((n, len(sc.actuators))), axis=0)
        return (float(body.get("noise_v_rms", 8.0)) * x / x.std(axis=0)).astype(np.float32)


def resolve(path_or_name: str) -> Path:
    """A file path, or the name of a shipped example (see `avc sim examples`)."""
    path = Path(path_or_name)
    if path.is_file():
        return path
    example = EXAMPLES / f"{path_or_name.removesuffix('.toml')}.toml"
    if example.is_file():
        return example
    raise ScenarioError(
        f"{path_or_name}: no such file and no example of that name "
        f"(examples: {', '.join(sorted(p.stem for p in EXAMPLES.glob('*.toml')))})"
    )


def load(path_or_name: str) -> LoadedScenario:
    path = resolve(path_or_name)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8-sig"))  # -sig: editors that write a BOM
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot be read as text ({exc})") from None
    except (tomllib.TOMLDecodeError, RecursionError) as exc:
        raise ScenarioError(f"{path}: not valid TOML ({exc or 'nested too deeply'})") from None
    if not raw:
        raise ScenarioError(f"{path}: sets nothing; a scenario needs at least [excitation] (see avc sim examples)")
    where = str(path)

    def fail(section: str, key: str | None, problem: str) -> ScenarioError:
        at = f"[{section}]" + (f" {key}" if key else "")
        return ScenarioError(f"{where}: {at}: {problem}")

    for section, body in raw.items():
        if not isinstance(body, dict):
            raise ScenarioError(f"{where}: {misplaced_key_problem(section, body, SCHEMA, SCHEMA)}")
        if section not in SCHEMA:
            raise ScenarioError(f"{where}: unknown section [{section}]; allowed: {', '.join(SCHEMA)}")
        for key, value in body.items():
            allowed = SCHEMA[section]
            if key not in allowed:
                raise fail(section, key, f"unknown key; allowed in [{section}]: {', '.join(allowed)}")
            problem = check(value, allowed[key])
            if problem is not None:
                raise fail(section, key, problem)

    def get(section: str, key: str, default: Any = None) -> Any:
        return raw.get(section, {}).get(key, default)

    plant_file = get("plant", "file")
    if plant_file is not None and not plant_file.strip():
        raise fail("plant", "file", "is empty: name a model file, or leave the key out for the demonstration gearbox")
    try:
        model = load_model(model_path(plant_file, path.parent))  # beside the scenario, or a shipped model
    except ModelError as exc:
        raise fail("plant", "file", str(exc)) from None
    fs = float(get("plant", "fs_hz", 20000.0))
    if not 5000.0 <= fs <= 200000.0:
        raise fail("plant", "fs_hz", f"{fs} Hz is outside 5000-200000 Hz")
    pipelined = bool(get("plant", "bus_pipeline", False))
    rate_problem = board_rate_problem(fs, pipelined, "bus_pipeline = true")
    if rate_problem is not None:
        raise fail("plant", "fs_hz", rate_problem)
    duration = float(get("run", "duration_s", 2.0))
    control_on = float(get("run", "control_on_s", 0.3))
    if not 0.0 < duration <= 600.0:
        raise fail("run", "duration_s", "must be above 0 and at most 600 s")
    if not 0.0 <= control_on < duration:
        raise fail("run", "control_on_s", f"must lie in [0, duration_s = {duration})")

    def names(section: str, key: str, values: list[Any], kinds: tuple[str, ...]) -> list[str]:
        allowed = [p.name for p in model.points if p.kind in kinds]
        out = []
        for v in values:
            if not isinstance(v, str) or v not in allowed:
                raise fail(section, key, f"{v!r} is not one of {', '.join(allowed)}")
            out.append(v)
        if len(set(out)) != len(out):
            raise fail(section, key, "names repeat")
        return out

    sensors = names("sensors", "names", get("sensors", "names", list(MOUNTING_POINTS)), ("sensor", "reference"))
    if not 1 <= len(sensors) <= 8:
        raise fail("sensors", "names", "1 to 8 sensors")
    actuators = names("actuators", "positions", get("actuators", "positions", ["P10"]), ("candidate",))
    if not 1 <= len(actuators) <= 2:
        raise fail("actuators", "positions", "1 or 2 actuators")

    excitation, teeth = _excitation(raw.get("excitation", {}), model, fs, duration, fail)
    controller = _controller(
        raw.get("controller"), sensors, len(actuators), teeth, excitation, fs, model_gearbox(model), fail
    )
    if controller is not None and duration - control_on < 0.1:
        raise fail(
            "run", "duration_s", f"{duration:g} s ends {duration - control_on:.3g} s after control_on_s; the report "
            "needs at least 0.1 s of control (its after window is the run's last 0.5 s at most)",
        )  # fmt: skip
    board_speed, bench = _speed(raw.get("speed"), path, excitation, controller, duration, fail)
    restarts = tuple(float(t) for t in get("run", "restart_s", []))
    for i, t in enumerate(restarts):
        if not control_on < t < duration:
            raise fail("run", f"restart_s[{i}]", f"{t:g} s: between control_on_s ({control_on:g}) and the end")
    faults = raw.get("faults", {})
    sensor_faults: dict[str, tuple[str, float]] = {}
    for i, item in enumerate(faults.get("sensors", [])):
        if not isinstance(item, dict) or set(item) - {"name", "kind", "at_s"}:
            raise fail("faults", f"sensors[{i}]", "must be {name = ..., kind = ..., at_s = ...}")
        name = names("faults", f"sensors[{i}].name", [item.get("name")], ("sensor", "reference"))[0]
        if name not in sensors:
            raise fail("faults", f"sensors[{i}].name", f"{name} is not one of the run's sensors")
        kind = item.get("kind")
        if kind not in SENSOR_FAULT_KINDS:
            raise fail("faults", f"sensors[{i}].kind", f"{kind!r} is not one of {', '.join(SENSOR_FAULT_KINDS)}")
        at = float(item.get("at_s", 0.0))
        if at >= duration:
            raise fail("faults", f"sensors[{i}].at_s", f"{at:g} s is after the run's end ({duration:g} s)")
        if name in sensor_faults:
            raise fail("faults", f"sensors[{i}].name", f"{name} already has a fault: one per sensor")
        sensor_faults[name] = (kind, at)
    dead: dict[str, float] = {}
    for i, item in enumerate(faults.get("actuators_dead", [])):
        if not isinstance(item, dict) or item.get("name") not in actuators:
            raise fail("faults", f"actuators_dead[{i}]", f"needs name = one of {', '.join(actuators)}")
        at = float(item.get("at_s", 0.0))
        if at >= duration:
            raise fail("faults", f"actuators_dead[{i}].at_s", f"{at:g} s is after the run's end ({duration:g} s)")
        if item["name"] in dead:
            raise fail("faults", f"actuators_dead[{i}].name", f"{item['name']} is already dead: one entry per actuator")
        dead[item["name"]] = at
    scenario = Scenario(
        model=model,
        fs_hz=fs,
        duration_s=duration,
        control_on_s=control_on,
        sensors=tuple(sensors),
        actuators=tuple(actuators),
        excitation=excitation,
        controller=controller,
        path_phase_error_deg=float(faults.get("path_phase_error_deg", 0.0)),
        path_gain_error=float(faults.get("path_gain_error", 1.0)),
        sensor_faults=sensor_faults,
        actuator_dead_s=dead,
        board_speed=board_speed,
        bench_signals=bench,
        restart_s=restarts,
        drift=_drift(raw.get("drift"), duration, fail),
        bus_pipeline=pipelined,
    )
    if controller is not None:
        _check_controller(scenario, fail)
    if "drive" in raw:
        if controller is not None:
            raise fail("drive", None, "a noise drive replaces the controller: remove [controller]")
        band = raw["drive"].get("band_hz", [200.0, 0.45 * fs])
        if len(band) != 2 or not 0 < band[0] < band[1] < 0.5 * fs:
            raise fail("drive", "band_hz", f"needs [lo, hi] with 0 < lo < hi < {0.5 * fs:.0f} Hz")
        if not 0 < float(raw["drive"].get("noise_v_rms", 8.0)) <= 40.0:
            raise fail("drive", "noise_v_rms", "must be above 0 and at most 40 V (the amplifier swings +-60 V)")
    return LoadedScenario(path, scenario, model, raw)


def _drift(body: dict[str, Any] | None, duration: float, fail: Any) -> Drift | None:
    if body is None:
        return None
    drift = Drift(
        start_s=float(body.get("start_s", 0.0)),
        duration_s=float(body.get("duration_s", duration)),
        frequency_percent=float(body.get("frequency_percent", 0.0)),
        damping_percent=float(body.get("damping_percent", 0.0)),
        actuator_gain=float(body.get("actuator_gain", 1.0)),
    )
    if drift.start_s >= duration:
        raise fail("drift", "start_s", f"{drift.start_s:g} s is after the run's end ({duration:g} s)")
    if not drift.moves_modes and drift.actuator_gain == 1.0:
        raise fail("drift", None, "nothing drifts: give frequency_percent, damping_percent or actuator_gain")
    return drift


def _bus_timing() -> Any:
    t = ffi.new("avc_bus_timing_t *")
    lib.avc_board_bus_timing(0, t)
    return t


def highest_board_rate_hz(pipelined: bool) -> int:
    """The fastest rate the board accepts with 8 channels: within its bus limit and made
    exactly by its sample timer (the firmware's own figures)."""
    t = _bus_timing()
    return int(t.highest_exact_pipelined_rate_8ch_hz if pipelined else t.highest_exact_rate_8ch_hz)


def board_rate_problem(fs_hz: float, pipelined: bool, faster: str) -> str | None:
    """Why a board with 8 channels refuses fs_hz, or None. faster: how the caller's user
    asks for pipelined buses (said when they would allow the rate)."""
    t = _bus_timing()
    bus_limit = float(t.highest_pipelined_rate_8ch_hz if pipelined else t.highest_rate_8ch_hz)
    highest = int(t.highest_exact_pipelined_rate_8ch_hz if pipelined else t.highest_exact_rate_8ch_hz)
    given = f"{fs_hz:g}" if float(f"{fs_hz:g}") == fs_hz else repr(fs_hz)  # never show a fraction as whole
    if fs_hz > bus_limit:
        how = "pipelined" if pipelined else "polled"
        hint = "" if pipelined or fs_hz > t.highest_exact_pipelined_rate_8ch_hz else f"; {faster} goes higher"
        return f"{given} Hz: the board runs 8 channels at most at {highest} Hz with {how} buses{hint}"
    if not lib.avc_sample_rate_exact(fs_hz):
        return f"{given} Hz: the board's sample timer makes 24 MHz / n only, n whole (20000, 25000, 40000 .. Hz)"
    return None


def _excitation(
    body: dict[str, Any], model: ModalModel, fs: float, duration: float, fail: Any
) -> tuple[Excitation, int]:
    gear = int(body.get("gear", 3))
    if not 1 <= gear <= len(model.gears.pinion_teeth):
        raise fail("excitation", "gear", f"must be 1..{len(model.gears.pinion_teeth)}")
    tones = None
    if "tones_hz" in body:
        freqs = [float(f) for f in body["tones_hz"]]
        if any(not 0 < f < 0.5 * fs for f in freqs):
            raise fail("excitation", "tones_hz", f"tones must lie in (0, {0.5 * fs:g}) Hz")
        force = body.get("tone_force_n", 3.0)
        forces = [float(force)] * len(freqs) if isinstance(force, int | float) else [float(v) for v in force]
        if len(forces) != len(freqs):
            raise fail("excitation", "tone_force_n", "one force per tone")
        tones = Tones(tuple(freqs), tuple(forces), gear)
    mesh = None
    rpm = RpmProfile.steady(0.0)
    if "rpm" in body and "rpm_profile" in body:
        raise fail("excitation", "rpm_profile", "give rpm (steady) or rpm_profile, not both")
    if "rpm" in body or "rpm_profile" in body:
        profile = body.get("rpm_profile")
        if profile is None:
            rpm = RpmProfile.steady(float(body["rpm"]))
        elif profile == "runup":
            rpm = RpmProfile.study_runup()
        elif isinstance(profile, list) and all(isinstance(p, list) and len(p) == 2 for p in profile):
            times = [float(p[0]) for p in profile]
            if any(b < a for a, b in zip(times, times[1:], strict=False)):
                raise fail("excitation", "rpm_profile", "times must not decrease")
            rpm = RpmProfile(tuple(times), tuple(float(p[1]) for p in profile))
        else:
            raise fail("excitation", "rpm_profile", 'use "runup" or a list of [time_s, rpm] pairs')
        if np.any(np.asarray(rpm.rpm) < 0) or np.any(np.asarray(rpm.rpm) > MAX_RPM):
            raise fail("excitation", "rpm_profile", f"rpm must lie in 0 .. {MAX_RPM} 1/min")
        mesh = GearMesh(
            gear=gear,
            torque_nm=float(body.get("torque_nm", 100.0)),
            harmonics=tuple(int(h) for h in body.get("harmonics", [1, 2, 3])),
            final_drive_harmonics=tuple(int(h) for h in body.get("final_drive_harmonics", [1, 2])),
        )
    level = float(body.get("broadband_n_rms", 0.01))
    if level < 0:
        raise fail("excitation", "broadband_n_rms", "must not be negative")
    changes: list[tuple[float, int]] = []
    for i, (at, g) in enumerate(body.get("gear_changes", [])):
        if g != int(g) or not 0 <= int(g) <= len(model.gears.pinion_teeth):
            raise fail(
                "excitation", f"gear_changes[{i}]", f"gear {g!r}: 0 (neutral) or 1..{len(model.gears.pinion_teeth)}"
            )
        if changes and at < changes[-1][0]:
            raise fail("excitation", f"gear_changes[{i}]", "times must not decrease")
        changes.append((float(at), int(g)))
    if changes and mesh is None:
        raise fail("excitation", "gear_changes", "gear changes need a turning gearbox (rpm or rpm_profile)")
    if "rpm_fluctuation_percent" in body or "rpm_fluctuation_hz" in body:
        if mesh is None:
            raise fail(
                "excitation", "rpm_fluctuation_percent", "a fluctuation needs a turning gearbox (rpm or rpm_profile)"
            )
        rpm = FluctuatingRpm.of(
            rpm, float(body.get("rpm_fluctuation_percent", 0.5)), float(body.get("rpm_fluctuation_hz", 2.0)),
            int(body.get("seed", 1)) + 3, duration,
        )  # fmt: skip
    exc = Excitation(
        mesh=mesh,
        rpm=rpm,
        tones=tones,
        broadband=Broadband(level) if level > 0 else None,
        seed=int(body.get("seed", 1)),
        gear_changes=tuple(changes),
    )
    return exc, model.gears.pinion_teeth[gear - 1]


def _controller(
    body: dict[str, Any] | None,
    sensors: list[str],
    n_actuators: int,
    teeth: int,
    exc: Excitation,
    fs: float,
    gearbox: Any,
    fail: Any,
) -> ControllerConfig | None:
    if body is None:
        return None
    return controller_settings.parse(
        body,
        sensors,
        n_actuators,
        fs,
        gearbox,
        fail,
        rpm=float(exc.rpm.at(np.array([0.0]))[0]),
        gear=int(gear_at(exc, 0.0)[0]),
        teeth=float(teeth),  # the starting gear's pinion, whatever gear follows
    )


def _check_controller(scenario: Scenario, fail: Any) -> None:
    """Let the core judge the whole controller configuration before anything runs, after
    the checks only the whole scenario allows (the speed a controller follows)."""
    cfg = scenario.controller
    assert cfg is not None
    if cfg.orders is not None:
        t = np.linspace(0.0, scenario.duration_s, 2001)
        rpm = scenario.excitation.rpm.at(t)
        if not np.any(rpm > 0):
            raise fail("controller", "orders", "the gearbox is at rest all the run: there is no mesh tone to follow")
        gears = gear_at(scenario.excitation, t)
        freqs_run = np.array([cfg.frequencies_hz(float(r), int(g)) for r, g in zip(rpm, gears, strict=True)])
        turning = freqs_run[(rpm > 0)]
        top = float(turning.max()) if turning.size else 0.0
        low = float(turning[turning > 0].min()) if np.any(turning > 0) else float("inf")
        if low >= 0.45 * scenario.fs_hz:
            raise fail(
                "controller",
                "orders",
                f"every order lies above 0.45 fs ({0.45 * scenario.fs_hz:g} Hz) all the run "
                f"({low:.0f}-{top:.0f} Hz): nothing would be controlled",
            )
    freqs = np.array([100.0, 0.45 * scenario.fs_hz])
    table = np.full((2, len(scenario.sensors), len(scenario.actuators)), 0.1 + 0j)
    ratio = (freqs, np.ones(2, dtype=complex)) if str(cfg.algorithm) == "projected" else None
    try:
        Controller(cfg, (freqs, table), ratio, enabled=False)
    except ConfigError as exc:
        raise fail("controller", CORE_FIELD.get(exc.field, exc.field), str(exc).split(": ", 1)[-1]) from None


def _speed(
    body: dict[str, Any] | None,
    path: Path,
    exc: Excitation,
    controller: ControllerConfig | None,
    duration: float,
    fail: Any,
) -> tuple[SpeedSource | None, SpeedSignals]:
    """The board's speed source and the simulated bench's signals from [speed]."""
    if body is None:
        return None, SpeedSignals()
    source = body.get("source", "host")
    if controller is None and source != "host":
        raise fail("speed", "source", "a speed source needs a [controller] to follow it")
    if controller is not None and controller.orders is None and source != "host":
        raise fail("speed", "source", "the controller has fixed harmonics_hz: it follows no speed")
    dbc = path.parent / body["dbc"] if "dbc" in body else bench_dbc()
    speed_name = body.get("speed_signal", "BenchSpeed.InputShaftSpeed" if "dbc" not in body else None)
    gear_name = body.get("gear_signal", "BenchSpeed.EngagedGear" if "dbc" not in body else None)
    if speed_name is None:
        raise fail("speed", "speed_signal", "with your own dbc, name the speed signal (Message.Signal)")
    try:
        db = load_dbc(dbc)
        speed = dbc_signal(db, speed_name, str(dbc))
        gear = dbc_signal(db, gear_name, str(dbc)) if gear_name else None
    except InputError as exc:
        raise fail("speed", "dbc" if "dbc" in body else "speed_signal", str(exc)) from None
    message = speed.name.split(".")[0]
    if gear is not None and gear.name.split(".")[0] != message:
        raise fail("speed", "gear_signal", f"the simulated bench sends one message: put it in {message}")
    silences = []
    for i, (start, stop) in enumerate(body.get("silences", [])):
        if not 0 <= start < stop <= duration:
            raise fail("speed", f"silences[{i}]", f"[{start}, {stop}]: start before stop, inside the run")
        silences.append((float(start), float(stop)))
    bitrate = int(body.get("can_bitrate", 500000))
    board = SpeedSource(
        source=source,
        timeout_s=float(body.get("timeout_s", 0.25)),
        max_rate_rpm_s=float(body.get("max_rate_rpm_s", 5000.0)),
        tracking_s=float(body.get("tracking_s", 0.02)),
        tach_pulses_per_rev=float(body.get("tach_pulses_per_rev", 1.0)),
        tach_glitch_fraction=float(body.get("tach_glitch_fraction", 0.5)),
        can_bitrate=bitrate,
        can_latency_s=float(body.get("can_latency_s", 0.002)),
        can_speed=speed,
        can_gear=gear,
    )
    signals = SpeedSignals(
        tachometer=Tachometer(
            pulses_per_rev=board.tach_pulses_per_rev,
            jitter_s=float(body.get("tach_jitter_s", 1e-6)),
            missing_teeth=int(body.get("missing_teeth", 0)),
        ),
        can=CanBench(
            dbc=str(dbc),
            message=message,
            speed_signal=speed.name.split(".")[1],
            gear_signal=gear.name.split(".")[1] if gear else None,
            period_s=float(body.get("can_period_s", 0.01)),
            latency_s=board.can_latency_s,
            loss=float(body.get("can_loss", 0.0)),
            bitrate=bitrate,
            other_message=None if "dbc" in body else "BenchTorque",
        ),
        silences=tuple(silences),
    )
    return board, signals
