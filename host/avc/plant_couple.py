"""`avc plant couple ASSEMBLY.toml --out MODEL.json`: substructures joined into one modal
model (docs/TOOLS.md section 2, "Substructures"). The file:

    name = "gearbox"
    gears = "housing.json"          # optional: whose gears (default: the first substructure's)

    [substructures]                 # name = modal-model JSON (relative to this file)
    housing = "housing.json"
    train = "train.json"

    [[connection]]                  # a bearing: a spring and a damper between two points
    a = "train:B1"
    b = "housing:B1"
    stiffness_n_per_m = 2e8
    damping_ns_per_m = 200

    [[connection]]                  # a locked flange: no b is the ground, no stiffness is rigid
    a = "train:FLANGE"

The assembled model keeps every point of every substructure under its own name (a name
that two substructures share becomes SUB.POINT), with its kind and housing.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from avc_sim.model import ModalModel, ModelError, Point, excitation_kind, load_model
from avc_sim.substructure import Connection, assemble

from .inputs import InputError, json_number

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib  # type: ignore[no-redef]

CONNECTION_KEYS = {"a", "b", "stiffness_n_per_m", "damping_ns_per_m"}


def _number(body: dict[str, Any], key: str, where: str, lo: float, hi: float) -> float | None:
    """body[key] within lo .. hi, or None when the key is not given."""
    return json_number(body, key, where, lo, hi) if key in body else None


def couple_file(path: str | Path) -> ModalModel:
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (expected an assembly TOML)") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError) as exc:
        raise InputError(f"{path}: {exc}") from None
    table = data.get("substructures")
    if not isinstance(table, dict) or not table:
        raise InputError(f'{path}: [substructures]: expected name = "model.json" entries')
    subs: dict[str, ModalModel] = {}
    for name, file in table.items():
        if not isinstance(file, str) or ":" in name or "." in name:
            raise InputError(f"{path}: [substructures] {name}: expected a model file name (and a name without : or .)")
        try:
            subs[name] = load_model(path.parent / file)
        except ModelError as exc:
            raise InputError(f"{path}: [substructures] {name}: {exc}") from None
    connections = []
    for k, body in enumerate(data.get("connection", [])):
        where = f"{path}: [[connection]] {k + 1}"
        if not isinstance(body, dict):
            raise InputError(f"{where}: expected a table")
        unknown = sorted(set(body) - CONNECTION_KEYS)
        if unknown:
            raise InputError(f"{where}: unknown key {unknown[0]!r}; use {', '.join(sorted(CONNECTION_KEYS))}")
        if not isinstance(body.get("a"), str) or ("b" in body and not isinstance(body["b"], str)):
            raise InputError(f"{where}: a (and b) must be SUB:POINT names")
        stiffness = _number(body, "stiffness_n_per_m", where, 1.0, 1e13)
        damping = _number(body, "damping_ns_per_m", where, 0.0, 1e7) or 0.0
        if stiffness is None and damping:
            raise InputError(f"{where}: a rigid connection (no stiffness_n_per_m) has no damping")
        connections.append(Connection(body["a"], body.get("b"), stiffness, damping))
    unknown_top = sorted(set(data) - {"name", "gears", "substructures", "connection"})
    if unknown_top:
        raise InputError(f"{path}: unknown key {unknown_top[0]!r}; use name, gears, [substructures], [[connection]]")
    try:
        system = assemble(subs, connections)
    except ModelError as exc:
        raise InputError(f"{path}: {exc}") from None
    counts: dict[str, int] = {}
    for model in subs.values():
        for name in model.point_names:
            counts[name] = counts.get(name, 0) + 1
    points: list[Point] = []
    full: list[str] = []
    for sub, model in subs.items():
        for pt in model.points:
            points.append(Point(pt.name if counts[pt.name] == 1 else f"{sub}.{pt.name}", pt.kind, pt.housing, pt.xyz_m))
            full.append(f"{sub}:{pt.name}")
    gears_from = data.get("gears")
    reference = load_model(path.parent / gears_from) if isinstance(gears_from, str) else next(iter(subs.values()))
    kind = excitation_kind(p.kind for p in points)
    n_bearings = sum(p.kind == kind for p in points)
    if reference.gears.bearing_load.shape[1] != n_bearings:
        raise InputError(
            f"{path}: gears: their loads are for {reference.gears.bearing_load.shape[1]} points, the "
            f'assembly has {n_bearings} {kind} points; name a model whose gears match with gears = "..."'
        )
    renamed = dict(zip([p.name for p in points], full, strict=True))
    system.shapes.update({name: system.shapes[f] for name, f in renamed.items()})
    try:
        model = system.modal_model(str(data.get("name", path.stem)), points, reference.gears)
    except ModelError as exc:
        raise InputError(f"{path}: {exc}") from None
    model.description = f"coupled from {', '.join(subs)} by avc plant couple ({len(connections)} connections)"
    return model
