"""The `[controller]` section, one language for bench files and scenario files.

Sensors are named (``siso_sensor = "MPB1"``), harmonics are either fixed
(``harmonics_hz``) or orders of a named mesh of the gearbox description (``orders``,
``mesh = "gear" | "final" | "teeth"``), and every number has its physical range here
before the core judges the whole set. `parse` reads a table into a ControllerConfig for
the sensors of the bench (or the run), `to_table` writes one back with the same keys.
The number of sensors and actuators and the sample rate are not controller keys: they
follow `[board]` (or the scenario's sensors, actuators and plant).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Sequence
from typing import Any

from .binding import ControllerConfig, Gearbox
from .native import constants
from .schema import ListOf, Num, OneOf, Spec, Text, check

# Ranges as the core's validator has them (firmware/core/src/validate.cpp); the core then
# judges the whole set (a time against the sample period, v_dc inside the window, ...).
NAME = Text()
NAMES = ListOf(NAME, 1, 8)
MESH = Text(("gear", "final", "teeth"))
VOLTS = Num(0.0, 1000.0, "V")

SCHEMA: dict[str, Spec] = {
    "algorithm": Text(("siso", "simo", "mimo", "switched", "mixed", "projected")),
    "harmonics_hz": ListOf(Num(1.0, 100000.0, "Hz"), 1, 8),
    "orders": ListOf(Num(0.01, 100.0), 1, 8),
    "mesh": OneOf((MESH, ListOf(MESH, 1, 8))),
    "teeth": Num(1.0, 1000.0, "teeth", whole=True),
    "gear": Num(0, 10, integer=True),
    "rpm": Num(0.0, float(constants()["AVC_MAX_RPM"]), "1/min"),
    "weights": OneOf((Text(("equal", "path")), ListOf(Num(0.0, 1e6), 1, 8))),
    "tau_s": Num(0.0, 3600.0, "s; 0: the raw mu"),
    "mu": Num(0.0, 1e6),
    "leakage": Num(0.0, 1e6),
    "siso_sensor": NAME,
    "switch_order": NAMES,
    "switch_period_s": Num(1e-5, 60.0, "s"),
    "mix_groups": ListOf(NAMES, 1, 4),
    "mix_references": NAMES,
    "mix_signs": OneOf((Text(("auto",)), ListOf(ListOf(Num(-1.0, 1.0), 1, 8), 1, 4))),
    "projected_measured": NAME,
    "projected_virtual": NAME,
    "projected_average_s": Num(1e-6, 60.0, "s"),
    "guard": Text(("objective", "any-sensor")),
    "step_normalisation": Text(("matrix", "scalar")),
    "path_tracking": Text(("off", "online")),
    "step_size": Text(("fixed", "variable")),
    "step_size_floor": Num(0.01, 1.0),
    "update_block": Num(1, 32, "samples; at most tau_s / 20", integer=True),
    "tracking_dither_v": Num(1e-3, 10.0, "V; at most a tenth of v_max - v_dc"),
    "tracking_block_s": Num(0.01, 1.0, "s"),
    "tracking_memory_s": Num(0.02, 3600.0, "s"),
    "guard_margin_db": Num(0.1, 60.0, "dB"),
    "guard_time_s": Num(1e-5, 60.0, "s"),
    "guard_retake_fraction": Num(0.0, 1.0),
    "fade_time_s": Num(1e-5, 60.0, "s"),
    "level_average_s": Num(1e-6, 60.0, "s"),
    "v_dc": VOLTS,
    "v_min": VOLTS,
    "v_max": VOLTS,
    "amp_gain": Num(0.1, 1000.0, "V/V"),
    "dac_vref": Num(0.5, 5.5, "V"),
    "sensor_rail_low_v": Num(-100.0, 0.0, "V, bias removed"),
    "sensor_rail_high_v": Num(0.0, 100.0, "V, bias removed"),
    "sensor_lsb_v": Num(1e-6, 0.1, "V"),
    "stuck_time_s": Num(1e-6, 60.0, "s"),
}
SCALARS = (
    "teeth", "rpm", "tau_s", "mu", "leakage", "switch_period_s", "projected_average_s", "guard_margin_db",
    "guard_time_s", "guard_retake_fraction", "fade_time_s", "level_average_s", "v_dc", "v_min", "v_max",
    "amp_gain", "dac_vref", "sensor_rail_low_v", "sensor_rail_high_v", "sensor_lsb_v", "stuck_time_s",
    "tracking_dither_v", "tracking_block_s", "tracking_memory_s", "step_size_floor",
)  # fmt: skip
# Keys of the C struct that the section spells otherwise.
FILE_KEY = {"fixed_hz": "harmonics_hz", "initial_rpm": "rpm", "initial_gear": "gear"}

Fail = Callable[[str, str | None, str], Exception]


def check_keys(body: dict[str, Any], fail: Fail) -> None:
    """Every key known and in range; raises fail("controller", key, problem)."""
    for key, value in body.items():
        if key not in SCHEMA:
            hint = ""
            if key in ("n_sensors", "n_actuators", "fs_hz"):
                hint = " (it follows [board], or the run's sensors, actuators and plant)"
            elif key == "gearbox":
                hint = " (describe it once, in the [gearbox] section)"
            close = difflib.get_close_matches(key, list(SCHEMA), n=1)
            if close and not hint:
                hint = f" (did you mean {close[0]!r}?)"
            raise fail("controller", key, f"unknown key{hint}; allowed: {', '.join(SCHEMA)}")
        problem = check(value, SCHEMA[key])
        if problem is not None:
            raise fail("controller", key, problem)


def parse(
    body: dict[str, Any],
    sensors: Sequence[str],
    n_actuators: int,
    fs_hz: float,
    gearbox: Gearbox | None,
    fail: Fail,
    *,
    rpm: float | None = None,
    gear: int | None = None,
    teeth: float | None = None,
) -> ControllerConfig:
    """A ControllerConfig from a checked-or-not [controller] table. ``rpm``, ``gear`` and
    ``teeth`` are what the run starts with when the table does not say."""
    check_keys(body, fail)

    def index(key: str, name: Any) -> int:
        if name not in sensors:
            raise fail("controller", key, f"{name!r} is not one of the sensors ({', '.join(sensors)})")
        return list(sensors).index(name)

    harmonics, orders = body.get("harmonics_hz"), body.get("orders")
    for key, values in (("harmonics_hz", harmonics), ("orders", orders)):
        if isinstance(values, list) and len(set(values)) != len(values):
            raise fail("controller", key, f"{values}: a value repeats; each harmonic once")
    if (harmonics is None) == (orders is None):
        which = "not both" if harmonics is not None else "one of them is needed"
        raise fail("controller", "harmonics_hz", f"give harmonics_hz (fixed) or orders (rpm-synchronous): {which}")
    settings: dict[str, Any] = {
        "n_sensors": len(sensors),
        "n_actuators": n_actuators,
        "fs_hz": fs_hz,
        "algorithm": body.get("algorithm", "simo" if len(sensors) > 1 else "siso"),
        "weights": body.get("weights", "equal"),
        "guard": body.get("guard", "objective"),
        "step_normalisation": body.get("step_normalisation", "matrix"),
        "path_tracking": body.get("path_tracking", "off"),
        "step_size": body.get("step_size", "fixed"),
        "update_block": int(body.get("update_block", 1)),
        "mix_signs": body.get("mix_signs", "auto"),
    }
    if settings["algorithm"] == "mimo":
        settings["algorithm"] = "simo"  # one algorithm: several actuators make it MIMO
    if harmonics is not None:
        settings["fixed_hz"] = tuple(float(f) for f in harmonics)
    else:
        mesh = body.get("mesh", "gear" if gearbox is not None else "teeth")
        settings.update(orders=tuple(float(o) for o in orders or ()), fixed_hz=None)
        settings["mesh"] = mesh if isinstance(mesh, str) else tuple(mesh)
        uses_teeth = "teeth" in ([mesh] if isinstance(mesh, str) else mesh)
        if uses_teeth:
            if "teeth" not in body and teeth is None:
                raise fail(
                    "controller",
                    "teeth",
                    'orders need a mesh: describe the [gearbox] (mesh = "gear", the default with one) '
                    "or give the teeth of the mesh (teeth = N)",
                )
            settings["teeth"] = float(body.get("teeth", teeth or 0.0))
        if set([mesh] if isinstance(mesh, str) else mesh) - {"teeth"}:
            if gearbox is None:
                raise fail("controller", "mesh", "a gear or final-drive mesh needs the [gearbox] description")
            settings["gearbox"] = gearbox
            settings["gear"] = int(body.get("gear", gear if gear is not None else 0))
            if not 0 <= settings["gear"] <= gearbox.n_gears:
                raise fail("controller", "gear", f"{settings['gear']}: the gearbox has gears 1..{gearbox.n_gears}")
        settings["rpm"] = float(body.get("rpm", rpm or 0.0))
    for key in SCALARS:
        if key in body and key not in ("teeth", "rpm"):
            settings[key] = float(body[key])
    if "siso_sensor" in body:
        settings["siso_sensor"] = index("siso_sensor", body["siso_sensor"])
    if "switch_order" in body:
        settings["switch_order"] = [index("switch_order", n) for n in body["switch_order"]]
    if "mix_groups" in body:
        settings["mix_groups"] = [[index("mix_groups", n) for n in group] for group in body["mix_groups"]]
    if "mix_references" in body:
        settings["mix_references"] = [index("mix_references", n) for n in body["mix_references"]]
    for key in ("projected_measured", "projected_virtual"):
        if key in body:
            settings[key] = index(key, body[key])
        elif settings.get("algorithm") == "projected":
            # No silent default: which sensor stands for which is the whole configuration.
            raise fail(
                "controller", key, "projected error needs projected_measured and projected_virtual (sensor names)"
            )
    if isinstance(settings["weights"], list) and len(settings["weights"]) != len(sensors):
        raise fail("controller", "weights", f"{len(settings['weights'])} weights for {len(sensors)} sensors")
    return ControllerConfig(**settings)


def to_table(cfg: ControllerConfig, sensors: Sequence[str]) -> dict[str, Any]:
    """The [controller] table that `parse` reads back into the same core settings."""

    def name(i: int | None) -> str:
        return sensors[int(i or 0)] if 0 <= int(i or 0) < len(sensors) else sensors[0]

    out: dict[str, Any] = {"algorithm": str(cfg.algorithm)}
    if cfg.orders is None:
        out["harmonics_hz"] = [float(f) for f in cfg.fixed_hz or ()]
    else:
        out["orders"] = [float(o) for o in cfg.orders]
        meshes = [cfg.mesh] if isinstance(cfg.mesh, str) else list(cfg.mesh or ["teeth"])
        out["mesh"] = meshes[0] if len(set(meshes)) == 1 else meshes
        if "teeth" in meshes:
            out["teeth"] = float(cfg.teeth or 0.0)
        out["gear"] = int(cfg.gear or 0)
        out["rpm"] = float(cfg.rpm or 0.0)
    out["weights"] = cfg.weights if isinstance(cfg.weights, str) else [float(w) for w in cfg.weights]
    out["siso_sensor"] = name(cfg.siso_sensor)
    if cfg.switch_order:
        out["switch_order"] = [name(i) for i in cfg.switch_order]
    if cfg.mix_groups:
        out["mix_groups"] = [[name(i) for i in g] for g in cfg.mix_groups]
        out["mix_references"] = [name(i) for i in cfg.mix_references or ()]
    out["mix_signs"] = cfg.mix_signs if isinstance(cfg.mix_signs, str) else [list(map(float, g)) for g in cfg.mix_signs]
    # The sensors the core uses: its defaults where the settings left them open.
    c = cfg.to_c()
    out["projected_measured"] = name(int(c.projected_measured))
    out["projected_virtual"] = name(int(c.projected_virtual))
    out["guard"] = cfg.guard
    out["step_normalisation"] = cfg.step_normalisation
    out["path_tracking"] = cfg.path_tracking
    out["step_size"] = cfg.step_size
    out["update_block"] = int(cfg.update_block)
    for key in SCALARS:
        if key in ("teeth", "rpm"):
            continue
        value = getattr(cfg, key)
        if value is not None:
            out[key] = float(value)
    return out
