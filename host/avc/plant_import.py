"""`avc plant import`: a modal model from an FE package or a modal test, into the
toolkit's modal-model JSON (docs/TOOLS.md section 2, "Importing a structure").

Three sources:

- a universal file (.uff/.unv) with nodes (dataset 15: node numbers and coordinates) and
  real normal modes (dataset 55, analysis type 2: frequency, modal mass, viscous damping
  ratio, and three translations per node), read with pyuff;
- a plain modal table (.csv): a header `freq_hz,damping,<point>,<point>,...` and one row
  per mode, the shapes already mass-normalised at the named points;
- a state-space model, x' = A x + B f, y = C x with y the displacements at the outputs,
  its matrices in Matrix Market files (A.mtx, --b B.mtx, --c C.mtx), read with scipy:
  what ANSYS's SPMWRITE computes from a modal analysis, or any other realisation (COMSOL,
  MATLAB). The modes come from A's eigenvalues and each mode's residue C v w^T B.

A points table (.csv, header `name,kind,housing[,node,direction][,input,output][,x,y,z]`)
names the points the toolkit uses: their kind (sensor, reference, candidate, bearing, mesh, interface),
housing half, for a state-space model the column of B and the row of C that are the point
(1-based), and for a universal file the node and the direction (x, y, z, -x, -y, -z) whose
translation is the point's scalar (the surface normal the MFC, the actuator or the
bearing force works along). Shapes become mass-normalised: a mode's values are divided by
the square root of its modal mass when the file gives one; then into SI from the file's
unit system (--units: m-kg-s, mm-t-s, mm-kg-s; nodes from dataset 15 or 2411).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from avc_sim.model import HOUSINGS, POINT_KINDS, Gears, ModalModel, Point, excitation_kind, load_model, modal_receptance

from .inputs import InputError

# Most states a state-space import decomposes (1500 modes): A's dense eigendecomposition
# grows with the cube of its size, about 20 s at this size.
MAX_STATES = 3000
# A mode whose shapes, from its residue, have an imaginary part above this share of the
# real one is not proportionally damped; its real part is kept, and the import says so.
COMPLEX_SHAPE_NOTE = 0.01
# A pole within this share of the largest (or of its own size) of zero, of the real axis
# or of the imaginary axis is there: eig's rounding is near 1e-15 of ||A||.
POLE_TOLERANCE = 1e-9
# Poles this close (relative) are one repeated pole: their residues are not separable.
REPEATED_POLE = 1e-6
# Largest asymmetry or negative part of the shared points' residue block (share of its
# largest entry) that rounding and damping that is not proportional explain (its shapes
# are then complex, their real parts slightly so); more means a point's B column and C
# row disagree.
RECIPROCITY = 0.02
# The imported modes must reproduce the state-space model's own transfer C (jw I - A)^-1 B,
# solved directly, at CHECK_FREQUENCIES frequencies across the modes' band, to this share
# of its peak: anything else (inputs that are not forces on a structure, outputs that are
# not displacements, an ill-conditioned realisation, repeated modes too few points see,
# overdamped poles that matter) is refused rather than imported wrong.
RECONSTRUCTION = 0.05
CHECK_FREQUENCIES = 40

DIRECTIONS = {"x": (0, 1.0), "y": (1, 1.0), "z": (2, 1.0), "-x": (0, -1.0), "-y": (1, -1.0), "-z": (2, -1.0)}
# The file's unit system: (metres per length unit, kilograms per mass unit). FE models are
# often built in mm, t, s (ANSYS, Nastran) or mm, kg, s. A mass-normalised shape
# (phi^T M phi = 1) is in 1 / sqrt(mass unit) whatever the length unit (a mode shape is a
# ratio of displacements), so it becomes SI by 1 / sqrt(kg per mass unit); the
# coordinates by the length unit.
UNIT_SYSTEMS = {"m-kg-s": (1.0, 1.0), "mm-t-s": (1e-3, 1e3), "mm-kg-s": (1e-3, 1.0)}


@dataclass(frozen=True)
class PointSpec:
    name: str
    kind: str
    housing: str
    node: int | None
    direction: str | None
    xyz_m: tuple[float, float, float] | None
    input: int | None = None  # 0-based column of B (state-space source)
    output: int | None = None  # 0-based row of C


@dataclass(frozen=True)
class Modes:
    freqs_hz: np.ndarray  # (R,)
    damping: np.ndarray  # (R,), nan where the file gives none
    shapes: np.ndarray  # (R, P) mass-normalised, in the points table's order
    xyz_m: list[tuple[float, float, float]]
    notes: list[str]


def read_points(path: str | Path) -> list[PointSpec]:
    rows = _csv_rows(path, "a points table (name,kind,housing[,node,direction][,input,output][,x,y,z])")
    specs = []
    for line, row in rows:
        at = f"{path}: line {line}"
        name = row.get("name", "").strip()
        if not name:
            raise InputError(f"{at}: 'name' is empty")
        kind = row.get("kind", "").strip()
        if kind not in POINT_KINDS:
            raise InputError(f"{at}: kind {kind!r} is not one of {', '.join(POINT_KINDS)}")
        housing = row.get("housing", "").strip() or "transverse"
        if housing not in HOUSINGS:
            raise InputError(f"{at}: housing {housing!r} is not one of {', '.join(HOUSINGS)}")
        node = None
        if (row.get("node") or "").strip():
            try:
                node = int(row["node"])
            except ValueError:
                raise InputError(f"{at}: node {row['node']!r} is not a node number") from None
        direction = (row.get("direction") or "").strip().lower() or None
        if direction is not None and direction not in DIRECTIONS:
            raise InputError(f"{at}: direction {direction!r} is not one of {', '.join(DIRECTIONS)}")
        xyz = None
        if any((row.get(k) or "").strip() for k in "xyz"):
            try:
                xyz = (float(row["x"]), float(row["y"]), float(row["z"]))
            except (KeyError, TypeError, ValueError):
                raise InputError(f"{at}: x, y, z must be three numbers in metres") from None
            if not all(np.isfinite(xyz)):
                raise InputError(f"{at}: x, y, z must be finite")
        ports = [_index(row, key, at) for key in ("input", "output")]
        specs.append(PointSpec(name, kind, housing, node, direction, xyz, ports[0], ports[1]))
    names = [s.name for s in specs]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise InputError(f"{path}: point names repeat: {', '.join(repeated)}")
    return specs


def _index(row: dict[str, str], key: str, at: str) -> int | None:
    """The 1-based column or row number in row[key] as a 0-based index, or None if empty."""
    text = (row.get(key) or "").strip()
    if not text:
        return None
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise InputError(
            f"{at}: {key} {text!r} must be a whole number from 1 (a {'column of B' if key == 'input' else 'row of C'})"
        )
    return value - 1


def _csv_rows(path: str | Path, what: str) -> list[tuple[int, dict[str, str]]]:
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (expected {what})") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read as text ({exc})") from None
    lines = text.splitlines()
    # The header is the first line that is neither empty nor a # comment; line numbers in
    # messages count from the file's first line.
    start = next((i for i, line in enumerate(lines) if line.strip() and not line.lstrip().startswith("#")), None)
    if start is None:
        raise InputError(f"{path}: empty (expected {what})")
    reader = csv.DictReader(lines[start:])
    assert reader.fieldnames is not None
    reader.fieldnames = [f.strip() for f in reader.fieldnames]
    rows = []
    for row in reader:
        values = [v for v in row.values() if isinstance(v, str)]
        if not any(v.strip() for v in values) or values[0].lstrip().startswith("#"):
            continue
        rows.append((start + reader.line_num, {k: (v if isinstance(v, str) else "") for k, v in row.items() if k}))
    if not rows:
        raise InputError(f"{path}: a header and no rows (expected {what})")
    return rows


def read_modal_table(path: str | Path, points: list[PointSpec]) -> Modes:
    rows = _csv_rows(path, "a modal table (freq_hz,damping,<point>,...)")
    header = list(rows[0][1].keys())
    for key in ("freq_hz", "damping"):
        if key not in header:
            raise InputError(f"{path}: no column {key!r} (header: {', '.join(header)})")
    missing = [p.name for p in points if p.name not in header]
    if missing:
        raise InputError(f"{path}: no column for the points {', '.join(missing)} of the points table")
    freqs, damping, shapes = [], [], []
    for line, row in rows:
        try:
            values = [float(row[k]) for k in ["freq_hz", "damping"] + [p.name for p in points]]
        except (TypeError, ValueError):
            raise InputError(f"{path}: line {line}: every value must be a number") from None
        freqs.append(values[0])
        damping.append(values[1])
        shapes.append(values[2:])
    xyz = [p.xyz_m or (0.0, 0.0, 0.0) for p in points]
    return Modes(np.array(freqs), np.array(damping), np.array(shapes), xyz, [])


def read_universal(path: str | Path, points: list[PointSpec], units: str = "m-kg-s") -> Modes:
    import pyuff

    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # noqa: BLE001 - pyuff raises bare Exceptions for damaged files
        raise InputError(f"{path}: not a readable universal file ({exc})") from None
    sets = [sets] if isinstance(sets, dict) else list(sets)
    nodes: dict[int, tuple[float, float, float]] = {}
    length, mass = UNIT_SYSTEMS[units]
    shape_scale = 1.0 / np.sqrt(mass)
    for d in (d for d in sets if d.get("type") in (15, 2411)):  # nodes, single or double precision
        scale = length
        for n, x, y, z in zip(d["node_nums"], d["x"], d["y"], d["z"], strict=True):
            nodes[int(n)] = (float(x) * scale, float(y) * scale, float(z) * scale)
    modes = [d for d in sets if d.get("type") == 55 and int(d.get("analysis_type", 0)) == 2]
    if not modes:
        kinds = sorted({f"{d.get('type')}" for d in sets})
        raise InputError(
            f"{path}: no real normal modes (dataset 55, analysis type 2); "
            f"it holds datasets {', '.join(kinds) or 'none'}"
        )
    unplaced = [p.name for p in points if p.node is None or p.direction is None]
    if unplaced:
        raise InputError(
            f"points table: {', '.join(unplaced)} need a node and a direction to be read from a universal file"
        )
    notes = []
    freqs, damping, shapes = [], [], []
    for k, d in enumerate(sorted(modes, key=lambda d: float(d.get("freq", 0.0)))):
        where = f"{path}: mode {d.get('mode_n', k + 1)}"
        node_index = {int(n): i for i, n in enumerate(d["node_nums"])}
        row = []
        for p in points:
            assert p.node is not None and p.direction is not None
            if p.node not in node_index:
                raise InputError(f"{where}: no value at node {p.node} (point {p.name})")
            axis, sign = DIRECTIONS[p.direction]
            values = d.get(f"r{axis + 1}")
            if values is None:
                raise InputError(f"{where}: no {p.direction.lstrip('-')} translation (point {p.name})")
            row.append(sign * float(np.real(values[node_index[p.node]])) * shape_scale)
        modal_mass = float(d.get("modal_m") or 0.0)
        if modal_mass < 0 or not np.isfinite(modal_mass):
            raise InputError(f"{where}: modal mass {modal_mass:g} must be positive")
        if modal_mass > 0:
            # In the file's own units: shape / sqrt(modal mass) is already mass-normalised there.
            row = [v / np.sqrt(modal_mass) for v in row]
        elif k == 0:
            notes.append("the file gives no modal masses: its shapes are taken as mass-normalised")
        freqs.append(float(d.get("freq", 0.0)))
        zeta = float(d.get("modal_damp_vis") or 0.0)
        damping.append(zeta if zeta > 0 else np.nan)
        shapes.append(row)
    missing_nodes = [p.name for p in points if p.node not in nodes]
    if missing_nodes and any(p.xyz_m is None for p in points if p.name in missing_nodes):
        notes.append(f"no coordinates (dataset 15) for {', '.join(missing_nodes)}: placed at the origin")
    xyz = [p.xyz_m or nodes.get(p.node or -1, (0.0, 0.0, 0.0)) for p in points]
    return Modes(np.array(freqs), np.array(damping), np.array(shapes), xyz, notes)


def _read_matrix(path: str | Path, what: str, max_rows: int, max_cols: int) -> np.ndarray:
    from scipy.io import mminfo, mmread

    try:
        rows, cols, _, _, field, _ = mminfo(str(path))  # the header only: refuse a huge file before reading it
        if field not in ("real", "integer"):
            raise InputError(f"{path}: a {field} matrix; expected {what} as real numbers")
        if rows > max_rows or cols > max_cols:
            raise InputError(f"{path}: {rows} x {cols}; expected {what} of at most {max_rows} x {max_cols}")
        matrix = mmread(str(path))
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError(f"{path}: no such file (expected {what} in Matrix Market form)") from None
    except (OSError, ValueError, TypeError, IndexError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: not a Matrix Market file ({exc}); expected {what}") from None
    dense = np.asarray(matrix.toarray() if hasattr(matrix, "toarray") else matrix, dtype=float)
    if dense.ndim != 2:
        raise InputError(f"{path}: expected {what} as a matrix")
    if not np.all(np.isfinite(dense)):
        raise InputError(f"{path}: {what} holds values that are not finite")
    return dense


def read_state_space(
    a_path: str | Path,
    b_path: str | Path,
    c_path: str | Path,
    points: list[PointSpec],
    points_path: str | Path,
    units: str = "m-kg-s",
) -> Modes:
    """Modes of x' = A x + B f, y = C x (y displacements). Each underdamped pole pair
    lambda = -zeta w_r +- j w_r sqrt(1 - zeta^2) is a mode, and its residue R = C v w^T B
    (v, w^T the right and left eigenvectors) is phi_o phi_i / (2 j w_d). Poles that repeat
    (symmetric parts) have residues only their sum fixes, so the shapes come from the
    summed 2 j w_d R of each group of equal poles: its block between the points that are
    both an input and an output is Phi_s Phi_s^T, factored by its largest eigenvalues
    (one per pole of the group), and every other point's shape follows by least squares.
    Within a group the shapes are fixed up to a rotation, which changes no receptance."""
    a = _read_matrix(a_path, "the state matrix A (states x states)", MAX_STATES, MAX_STATES)
    n = a.shape[0]
    if a.shape != (n, n) or n < 2 or n % 2:
        raise InputError(f"{a_path}: A is {a.shape[0]} x {a.shape[1]}; expected a square matrix of an even size")
    b = _read_matrix(b_path, "the input matrix B (states x inputs)", n, MAX_STATES)
    c = _read_matrix(c_path, "the output matrix C (outputs x states)", 3 * MAX_STATES, n)
    if b.shape[0] != n:
        raise InputError(f"{b_path}: B has {b.shape[0]} rows; A has {n} states")
    if c.shape[1] != n:
        raise InputError(f"{c_path}: C has {c.shape[1]} columns; A has {n} states")
    unplaced = [p.name for p in points if p.input is None and p.output is None]
    if unplaced:
        raise InputError(f"{points_path}: {', '.join(unplaced)} need an input (column of B) or an output (row of C)")
    for p in points:
        if p.input is not None and p.input >= b.shape[1]:
            raise InputError(f"{points_path}: {p.name}: input {p.input + 1}, but B has {b.shape[1]} columns")
        if p.output is not None and p.output >= c.shape[0]:
            raise InputError(f"{points_path}: {p.name}: output {p.output + 1}, but C has {c.shape[0]} rows")
    both = [p for p in points if p.input is not None and p.output is not None]
    if not both:
        raise InputError(
            f"{points_path}: no point is both an input and an output; a mode's shapes need one "
            "(SPMWRITE's outputs default to its inputs)"
        )
    from scipy import linalg

    poles, right = linalg.eig(a)
    size = np.abs(poles)
    tiny = POLE_TOLERANCE * max(float(size.max()), 1.0)
    if np.any(size <= tiny):
        raise InputError(
            f"{a_path}: A has {int(np.sum(size <= tiny))} poles at 0 Hz (rigid-body modes); hold the structure "
            "(couple it to its mounts first)"
        )
    if np.any(poles.real > POLE_TOLERANCE * size):
        raise InputError(f"{a_path}: A has {int(np.sum(poles.real > POLE_TOLERANCE * size))} unstable poles")
    try:
        left_b = linalg.solve(right, b)  # w^T B of each pole: the rows of V^-1 B
    except linalg.LinAlgError:
        raise InputError(f"{a_path}: A's eigenvectors are singular (repeated poles without their own shapes)") from None
    notes = []
    overdamped = int(np.sum(np.abs(poles.imag) <= POLE_TOLERANCE * size))
    if overdamped:
        notes.append(f"{overdamped} real poles (overdamped motion, not a mode) left out")
    upper = poles.imag > POLE_TOLERANCE * size
    poles, right, left_b = poles[upper], right[:, upper], left_b[upper]
    order = np.argsort(np.abs(poles))
    poles, right, left_b = poles[order], right[:, order], left_b[order]
    wr = np.abs(poles)
    # Undamped poles (an FE model without damping) take --damping in build_model, as a
    # universal file's modes without a damping ratio do.
    zeta = np.where(-poles.real <= POLE_TOLERANCE * wr, np.nan, -poles.real / wr)
    mass = UNIT_SYSTEMS[units][1]  # a receptance in length / (mass x length / s^2): SI by 1 / (kg per unit)
    shared_in = [p.input for p in both if p.input is not None]
    shared_out = [p.output for p in both if p.output is not None]
    shapes = np.zeros((poles.size, len(points)))
    worst_imag = 0.0
    unseen = 0
    groups = np.split(np.arange(poles.size), np.flatnonzero(np.abs(np.diff(poles)) > REPEATED_POLE * wr[1:]) + 1)
    for group in groups:
        product = np.zeros((c.shape[0], b.shape[1]), dtype=complex)
        for r in group:
            product += 2j * poles[r].imag * np.outer(c @ right[:, r], left_b[r]) / mass
        scale = float(np.abs(product).max())
        if not scale > 0:
            unseen += group.size
            continue
        worst_imag = max(worst_imag, float(np.abs(product.imag).max() / max(np.abs(product.real).max(), 1e-300)))
        real = product.real
        block = real[np.ix_(shared_out, shared_in)]
        asymmetric = np.abs(block - block.T)
        if asymmetric.max() > RECIPROCITY * scale:
            i, j = np.unravel_index(int(np.argmax(asymmetric)), block.shape)
            raise InputError(
                f"{points_path}: {both[i].name} and {both[j].name}: mode {group[0] + 1} responds differently from "
                "one to the other than back (not reciprocal): a point's column of B and row of C disagree in "
                "direction, or the realisation is too ill-conditioned for its eigenvectors"
            )
        values, vectors = linalg.eigh(0.5 * (block + block.T))
        if values[0] < -RECIPROCITY * scale:
            worst = both[int(np.argmax(np.abs(vectors[:, 0])))]
            raise InputError(
                f"{points_path}: {worst.name}: mode {group[0] + 1}'s residue from its input to its output is "
                "negative; the column of B and the row of C of a point must be the same direction"
            )
        if group.size > len(both):
            raise InputError(
                f"{points_path}: mode {group[0] + 1} repeats {group.size} times (equal poles), but only {len(both)} "
                "points are both an input and an output; its shapes need as many such points as it repeats"
            )
        top = np.clip(values[-group.size :], 0.0, None)
        seen = top > 1e-9 * scale
        unseen += int(np.sum(~seen))
        if not np.any(seen):
            continue
        phi_shared = vectors[:, -group.size :] * np.sqrt(top)  # (shared points, group)
        rhs = np.array(
            [real[p.output, shared_in] if p.output is not None else real[shared_out, p.input] for p in points]
        )
        shapes[group] = np.linalg.lstsq(phi_shared, rhs.T, rcond=None)[0]
    if worst_imag > COMPLEX_SHAPE_NOTE:
        notes.append(f"shapes complex by up to {100 * worst_imag:.0f} % (damping not proportional): real parts kept")
    if unseen:
        notes.append(f"{unseen} modes not seen at any point that is both an input and an output: left at zero")
    if len(groups) < poles.size:
        notes.append(f"{poles.size - len(groups)} repeated poles: their shapes share their group's residue")
    error = reconstruction_error(a, b, c, points, wr, np.where(np.isnan(zeta), 0.0, zeta), shapes, mass)
    if error > RECONSTRUCTION:
        raise InputError(
            f"{a_path}: the modes found reproduce the model's own transfer C (jw I - A)^-1 B only to "
            f"{100 * error:.0f} % of its peak; expected a structure's forces in and displacements out "
            "(a well-conditioned realisation, every repeated mode seen by enough points)"
        )
    notes.append(f"the modes reproduce C (jw I - A)^-1 B to {100 * error:.2g} % of its peak")
    xyz = [p.xyz_m or (0.0, 0.0, 0.0) for p in points]
    return Modes(wr / (2 * np.pi), zeta, shapes, xyz, notes)


def reconstruction_error(
    a: np.ndarray,
    b: np.ndarray,
    c: np.ndarray,
    points: list[PointSpec],
    wr: np.ndarray,
    zeta: np.ndarray,
    shapes: np.ndarray,
    mass: float,
) -> float:
    """The largest difference between the modal sum of the imported modes and the state-space
    model's transfer, solved directly at frequencies across the modes' band (outputs x inputs
    of the points table), as a share of that transfer's largest value. An undamped mode is
    checked with zeta 0 on both sides, off its exact frequency."""
    outputs = [(j, p.output) for j, p in enumerate(points) if p.output is not None]
    inputs = [(j, p.input) for j, p in enumerate(points) if p.input is not None]
    lo, hi = float(wr.min()), float(wr.max())
    freqs = np.geomspace(0.5 * lo, 1.5 * hi, CHECK_FREQUENCIES) * (1.0 + 1e-3 / CHECK_FREQUENCIES)
    identity = np.eye(a.shape[0])
    worst, peak = 0.0, 0.0
    rows, cols = [o for _, o in outputs], [i for _, i in inputs]
    phi_out, phi_in = shapes[:, [j for j, _ in outputs]], shapes[:, [j for j, _ in inputs]]
    for w in freqs:
        direct = c[rows] @ np.linalg.solve(1j * w * identity - a, b[:, cols]) / mass
        modal = modal_receptance(w / (2 * np.pi), wr / (2 * np.pi), zeta, phi_out, phi_in)[0]
        worst = max(worst, float(np.abs(direct - modal).max()))
        peak = max(peak, float(np.abs(direct).max()))
    return worst / peak if peak > 0 else 0.0


def build_model(
    source: str | Path,
    modes: Modes,
    points: list[PointSpec],
    gears_from: str | Path | None,
    default_damping: float,
    name: str,
) -> ModalModel:
    notes = list(modes.notes)
    if not modes.freqs_hz.size:
        raise InputError(f"{source}: no modes")
    bad = ~(np.isfinite(modes.freqs_hz) & (modes.freqs_hz > 0))
    if np.any(bad):
        raise InputError(
            f"{source}: mode {int(np.argmax(bad)) + 1}: frequency {modes.freqs_hz[bad][0]:g} Hz is not positive"
        )
    damping = modes.damping.copy()
    if np.any(np.isnan(damping)):
        notes.append(f"{int(np.isnan(damping).sum())} modes without a damping ratio got --damping {default_damping:g}")
        damping[np.isnan(damping)] = default_damping
    if np.any(~(damping > 0) | ~(damping < 1)):
        k = int(np.argmax(~(damping > 0) | ~(damping < 1)))
        raise InputError(f"{source}: mode {k + 1}: damping ratio {damping[k]:g} is outside (0, 1)")
    if not np.all(np.isfinite(modes.shapes)):
        raise InputError(f"{source}: mode shapes must be finite numbers")
    if not np.any(modes.shapes):
        raise InputError(f"{source}: every mode shape is zero at the points of the points table")
    kind = excitation_kind(p.kind for p in points)
    n_bearings = sum(p.kind == kind for p in points)  # where the mesh force acts
    if kind == "mesh" and gears_from is None:
        raise InputError(
            f"{source}: the points table names mesh points; give --gears with a model whose gears load them "
            "(+1 on each pinion, -1 on its wheel: the demonstration gearbox, demo, has the form)"
        )
    # Without --gears, bearing points take the housing alone's gears (its bearing loads).
    reference = load_model(gears_from if gears_from is not None else "housing-demo")
    if n_bearings == 0 and gears_from is None:
        # A housing without its bearings named: no primary path, the rest of the tools work.
        notes.append("no bearing points: the model has no primary path (placement and control tools still work)")
        g = reference.gears
        reference = replace(reference, gears=replace(g, bearing_load=np.zeros((g.bearing_load.shape[0], 0))))
    if reference.gears.bearing_load.shape[1] != n_bearings:
        raise InputError(
            f"--gears {gears_from or '(the demonstration housing)'}: its bearing loads are for "
            f"{reference.gears.bearing_load.shape[1]} points, the points table has {n_bearings} "
            f"{kind} points; give a model whose gears match (the teeth and each gear's "
            "load at those points, in the points table's order)"
        )
    gears: Gears = reference.gears
    if gears_from is None:
        notes.append("gears (teeth and bearing loads) from the demonstration housing; give --gears for your own")
    order = np.argsort(modes.freqs_hz)
    model = ModalModel(
        name=name,
        points=[Point(p.name, p.kind, p.housing, xyz) for p, xyz in zip(points, modes.xyz_m, strict=True)],
        freqs_hz=modes.freqs_hz[order],
        damping=damping[order],
        shapes=modes.shapes[order],
        gears=gears,
        description=f"imported from {Path(source).name} by avc plant import" + "".join(f"; {n}" for n in notes),
    )
    return model


def import_model(
    source: str | Path,
    points_path: str | Path,
    gears_from: str | Path | None = None,
    default_damping: float = 0.01,
    units: str = "m-kg-s",
    name: str | None = None,
    input_matrix: str | Path | None = None,
    output_matrix: str | Path | None = None,
) -> ModalModel:
    points = read_points(points_path)
    suffix = Path(source).suffix.lower()
    if (suffix == ".mtx") != (input_matrix is not None and output_matrix is not None):
        raise InputError(
            f"{source}: a state-space model is A.mtx with --b B.mtx and --c C.mtx; --b and --c go with an A.mtx only"
        )
    if suffix == ".mtx":
        assert input_matrix is not None and output_matrix is not None
        modes = read_state_space(source, input_matrix, output_matrix, points, points_path, units)
    elif suffix in (".uff", ".unv"):
        modes = read_universal(source, points, units)
    elif suffix == ".csv":
        modes = read_modal_table(source, points)
        if units != "m-kg-s":
            length, mass = UNIT_SYSTEMS[units]
            xyz = [(x * length, y * length, z * length) for x, y, z in modes.xyz_m]
            modes = Modes(modes.freqs_hz, modes.damping, modes.shapes / np.sqrt(mass), xyz, modes.notes)
    else:
        raise InputError(
            f"{source}: expected a universal file (.uff, .unv), a modal table (.csv) or a state matrix (.mtx)"
        )
    return build_model(source, modes, points, gears_from, default_damping, name or Path(source).stem)
