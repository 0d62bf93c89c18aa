"""Python surface of the firmware control core (the same C++ that runs on the board).

``Controller(config, secondary_path=(freqs_hz, H))`` with ``H`` complex, shaped
``(n_freqs, n_sensors, n_actuators)``. Settings left at ``None`` take the core's own
defaults (``avc_default_config``), so the defaults live in one place only.
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..native import constants, ffi, lib

__all__ = [
    "Algorithm",
    "ConfigError",
    "Gearbox",
    "Controller",
    "ControllerConfig",
    "ControllerStatus",
    "Fault",
    "NativeTable",
    "State",
    "default_settings",
    "raise_for_code",
]


class Algorithm(enum.IntEnum):
    SISO = 0
    SIMO = 1
    SWITCHED = 2
    MIXED = 3
    PROJECTED = 4


class Fault(enum.IntFlag):
    NONE = 0
    DIVERGENCE = 1
    NOT_FINITE_INPUT = 2
    NOT_FINITE_STATE = 4
    SENSOR_FAILED = 8
    NO_ERROR_SENSOR = 16
    BUS = 32
    SPEED_LOST = 64


class State(enum.IntEnum):
    IDLE = 0
    ARMING = 1
    RUNNING = 2
    FADING = 3
    FAULTED = 4


_WEIGHT_MODES = {"equal": 0, "path": 1}
_GUARD_MODES = {"objective": 0, "any-sensor": 1}
_STEP_NORMALISATIONS = {"scalar": 0, "matrix": 1}
_PATH_TRACKING = {"off": 0, "online": 1}
_STEP_SIZES = {"fixed": 0, "variable": 1}

# Core field name -> the ControllerConfig field a user sets.
_PYTHON_FIELD = {
    "initial_rpm": "rpm",
    "reference_mode": "orders",
    "mix_group_mask": "mix_groups",
    "mix_group_count": "mix_groups",
    "mix_reference": "mix_references",
    "mix_sign_mode": "mix_signs",
    "switch_count": "switch_order",
    "weight_mode": "weights",
    "guard_mode": "guard",
}


class ConfigError(ValueError):
    """A configuration the core (or this binding) rejected; nothing was applied.

    ``code`` is the core's AVC_ERR_* value, ``field`` the setting at fault and
    ``index`` the element within it (or None).
    """

    def __init__(
        self, code: int, field: str, index: int | None, reason: str, allowed: tuple[float, float] | None = None
    ) -> None:
        self.code = code
        self.field = field
        self.index = index
        self.allowed = allowed
        where = field if index is None else f"{field}[{index}]"
        limits = f"; allowed {allowed[0]:.6g} .. {allowed[1]:.6g}" if allowed is not None else ""
        super().__init__(f"{where}: {reason}{limits} (core error {code})")


@dataclass(frozen=True)
class Gearbox:
    """Tooth counts: gear g (1-based) meshes pinion_teeth[g-1] on the input shaft with
    wheel_teeth[g-1]; the final drive meshes final_pinion_teeth with final_wheel_teeth."""

    pinion_teeth: Sequence[float]
    wheel_teeth: Sequence[float]
    final_pinion_teeth: float
    final_wheel_teeth: float

    @property
    def n_gears(self) -> int:
        return len(self.pinion_teeth)

    def mesh_hz(self, mesh: str, rpm: float, gear: int) -> float:
        """Tooth-contact frequency of a mesh ("gear" or "final") in a gear at an input speed."""
        if not 1 <= gear <= self.n_gears:
            return 0.0
        z = float(self.pinion_teeth[gear - 1])
        if mesh == "final":
            z = float(self.final_pinion_teeth) * z / float(self.wheel_teeth[gear - 1])
        return rpm / 60.0 * z

    def fill(self, g: Any) -> None:
        """Into a C avc_gearbox_t."""
        capacity = len(g.pinion_teeth)
        if len(self.pinion_teeth) != len(self.wheel_teeth):
            raise ConfigError(_code("SIZE"), "gearbox.wheel_teeth", None, "one wheel per pinion")
        if len(self.pinion_teeth) > capacity:
            raise ConfigError(_code("SIZE"), "gearbox.pinion_teeth", None, f"at most {capacity} gears")
        g.n_gears = len(self.pinion_teeth)
        _fill(g.pinion_teeth, self.pinion_teeth, "gearbox.pinion_teeth")
        _fill(g.wheel_teeth, self.wheel_teeth, "gearbox.wheel_teeth")
        for name in ("final_pinion_teeth", "final_wheel_teeth"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
                raise ConfigError(_code("RANGE"), f"gearbox.{name}", None, f"expected a number, got {value!r}")
            setattr(g, name, float(value))


_MESHES = {"teeth": 0, "gear": 1, "final": 2}


@dataclass
class ControllerConfig:
    """Controller settings (docs/CONTROL.md). ``None`` means the core's default.

    Harmonics are either fixed frequencies (``fixed_hz``, for rigs) or rpm-synchronous
    orders: f_n = order_n x teeth x rpm / 60, where the teeth are ``teeth`` (mesh
    "teeth"), the engaged gear's pinion (mesh "gear") or the final drive's effective
    teeth (mesh "final") of ``gearbox``; ``mesh`` is one name for every order or one per
    order (default "gear" with a gearbox and no teeth, else "teeth"). ``gear`` is the
    gear engaged at start (0: not known). Sensor and actuator indices are 0-based.
    """

    n_sensors: int = 1
    n_actuators: int = 1
    algorithm: Algorithm | str = Algorithm.SISO
    fs_hz: float | None = None
    fixed_hz: Sequence[float] | None = (2500.0,)
    orders: Sequence[float] | None = None
    teeth: float | None = None
    mesh: str | Sequence[str] | None = None
    gearbox: Gearbox | None = None
    gear: int | None = None
    rpm: float | None = None
    tau_s: float | None = None
    mu: float | None = None
    leakage: float | None = None
    weights: str | Sequence[float] = "equal"
    siso_sensor: int | None = None
    switch_order: Sequence[int] | None = None
    switch_period_s: float | None = None
    mix_groups: Sequence[Sequence[int]] | None = None
    mix_references: Sequence[int] | None = None
    mix_signs: str | Sequence[Sequence[float]] = "auto"
    projected_measured: int | None = None
    projected_virtual: int | None = None
    projected_average_s: float | None = None
    v_dc: float | None = None
    v_min: float | None = None
    v_max: float | None = None
    amp_gain: float | None = None
    dac_vref: float | None = None
    sensor_rail_low_v: float | None = None
    sensor_rail_high_v: float | None = None
    sensor_lsb_v: float | None = None
    stuck_time_s: float | None = None
    guard: str = "objective"
    # "matrix": every direction of the coefficients converges with tau_s (the update times
    # the inverse of its own dynamics); "scalar": one step size per harmonic.
    step_normalisation: str = "matrix"
    guard_margin_db: float | None = None
    guard_time_s: float | None = None
    fade_time_s: float | None = None
    level_average_s: float | None = None
    guard_retake_fraction: float | None = None
    # "online": the secondary path at each harmonic is estimated while controlling, from
    # the response to a small known dither (docs/CONTROL.md section 8); "off": the table.
    path_tracking: str = "off"
    tracking_dither_v: float | None = None
    tracking_block_s: float | None = None
    tracking_memory_s: float | None = None
    # "variable": each harmonic's step scaled by how consistent its updates are, down to
    # step_size_floor at the optimum (less coefficient noise); "fixed": the tau_s step.
    step_size: str = "fixed"
    step_size_floor: float | None = None
    # Samples per coefficient update: 1 adapts every sample; N > 1 demodulates the errors
    # every sample and applies their sum once per N samples (the same update, a fraction of
    # the arithmetic: for high sample rates). At most 32 and a twentieth of tau_s.
    update_block: int = 1

    def _meshes(self) -> list[str]:
        n = len(self.orders or ())
        if self.mesh is None:
            return ["gear" if self.gearbox is not None and self.teeth is None else "teeth"] * n
        if isinstance(self.mesh, str):
            return [self.mesh] * n
        meshes = [str(m) for m in self.mesh]
        if len(meshes) != n:
            raise ConfigError(_code("SIZE"), "mesh", None, f"{len(meshes)} meshes for {n} orders")
        return meshes

    def frequencies_hz(self, rpm: float, gear: int) -> list[float]:
        """The harmonics' frequencies at an operating point (as the core computes them)."""
        if self.orders is None:
            return [float(f) for f in (self.fixed_hz or [])]
        out = []
        for order, mesh in zip(self.orders, self._meshes(), strict=True):
            if mesh == "teeth":
                out.append(float(order) * float(self.teeth or 12.0) * rpm / 60.0)
            else:
                out.append(float(order) * (self.gearbox.mesh_hz(mesh, rpm, gear) if self.gearbox else 0.0))
        return out

    @classmethod
    def from_c(cls, c: Any) -> ControllerConfig:
        """The settings of a core avc_config_t (the inverse of to_c for what a user sets)."""
        n, ns = int(c.n_harmonics), int(c.n_sensors)
        f32 = lambda v: float(np.float32(v))  # noqa: E731 - the core's single precision, shortest repr
        names = {v: k for k, v in _MESHES.items()}
        box = c.gearbox
        gearbox = (
            Gearbox(
                tuple(f32(box.pinion_teeth[i]) for i in range(box.n_gears)),
                tuple(f32(box.wheel_teeth[i]) for i in range(box.n_gears)),
                f32(box.final_pinion_teeth),
                f32(box.final_wheel_teeth),
            )
            if box.n_gears > 0
            else None
        )
        fixed = c.reference_mode == 1
        weights: str | list[float] = {v: k for k, v in _WEIGHT_MODES.items()}.get(int(c.weight_mode), "given")
        if weights == "given":
            weights = [f32(c.weights[s]) for s in range(ns)]
        groups = [[s for s in range(32) if c.mix_group_mask[g] >> s & 1] for g in range(c.mix_group_count)]
        scalars = {
            name: f32(getattr(c, name))
            for name in (
                "fs_hz", "tau_s", "mu", "leakage", "switch_period_s", "projected_average_s", "v_dc", "v_min",
                "v_max", "amp_gain", "dac_vref", "sensor_rail_low_v", "sensor_rail_high_v", "sensor_lsb_v",
                "stuck_time_s", "guard_margin_db", "guard_time_s", "fade_time_s", "level_average_s",
                "guard_retake_fraction", "tracking_dither_v", "tracking_block_s", "tracking_memory_s",
                "step_size_floor",
            )
        }  # fmt: skip
        return cls(
            n_sensors=ns,
            n_actuators=int(c.n_actuators),
            algorithm=Algorithm(int(c.algorithm)).name.lower(),
            fixed_hz=tuple(f32(c.fixed_hz[i]) for i in range(n)) if fixed else None,
            orders=None if fixed else tuple(f32(c.orders[i]) for i in range(n)),
            teeth=None if fixed else f32(c.teeth),
            mesh=None if fixed else tuple(names[int(c.mesh[i])] for i in range(n)),
            gearbox=gearbox,
            gear=int(c.initial_gear),
            rpm=f32(c.initial_rpm),
            weights=weights,
            siso_sensor=int(c.siso_sensor),
            switch_order=[int(c.switch_order[i]) for i in range(c.switch_count)] or None,
            mix_groups=groups or None,
            mix_references=[int(c.mix_reference[g]) for g in range(len(groups))] or None,
            mix_signs=[[f32(c.mix_signs[g][s]) for s in range(ns)] for g in range(len(groups))]
            if c.mix_sign_mode == 1
            else "auto",
            projected_measured=int(c.projected_measured),
            projected_virtual=int(c.projected_virtual),
            guard={v: k for k, v in _GUARD_MODES.items()}[int(c.guard_mode)],
            step_normalisation={v: k for k, v in _STEP_NORMALISATIONS.items()}[int(c.step_normalisation)],
            path_tracking={v: k for k, v in _PATH_TRACKING.items()}[int(c.path_tracking)],
            step_size={v: k for k, v in _STEP_SIZES.items()}[int(c.step_size)],
            update_block=int(c.update_block),
            **scalars,
        )

    @property
    def n_harmonics(self) -> int:
        harmonics = self.orders if self.orders is not None else self.fixed_hz
        return len(harmonics) if harmonics is not None else 0

    def to_c(self) -> Any:
        """The core's avc_config_t; raises ConfigError for what cannot be expressed."""
        c = ffi.new("avc_config_t *")
        lib.avc_default_config(c)
        c.n_sensors = _as_int(self.n_sensors, "n_sensors")
        c.n_actuators = _as_int(self.n_actuators, "n_actuators")
        c.algorithm = algorithm_code(self.algorithm)
        if self.orders is not None:
            c.reference_mode = 0
            _fill(c.orders, self.orders, "orders")
            c.n_harmonics = len(self.orders)
            meshes = self._meshes()
            for n, name in enumerate(meshes):
                if name not in _MESHES:
                    raise ConfigError(_code("UNKNOWN_MODE"), "mesh", n, f"use 'teeth', 'gear' or 'final', not {name!r}")
                c.mesh[n] = _MESHES[name]
        elif self.fixed_hz is not None:
            c.reference_mode = 1
            _fill(c.fixed_hz, self.fixed_hz, "fixed_hz")
            c.n_harmonics = len(self.fixed_hz)
        else:
            raise ConfigError(_code("SIZE"), "fixed_hz", None, "give fixed_hz or orders")
        scalars = {
            "fs_hz": "fs_hz",
            "teeth": "teeth",
            "rpm": "initial_rpm",
            "gear": "initial_gear",
            "tau_s": "tau_s",
            "mu": "mu",
            "leakage": "leakage",
            "siso_sensor": "siso_sensor",
            "switch_period_s": "switch_period_s",
            "projected_measured": "projected_measured",
            "projected_virtual": "projected_virtual",
            "projected_average_s": "projected_average_s",
            "v_dc": "v_dc",
            "v_min": "v_min",
            "v_max": "v_max",
            "amp_gain": "amp_gain",
            "dac_vref": "dac_vref",
            "sensor_rail_low_v": "sensor_rail_low_v",
            "sensor_rail_high_v": "sensor_rail_high_v",
            "sensor_lsb_v": "sensor_lsb_v",
            "stuck_time_s": "stuck_time_s",
            "guard_margin_db": "guard_margin_db",
            "guard_time_s": "guard_time_s",
            "fade_time_s": "fade_time_s",
            "level_average_s": "level_average_s",
            "guard_retake_fraction": "guard_retake_fraction",
            "tracking_dither_v": "tracking_dither_v",
            "tracking_block_s": "tracking_block_s",
            "tracking_memory_s": "tracking_memory_s",
            "step_size_floor": "step_size_floor",
        }
        c.update_block = _as_int(self.update_block, "update_block")
        for name, c_name in scalars.items():
            value = getattr(self, name)
            if value is None:
                continue
            if not isinstance(value, (int, float, np.integer, np.floating)) or isinstance(value, bool):
                raise ConfigError(_code("RANGE"), name, None, f"expected a number, got {value!r}")
            try:
                setattr(c, c_name, value)
            except OverflowError:
                raise ConfigError(_code("RANGE"), name, None, f"{value!r} does not fit the setting") from None
        if self.mu is not None and self.tau_s is None:
            c.tau_s = 0.0  # a raw mu replaces the default convergence time
        if self.gearbox is not None:
            self.gearbox.fill(c.gearbox)
        if isinstance(self.weights, str):
            if self.weights not in _WEIGHT_MODES:
                raise ConfigError(
                    _code("UNKNOWN_MODE"), "weights", None, f"use 'equal', 'path' or a list, not {self.weights!r}"
                )
            c.weight_mode = _WEIGHT_MODES[self.weights]
        else:
            c.weight_mode = 2
            _fill(c.weights, self.weights, "weights", exact=self.n_sensors)
        if self.switch_order is not None:
            _fill(c.switch_order, self.switch_order, "switch_order", integer=True)
            c.switch_count = len(self.switch_order)
        if self.mix_groups is not None:
            groups = [list(g) for g in self.mix_groups]
            if len(groups) > ffi.sizeof(c.mix_group_mask) // 4:
                raise ConfigError(_code("SIZE"), "mix_groups", None, "too many groups")
            c.mix_group_count = len(groups)
            references = (
                list(self.mix_references) if self.mix_references is not None else [g[0] if g else 0 for g in groups]
            )
            if len(references) != len(groups):
                raise ConfigError(_code("SIZE"), "mix_references", None, "one reference per group")
            for g, members in enumerate(groups):
                mask = 0
                for s in members:
                    s = _as_int(s, "mix_groups", g)
                    if not 0 <= s < 32:
                        raise ConfigError(_code("INDEX"), "mix_groups", g, f"sensor {s} out of range")
                    mask |= 1 << s
                c.mix_group_mask[g] = mask
                c.mix_reference[g] = _as_int(references[g], "mix_references", g)
        if isinstance(self.mix_signs, str):
            if self.mix_signs != "auto":
                raise ConfigError(
                    _code("UNKNOWN_MODE"),
                    "mix_signs",
                    None,
                    f"use 'auto' or per-group sign lists, not {self.mix_signs!r}",
                )
            c.mix_sign_mode = 0
        else:
            c.mix_sign_mode = 1
            for g, signs in enumerate(self.mix_signs):
                _fill(c.mix_signs[g], signs, "mix_signs")
        if self.guard not in _GUARD_MODES:
            raise ConfigError(_code("UNKNOWN_MODE"), "guard", None, f"use one of {sorted(_GUARD_MODES)}")
        c.guard_mode = _GUARD_MODES[self.guard]
        if self.step_normalisation not in _STEP_NORMALISATIONS:
            raise ConfigError(
                _code("UNKNOWN_MODE"), "step_normalisation", None, f"use one of {sorted(_STEP_NORMALISATIONS)}"
            )
        c.step_normalisation = _STEP_NORMALISATIONS[self.step_normalisation]
        if self.path_tracking not in _PATH_TRACKING:
            raise ConfigError(_code("UNKNOWN_MODE"), "path_tracking", None, f"use one of {sorted(_PATH_TRACKING)}")
        c.path_tracking = _PATH_TRACKING[self.path_tracking]
        if self.step_size not in _STEP_SIZES:
            raise ConfigError(_code("UNKNOWN_MODE"), "step_size", None, f"use one of {sorted(_STEP_SIZES)}")
        c.step_size = _STEP_SIZES[self.step_size]
        return c


def _code(name: str) -> int:
    return constants()[f"AVC_ERR_{name}"]


def algorithm_code(value: Algorithm | str) -> int:
    if isinstance(value, str):
        try:
            return int(Algorithm[value.upper().replace("-", "_")])
        except KeyError:
            names = ", ".join(a.name.lower() for a in Algorithm)
            raise ConfigError(
                _code("UNKNOWN_MODE"), "algorithm", None, f"unknown algorithm {value!r}; use {names}"
            ) from None
    return int(Algorithm(value))


def _as_int(value: Any, name: str, index: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(_code("RANGE"), name, index, f"expected an integer, got {value!r}")
    if not -(2**31) <= int(value) < 2**31:
        raise ConfigError(_code("RANGE"), name, index, f"{value!r} does not fit the setting")
    return int(value)


def _fill(target: Any, values: Sequence[Any], name: str, integer: bool = False, exact: int | None = None) -> None:
    values = list(values)
    capacity = len(target)
    if len(values) > capacity or (exact is not None and len(values) != exact):
        wanted = exact if exact is not None else f"at most {capacity}"
        raise ConfigError(_code("SIZE"), name, None, f"{len(values)} values given, expected {wanted}")
    for i, v in enumerate(values):
        if integer:
            target[i] = _as_int(v, name, i)
        elif isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ConfigError(_code("RANGE"), name, i, f"expected a number, got {v!r}")
        else:
            target[i] = float(v)


def default_settings() -> dict[str, Any]:
    """The core's defaults for every avc_config_t field (for help texts and reports)."""
    c = ffi.new("avc_config_t *")
    lib.avc_default_config(c)
    out: dict[str, Any] = {}
    for name, _ in ffi.typeof("avc_config_t").fields:
        value = getattr(c, name)
        out[name] = list(value) if isinstance(value, ffi.CData) else value
    return out


@dataclass
class ControllerStatus:
    state: State
    faults: Fault
    failed_sensors: list[int]
    active_harmonics: list[int]
    saturated_actuators: list[int]
    active_switch_sensor: int | None
    samples: int
    rpm: float
    gear: int
    frequencies_hz: NDArray[np.float64]
    mu: NDArray[np.float64]
    sensor_level: NDArray[np.float64] = field(repr=False)
    objective_level: float
    objective_level_before: float
    output_gain: float
    # Path tracking: the estimate's phase against the table per harmonic (degrees), and
    # the blocks estimated since control started (0 without tracking).
    path_phase_error_deg: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    tracking_blocks: int = 0
    # Variable step: the share of the step in use per harmonic (1 with the fixed step).
    step_scale: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


def _bits(mask: int) -> list[int]:
    return [i for i in range(32) if mask >> i & 1]


class NativeTable:
    """A complex table in the core's layout, kept alive as long as the view is used."""

    def __init__(self, freqs_hz: ArrayLike, values: ArrayLike, shape: tuple[int, int], name: str) -> None:
        f = np.ascontiguousarray(freqs_hz, dtype=np.float32)
        v = np.asarray(values)
        if v.ndim == 1 and shape == (1, 1):
            v = v.reshape(-1, 1, 1)
        if f.ndim != 1:
            raise ConfigError(_code("SIZE"), f"{name}.freqs_hz", None, "must be one-dimensional")
        if v.shape != (f.size, *shape):
            raise ConfigError(
                _code("SIZE"),
                f"{name}.values",
                None,
                f"shape {v.shape} does not match (n_freqs, rows, cols) = {(f.size, *shape)}",
            )
        self.freqs = f
        self.re = np.ascontiguousarray(v.real, dtype=np.float32)
        self.im = np.ascontiguousarray(v.imag, dtype=np.float32)
        self.view = ffi.new("avc_table_t *")
        self.view.n_points = f.size
        self.view.freqs_hz = ffi.from_buffer("float[]", self.freqs)
        self.view.re = ffi.from_buffer("float[]", self.re)
        self.view.im = ffi.from_buffer("float[]", self.im)


# Where a field's range depends on other settings: what sets it.
_RANGE_NOTES = {"update_block": " (at most 32 and tau_s x fs / 20; 1 with tau_s = 0, the raw mu)"}


def raise_for_code(code: int, err: Any) -> None:
    """ConfigError for a core or kernel error code (with its avc_error_t); nothing for AVC_OK."""
    if code == 0:
        return
    field_name = ffi.string(err.field).decode() if err.field != ffi.NULL else "config"
    reason = ffi.string(lib.avc_error_name(code)).decode() + _RANGE_NOTES.get(field_name, "")
    index = None if err.index < 0 else int(err.index)
    allowed = (float(err.lo), float(err.hi)) if err.has_range else None
    raise ConfigError(int(code), _PYTHON_FIELD.get(field_name, field_name), index, reason, allowed)


class Controller:
    """One controller instance of the firmware core in native memory.

    ``step(e)`` takes one sample of sensor volts (bias removed) and returns actuator
    volts around V_DC; ``process(e_block)`` does a block of open-loop data. The
    controller starts enabled: it first measures the level before control for
    ``level_average_s`` (arming), then adapts.
    """

    def __init__(
        self,
        config: ControllerConfig,
        secondary_path: tuple[ArrayLike, ArrayLike],
        transmissibility: tuple[ArrayLike, ArrayLike] | None = None,
        enabled: bool = True,
    ) -> None:
        size = int(lib.avc_controller_size())
        # 8-byte elements give the alignment the core's struct needs.
        self._storage = ffi.new("uint64_t[]", (size + 7) // 8)
        if int(lib.avc_controller_align()) > 8:
            raise RuntimeError("controller alignment above 8 bytes is not supported")
        self._ptr = ffi.cast("avc_controller_t *", self._storage)
        lib.avc_controller_init(self._ptr)
        self._config: ControllerConfig | None = None
        self.configure(config, secondary_path, transmissibility)
        if enabled:
            self.enable()

    def configure(
        self,
        config: ControllerConfig,
        secondary_path: tuple[ArrayLike, ArrayLike],
        transmissibility: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> None:
        """Apply a new configuration; on ConfigError the running one stays untouched."""
        c = config.to_c()
        path = (
            NativeTable(*secondary_path, (config.n_sensors, config.n_actuators), "secondary_path")
            if _shape_ok(config)
            else None
        )
        ratio = NativeTable(*transmissibility, (1, 1), "transmissibility") if transmissibility is not None else None
        err = ffi.new("avc_error_t *")
        code = lib.avc_configure(self._ptr, c, path.view if path else ffi.NULL, ratio.view if ratio else ffi.NULL, err)
        raise_for_code(code, err)
        self._config = config
        self._ns = int(c.n_sensors)
        self._na = int(c.n_actuators)
        self._nh = int(c.n_harmonics)
        self._e = np.zeros(self._ns, dtype=np.float32)
        self._u = np.zeros(self._na, dtype=np.float32)
        self._dac = np.zeros(self._na, dtype=np.uint16)
        self._e_ptr = ffi.from_buffer("float[]", self._e)
        self._u_ptr = ffi.from_buffer("float[]", self._u)
        self._dac_ptr = ffi.from_buffer("uint16_t[]", self._dac)

    def set_secondary_path(self, freqs_hz: ArrayLike, values: ArrayLike) -> None:
        """Replace the secondary path (same sizes); the coefficients are kept."""
        table = NativeTable(freqs_hz, values, (self._ns, self._na), "secondary_path")
        err = ffi.new("avc_error_t *")
        raise_for_code(lib.avc_set_secondary_path(self._ptr, table.view, err), err)

    @property
    def config(self) -> ControllerConfig:
        assert self._config is not None
        return self._config

    @property
    def n_sensors(self) -> int:
        return self._ns

    @property
    def n_actuators(self) -> int:
        return self._na

    @property
    def n_harmonics(self) -> int:
        return self._nh

    def set_rpm(self, rpm: float) -> None:
        lib.avc_set_rpm(self._ptr, float(rpm))

    def set_operating_point(self, rpm: float, gear: int) -> None:
        """Speed and engaged gear (0: not known) for gear-mesh and final-drive harmonics."""
        lib.avc_set_operating_point(self._ptr, float(rpm), int(gear))

    def set_frequencies(self, fixed_hz: Sequence[float]) -> None:
        hz = np.ascontiguousarray(fixed_hz, dtype=np.float32)
        err = ffi.new("avc_error_t *")
        raise_for_code(lib.avc_set_fixed_frequencies(self._ptr, ffi.from_buffer("float[]", hz), hz.size, err), err)

    def enable(self) -> None:
        lib.avc_enable(self._ptr)

    def disable(self) -> None:
        lib.avc_disable(self._ptr)

    def clear_faults(self) -> None:
        lib.avc_clear_faults(self._ptr)

    def step(self, e: ArrayLike) -> NDArray[np.float32]:
        """One sample: sensor volts in, actuator volts (around V_DC) out."""
        self._e[:] = e
        lib.avc_step(self._ptr, self._e_ptr, self._u_ptr, self._dac_ptr)
        return self._u.copy()

    @property
    def last_dac_codes(self) -> NDArray[np.uint16]:
        return self._dac.copy()

    def process(self, e_block: ArrayLike) -> tuple[NDArray[np.float32], NDArray[np.uint16]]:
        """A block of samples shaped (n, n_sensors): returns (u, dac), each (n, n_actuators)."""
        e = np.ascontiguousarray(e_block, dtype=np.float32)
        if e.ndim != 2 or e.shape[1] != self._ns:
            raise ValueError(f"e_block must be shaped (n, {self._ns}), got {e.shape}")
        n = e.shape[0]
        u = np.empty((n, self._na), dtype=np.float32)
        dac = np.empty((n, self._na), dtype=np.uint16)
        lib.avc_process_block(
            self._ptr,
            n,
            ffi.from_buffer("float[]", e),
            ffi.from_buffer("float[]", u),
            ffi.from_buffer("uint16_t[]", dac),
        )
        return u, dac

    @property
    def coefficients(self) -> NDArray[np.float64]:
        """(n_actuators, n_harmonics, 2): Uc, Us per actuator and harmonic (switched sets summed)."""
        out = np.empty(self._na * self._nh * 2, dtype=np.float32)
        lib.avc_get_coefficients(self._ptr, ffi.from_buffer("float[]", out))
        return out.reshape(self._na, self._nh, 2).astype(np.float64)

    @property
    def faults(self) -> Fault:
        return self.status.faults

    @property
    def multiplications_per_sample(self) -> int:
        return int(lib.avc_multiplications_per_sample(self._ptr))

    @property
    def status(self) -> ControllerStatus:
        s = ffi.new("avc_status_t *")
        lib.avc_get_status(self._ptr, s)
        return ControllerStatus(
            state=State(s.state),
            faults=Fault(s.faults),
            failed_sensors=_bits(s.failed_sensors),
            active_harmonics=_bits(s.active_harmonics),
            saturated_actuators=_bits(s.saturated),
            active_switch_sensor=None if s.active_switch_sensor < 0 else int(s.active_switch_sensor),
            samples=int(s.samples),
            rpm=float(s.rpm),
            gear=int(s.gear),
            frequencies_hz=np.array(list(s.frequencies_hz)[: self._nh], dtype=np.float64),
            mu=np.array(list(s.mu)[: self._nh], dtype=np.float64),
            sensor_level=np.array(list(s.sensor_level)[: self._ns], dtype=np.float64),
            objective_level=float(s.objective_level),
            objective_level_before=float(s.objective_level_before),
            output_gain=float(s.output_gain),
            path_phase_error_deg=np.array(list(s.path_phase_error_deg)[: self._nh], dtype=np.float64),
            tracking_blocks=int(s.tracking_blocks),
            step_scale=np.array(list(s.step_scale)[: self._nh], dtype=np.float64),
        )


def _shape_ok(config: ControllerConfig) -> bool:
    # Let the core name a bad count before the table shape is checked against it.
    limits = constants()
    return (
        isinstance(config.n_sensors, int)
        and isinstance(config.n_actuators, int)
        and 1 <= config.n_sensors <= limits["AVC_MAX_SENSORS"]
        and 1 <= config.n_actuators <= limits["AVC_MAX_ACTUATORS"]
    )
