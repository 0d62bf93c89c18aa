"""Modal model of a gearbox housing (the UUT block), and its file format.

File format "avc-modal-model" version 1 (JSON, SI units):

    {"format": "avc-modal-model", "version": 1, "name": str, "description": str,
     "points": [{"name": "MPF1", "kind": "sensor"|"reference"|"candidate"|"bearing"|"mesh"|"interface",
                 "housing": "clutch"|"transverse", "xyz_m": [x, y, z]}, ...],
     "modes": {"freqs_hz": [R], "damping": [R], "shapes": [[P] x R]},
     "gears": {"pinion_teeth": [7], "wheel_teeth": [7], "final_pinion_teeth": int,
               "final_wheel_teeth": int, "bearing_load": [[excitation points] x gears]},
     "generator": {...}}

``shapes[r][p]`` is mode r at point p, mass-normalised (1/sqrt(kg)), so the receptance
between points j and k is sum_r phi_rj phi_rk / (w_r^2 - w^2 + 2 j zeta_r w_r w).
``bearing_load[g][b]`` scales the gear-mesh force of gear g + 1 at excitation point b (in
the order the points appear in ``points``). The excitation points are where the primary
force enters the model:

- a housing alone: its bearing points. The mesh force reaches each bearing with its own
  share and a seeded phase (the gear train's unknown path folded into the pattern);
- a housing coupled to its gear train: the mesh points (kind "mesh"), a pinion's and a
  wheel's point on the line of action. The one mesh force acts on both, +1 on the pinion
  and -1 on the wheel, in phase, and reaches the housing through the bearings and the
  frame by the coupled modes themselves. Bearing points are then only points.

"interface" points join substructures (a frame mount, a flange) and are used by no tool.
Ranges: frequencies above 0 and up to 1 MHz, damping in (0, 1), shapes finite and at most
1000 1/sqrt(kg) in size (modal masses above 1 mg), load shares finite and at most 100.
Any FE mode table can be written in this format (mass-normalised shapes at the named
points).
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "avc-modal-model"
VERSION = 1
POINT_KINDS = ("sensor", "reference", "candidate", "bearing", "mesh", "interface")
HOUSINGS = ("clutch", "transverse")
# Physical ranges of a model file's numbers: structural modes up to 1 MHz (an FE model's
# highest kept mode; the loop runs at 200 kHz at most), mass-normalised shapes of modes
# of at least 1 mg modal mass, and each excitation point's share of the mesh force.
MAX_MODE_HZ = 1e6
MAX_SHAPE = 1e3  # 1/sqrt(kg): 1 / sqrt(1e-6 kg)
MAX_LOAD_SHARE = 100.0
# The demonstration gearbox: the housing and the gear train as two substructures, the mesh
# force inside the train (generate_coupled.py); the housing alone (generate.py) is kept
# for the tools and tests whose subject is one structure with bearing loads.
COUPLED_MODEL = Path(__file__).parent / "data" / "demo_coupled.json"
HOUSING_MODEL = Path(__file__).parent / "data" / "demo_gearbox.json"
DEFAULT_MODEL = COUPLED_MODEL
# Names every --plant option takes besides a file: the shipped models ("coupled-demo" is
# the default's older name).
NAMED_MODELS = {"demo": DEFAULT_MODEL, "coupled-demo": COUPLED_MODEL, "housing-demo": HOUSING_MODEL}


class ModelError(ValueError):
    """A model file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Point:
    name: str
    kind: str
    housing: str
    xyz_m: tuple[float, float, float]


def modal_receptance(
    freqs_hz: np.ndarray | float, modes_hz: np.ndarray, damping: np.ndarray, out: np.ndarray, inp: np.ndarray
) -> np.ndarray:
    """sum_r phi_r(o) phi_r(i) / (w_r^2 - w^2 + 2 j zeta_r w_r w) in m/N, (F, O, I), from
    mass-normalised shapes at the outputs (R, O) and the inputs (R, I)."""
    w = 2 * np.pi * np.atleast_1d(np.asarray(freqs_hz, dtype=float))[:, None]
    wr = 2 * np.pi * np.asarray(modes_hz)[None, :]
    denom = wr**2 - w**2 + 2j * np.asarray(damping)[None, :] * wr * w  # (F, R)
    return np.einsum("ro,fr,ri->foi", out, 1.0 / denom, inp)


def excitation_kind(kinds: Iterable[str]) -> str:
    """The kind of point the gear-mesh forces enter at, given the points' kinds: a coupled
    gear train's mesh points when there are any, else the housing's bearings."""
    return "mesh" if "mesh" in set(kinds) else "bearing"


@dataclass(frozen=True)
class Gears:
    pinion_teeth: tuple[int, ...]
    wheel_teeth: tuple[int, ...]
    final_pinion_teeth: int
    final_wheel_teeth: int
    bearing_load: np.ndarray  # (n_gears, n_bearings)

    def mesh_frequency_hz(self, gear: int, rpm: float | np.ndarray) -> float | np.ndarray:
        """GMF of the engaged pair: input rpm / 60 x pinion teeth."""
        return np.asarray(rpm) / 60.0 * self.pinion_teeth[gear - 1]

    def final_mesh_frequency_hz(self, gear: int, rpm: float | np.ndarray) -> float | np.ndarray:
        output_rpm = np.asarray(rpm) * self.pinion_teeth[gear - 1] / self.wheel_teeth[gear - 1]
        return output_rpm / 60.0 * self.final_pinion_teeth


@dataclass
class ModalModel:
    name: str
    points: list[Point]
    freqs_hz: np.ndarray  # (R,)
    damping: np.ndarray  # (R,)
    shapes: np.ndarray  # (R, P)
    gears: Gears
    description: str = ""
    generator: dict[str, Any] = field(default_factory=dict)
    source: str = ""  # the file it was read from

    @property
    def point_names(self) -> list[str]:
        return [p.name for p in self.points]

    def names(self, kind: str) -> list[str]:
        return [p.name for p in self.points if p.kind == kind]

    @property
    def sensors(self) -> list[str]:
        return self.names("sensor")

    @property
    def candidates(self) -> list[str]:
        return self.names("candidate")

    @property
    def bearings(self) -> list[str]:
        return self.names("bearing")

    @property
    def excitation_kind(self) -> str:
        """The kind of point the gear-mesh forces enter at (the columns of gears.bearing_load)."""
        return excitation_kind(p.kind for p in self.points)

    @property
    def mesh_excited(self) -> bool:
        """The mesh force acts inside a coupled gear train (mesh points), not at the bearings."""
        return self.excitation_kind == "mesh"

    @property
    def excitation_points(self) -> list[str]:
        return self.names(self.excitation_kind)

    def need(self, kind: str, task: str) -> list[str]:
        """The names of points of a kind, or a ModelError saying the task needs some."""
        names = self.names(kind)
        if not names:
            where = f"{self.source}: " if self.source else ""
            raise ModelError(f"{where}model {self.name!r} has no {kind} points, which {task} needs")
        return names

    def index(self, name: str) -> int:
        try:
            return self.point_names.index(name)
        except ValueError:
            raise ModelError(
                f"no point {name!r} in model {self.name!r}; points: {', '.join(self.point_names)}"
            ) from None

    def indices(self, names: list[str]) -> list[int]:
        return [self.index(n) for n in names]

    def housing(self, name: str) -> str:
        return self.points[self.index(name)].housing

    def receptance(self, freqs_hz: np.ndarray, outputs: list[str], inputs: list[str]) -> np.ndarray:
        """Modal-sum receptance (m/N), shaped (n_freqs, n_outputs, n_inputs), no actuators attached."""
        return modal_receptance(
            freqs_hz,
            self.freqs_hz,
            self.damping,
            self.shapes[:, self.indices(outputs)],
            self.shapes[:, self.indices(inputs)],
        )

    # -- file format ---------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "name": self.name,
            "description": self.description,
            "points": [
                {"name": p.name, "kind": p.kind, "housing": p.housing, "xyz_m": list(p.xyz_m)} for p in self.points
            ],
            "modes": {
                "freqs_hz": [round(float(f), 6) for f in self.freqs_hz],
                "damping": [round(float(z), 8) for z in self.damping],
                "shapes": [[round(float(v), 8) for v in row] for row in self.shapes],
            },
            "gears": {
                "pinion_teeth": list(self.gears.pinion_teeth),
                "wheel_teeth": list(self.gears.wheel_teeth),
                "final_pinion_teeth": self.gears.final_pinion_teeth,
                "final_wheel_teeth": self.gears.final_wheel_teeth,
                "bearing_load": [[round(float(v), 6) for v in row] for row in self.gears.bearing_load],
            },
            "generator": self.generator,
        }

    def save(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.to_json(), indent=1))


def _teeth(value: Any, where: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 1000:
        raise ModelError(f"{where}: tooth counts must be whole numbers in 1 .. 1000, got {value!r}")
    return value


def _require(data: dict[str, Any], key: str, kind: type | tuple[type, ...], where: str) -> Any:
    if key not in data:
        raise ModelError(f"{where}: missing key {key!r}")
    value = data[key]
    if not isinstance(value, kind):
        raise ModelError(f"{where}: {key!r} must be {kind}, got {type(value).__name__}")
    return value


def model_path(name: str | Path | None, folder: Path | None = None) -> Path:
    """The file a --plant value or a scenario's [plant] file names: the default
    demonstration gearbox for None; a file of that name (in folder, if given); else a
    shipped model's name ("demo", "coupled-demo", "housing-demo"); else the file, for the
    reader's error."""
    if name is None:
        return DEFAULT_MODEL
    if not str(name).strip():
        raise ModelError(f"the model name is empty: give a model file or one of {', '.join(NAMED_MODELS)}")
    path = Path(folder) / name if folder is not None else Path(name)
    if not path.is_file() and str(name) in NAMED_MODELS:
        return NAMED_MODELS[str(name)]
    return path


def load_model(path: str | Path | None = None) -> ModalModel:
    """Read and check a model file (model_path's rules: None is the default demonstration
    gearbox, the names in NAMED_MODELS the shipped models unless a file has that name)."""
    path = model_path(path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelError(f"{path}: no such model file (the shipped ones: {', '.join(NAMED_MODELS)})") from None
    except IsADirectoryError:
        raise ModelError(f"{path}: is a folder, not a model file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"{path}: cannot be read as text ({exc})") from None
    except json.JSONDecodeError as exc:
        raise ModelError(f"{path}: not JSON ({exc})") from None
    except RecursionError:
        raise ModelError(f"{path}: nested too deeply to be a model file") from None
    if not isinstance(data, dict):
        raise ModelError(
            f"{path}: expected a JSON object with format, points, modes and gears, found a {type(data).__name__}"
        )
    try:
        return _parse(data, path)
    except ModelError:
        raise
    except (TypeError, ValueError, AttributeError, KeyError, IndexError, OverflowError) as exc:
        # A field of the wrong kind somewhere inside (a string where numbers belong, a
        # ragged list): say so with the file, not with a traceback.
        raise ModelError(f"{path}: malformed model file ({type(exc).__name__}: {exc})") from None


def _parse(data: dict[str, Any], path: Path) -> ModalModel:
    where = str(path)
    if data.get("format") != FORMAT:
        raise ModelError(f"{where}: 'format' must be {FORMAT!r}")
    if data.get("version") != VERSION:
        raise ModelError(f"{where}: unsupported version {data.get('version')!r} (this reader knows {VERSION})")
    points = []
    for i, p in enumerate(_require(data, "points", list, where)):
        at = f"{where}: points[{i}]"
        kind = _require(p, "kind", str, at)
        housing = _require(p, "housing", str, at)
        if kind not in POINT_KINDS:
            raise ModelError(f"{at}: kind {kind!r} is not one of {POINT_KINDS}")
        if housing not in HOUSINGS:
            raise ModelError(f"{at}: housing {housing!r} is not one of {HOUSINGS}")
        xyz = _require(p, "xyz_m", list, at)
        if len(xyz) != 3 or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in xyz):
            raise ModelError(f"{at}: xyz_m needs 3 numbers (metres)")
        points.append(Point(_require(p, "name", str, at), kind, housing, (float(xyz[0]), float(xyz[1]), float(xyz[2]))))
    names = [p.name for p in points]
    if len(set(names)) != len(names):
        raise ModelError(f"{where}: point names repeat")
    modes = _require(data, "modes", dict, where)
    freqs = np.asarray(_require(modes, "freqs_hz", list, f"{where}: modes"), dtype=float)
    damping = np.asarray(_require(modes, "damping", list, f"{where}: modes"), dtype=float)
    shapes = np.asarray(_require(modes, "shapes", list, f"{where}: modes"), dtype=float)
    if freqs.ndim != 1 or damping.shape != freqs.shape:
        raise ModelError(f"{where}: modes.freqs_hz and modes.damping must be lists of equal length")
    if shapes.shape != (freqs.size, len(points)):
        raise ModelError(f"{where}: modes.shapes must be {freqs.size} rows of {len(points)} values")
    if not (np.all(np.isfinite(freqs)) and np.all(freqs > 0) and np.all(freqs <= MAX_MODE_HZ)):
        raise ModelError(f"{where}: modes.freqs_hz must be positive numbers up to {MAX_MODE_HZ:g} Hz")
    if not (np.all(np.isfinite(damping)) and np.all(damping > 0) and np.all(damping < 1)):
        raise ModelError(f"{where}: modes.damping must lie in (0, 1)")
    if not (np.all(np.isfinite(shapes)) and np.abs(shapes).max(initial=0.0) <= MAX_SHAPE):
        raise ModelError(
            f"{where}: modes.shapes must be finite and mass-normalised, at most {MAX_SHAPE:g} 1/sqrt(kg) "
            f"(a modal mass above 1 mg), found {np.abs(shapes).max(initial=0.0):g}"
        )
    if not np.any(shapes):
        raise ModelError(f"{where}: modes.shapes are all zero: no mode reaches any point")
    g = _require(data, "gears", dict, where)
    at = f"{where}: gears"
    pinion = tuple(_teeth(v, f"{at}: pinion_teeth") for v in _require(g, "pinion_teeth", list, at))
    wheel = tuple(_teeth(v, f"{at}: wheel_teeth") for v in _require(g, "wheel_teeth", list, at))
    if not 1 <= len(pinion) <= 10:
        raise ModelError(f"{at}: 1 to 10 gears, found {len(pinion)}")
    load = np.asarray(_require(g, "bearing_load", list, at), dtype=float)
    if load.size and not (np.all(np.isfinite(load)) and np.abs(load).max() <= MAX_LOAD_SHARE):
        raise ModelError(
            f"{at}: bearing_load holds shares of a gear's mesh force: finite, at most {MAX_LOAD_SHARE:g} in size"
        )
    kind = excitation_kind(p.kind for p in points)
    n_load = sum(1 for p in points if p.kind == kind)
    if len(pinion) != len(wheel) or load.shape != (len(pinion), n_load):
        raise ModelError(
            f"{at}: pinion_teeth ({len(pinion)}), wheel_teeth ({len(wheel)}) and bearing_load "
            f"({' x '.join(str(d) for d in load.shape)}) disagree: expected {len(pinion)} x {n_load}, "
            f"gears x {kind} points"
        )
    gears = Gears(
        pinion,
        wheel,
        _teeth(_require(g, "final_pinion_teeth", int, at), f"{at}: final_pinion_teeth"),
        _teeth(_require(g, "final_wheel_teeth", int, at), f"{at}: final_wheel_teeth"),
        load,
    )
    return ModalModel(
        str(data.get("name", path.stem)),
        points,
        freqs,
        damping,
        shapes,
        gears,
        str(data.get("description", "")),
        dict(data.get("generator", {})),
        str(path),
    )
