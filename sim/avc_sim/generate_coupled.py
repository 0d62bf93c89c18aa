"""The coupled demonstration gearbox (``data/demo_coupled.json``): the housing and the gear
train as two substructures, joined the way the study's rig joins them.

Regenerate with ``python -m avc_sim.generate_coupled [OUT.json]``. What it builds:

- the housing: the demonstration gearbox's seeded housing (``avc_sim.generate``, the same
  modes and shapes at the same points) with two more points, the mounts where the test
  rig's frame holds it;
- the gear train: four steel shafts, each on its own pair of bearings (a dual-clutch
  gearbox's split of the gears, the odd gears' pinions on one input shaft, the even ones'
  on another, the wheels of gears 1-4 and 5-7 on two output shafts, but the two input
  shafts side by side, not concentric), each an Euler-Bernoulli beam in bending along the mesh's line of
  action (elements of at most 30 mm, consistent mass), the gears and the output flanges as
  lumped masses, free in space: its modes include each shaft's two rigid-body modes;
- the joints: each shaft on its two bearings, a spring of 5e8 N/m and a damper of
  1000 N s/m between the shaft's node and the housing's bearing point (the bearing path,
  the study's H_bea); each output flange tied rigidly to a housing mount (the locked
  flanges held by a frame that also carries the housing: the fixture path, H_fix);
- the excitation: the mesh force of gear g acts at the pair's two mesh points, +1 on the
  pinion, -1 on the wheel (``gears.bearing_load`` over the mesh points);
- the assembly (``avc_sim.substructure.assemble``) as one modal model at the housing's
  sensors, reference and candidates and the mesh points; modes above 10 kHz (beyond the
  20 kHz loop's Nyquist frequency) are left out.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from .generate import FINAL_PINION_TEETH, FINAL_WHEEL_TEETH, GEAR_X_M, PINION_TEETH, POINTS, WHEEL_TEETH, generate
from .model import COUPLED_MODEL, Gears, ModalModel, Point
from .substructure import Connection, assemble

STEEL_E_PA = 2.1e11
STEEL_DENSITY = 7850.0
MAX_ELEMENT_M = 0.03
BEARING_STIFFNESS_N_PER_M = 5e8
BEARING_DAMPING_NS_PER_M = 1000.0
TRAIN_DAMPING = 0.01  # modal damping of the gear train's elastic modes
HIGHEST_MODE_HZ = 10000.0

# The housing's mounts on the rig frame (transverse case, beside the output flanges).
MOUNTS = [("M1", "interface", "transverse", 0.19, 0.08, -0.15), ("M2", "interface", "transverse", 0.19, -0.08, -0.15)]

# shaft: (bearings (clutch side, transverse side), diameter m, gears (pinion) or wheels, flange)
SHAFTS = (
    (("B1", "B2"), 0.030, "pinion", (1, 3, 5, 7), None),
    (("B3", "B4"), 0.036, "pinion", (2, 4, 6), None),
    (("B5", "B6"), 0.040, "wheel", (1, 2, 3, 4), "FL1"),
    (("B7", "B8"), 0.040, "wheel", (5, 6, 7), "FL2"),
)
FLANGE_X_M = 0.17
FLANGE_KG = 1.2


def gear_mass_kg(teeth: int) -> float:
    return 0.2 + 0.025 * teeth


def beam_matrices(length: float, ei: float, rho_a: float) -> tuple[np.ndarray, np.ndarray]:
    """Euler-Bernoulli element (deflection, slope at both ends): stiffness, consistent mass."""
    ll = length
    k = (ei / ll**3) * np.array(
        [[12, 6 * ll, -12, 6 * ll], [6 * ll, 4 * ll**2, -6 * ll, 2 * ll**2], [-12, -6 * ll, 12, -6 * ll],
         [6 * ll, 2 * ll**2, -6 * ll, 4 * ll**2]]
    )  # fmt: skip
    m = (rho_a * ll / 420.0) * np.array(
        [[156, 22 * ll, 54, -13 * ll], [22 * ll, 4 * ll**2, 13 * ll, -3 * ll**2], [54, 13 * ll, 156, -22 * ll],
         [-13 * ll, -3 * ll**2, -22 * ll, 4 * ll**2]]
    )  # fmt: skip
    return k, m


def gear_train() -> ModalModel:
    """The four free shafts as one modal model (rigid-body modes at 0 Hz included), with
    points at the bearings (B1..B8), the mesh points (PIN1.., WHL1..) and the flanges."""
    housing_xyz = {name: (x, y, z) for name, _, _, x, y, z in POINTS}
    blocks_k, blocks_m, named = [], [], []  # named: (point name, kind, global dof, xyz)
    offset = 0
    for bearings, diameter, side, gears, flange in SHAFTS:
        ends = [housing_xyz[b] for b in bearings]
        y, z = (ends[0][1] + ends[1][1]) / 2, (ends[0][2] + ends[1][2]) / 2
        stations = {ends[0][0]: [(bearings[0], "bearing", 0.0)], ends[1][0]: [(bearings[1], "bearing", 0.0)]}
        for g in gears:
            teeth = PINION_TEETH[g - 1] if side == "pinion" else WHEEL_TEETH[g - 1]
            tag = "PIN" if side == "pinion" else "WHL"
            stations.setdefault(float(GEAR_X_M[g - 1]), []).append((f"{tag}{g}", "mesh", gear_mass_kg(teeth)))
        if flange is not None:
            stations.setdefault(FLANGE_X_M, []).append((flange, "interface", FLANGE_KG))
        xs = sorted(stations)
        nodes = [xs[0]]
        for a, b in zip(xs[:-1], xs[1:], strict=True):
            pieces = int(np.ceil((b - a) / MAX_ELEMENT_M - 1e-9))
            nodes += list(np.linspace(a, b, pieces + 1)[1:])
        n_dof = 2 * len(nodes)
        k, m = np.zeros((n_dof, n_dof)), np.zeros((n_dof, n_dof))
        area = np.pi * diameter**2 / 4
        ei = STEEL_E_PA * np.pi * diameter**4 / 64
        for e in range(len(nodes) - 1):
            ke, me = beam_matrices(nodes[e + 1] - nodes[e], ei, STEEL_DENSITY * area)
            idx = slice(2 * e, 2 * e + 4)
            k[idx, idx] += ke
            m[idx, idx] += me
        for x, items in stations.items():
            node = int(np.argmin(np.abs(np.array(nodes) - x)))
            for name, kind, mass in items:
                m[2 * node, 2 * node] += mass
                named.append((name, kind, offset + 2 * node, (x, y, z)))
        blocks_k.append(k)
        blocks_m.append(m)
        offset += n_dof
    from scipy import linalg

    k_all, m_all = linalg.block_diag(*blocks_k), linalg.block_diag(*blocks_m)
    evals, vecs = linalg.eigh(k_all, m_all)  # mass-normalised
    wr = np.sqrt(np.clip(evals, 0.0, None))
    rigid = wr < 2 * np.pi * 1.0  # the shafts' free rigid-body motion: exactly 0 Hz
    wr[rigid] = 0.0
    keep = wr < 2 * np.pi * 3 * HIGHEST_MODE_HZ  # the substructure's own truncation, well above the assembly's
    points = [Point(n, kind, "clutch" if xyz[0] < 0 else "transverse", xyz) for n, kind, _, xyz in named]
    shapes = vecs[[dof for _, _, dof, _ in named], :].T  # (modes, points)
    return ModalModel(
        name="gear train",
        points=points,
        freqs_hz=wr[keep] / (2 * np.pi),
        damping=np.where(rigid, 0.0, TRAIN_DAMPING)[keep],
        shapes=shapes[keep],
        gears=mesh_gears(points),
    )


def mesh_gears(points: list[Point]) -> Gears:
    """Each gear's mesh force over the mesh points: +1 on its pinion, -1 on its wheel."""
    mesh = [p.name for p in points if p.kind == "mesh"]
    load = np.zeros((len(PINION_TEETH), len(mesh)))
    for g in range(1, len(PINION_TEETH) + 1):
        load[g - 1, mesh.index(f"PIN{g}")] = 1.0
        load[g - 1, mesh.index(f"WHL{g}")] = -1.0
    return Gears(PINION_TEETH, WHEEL_TEETH, FINAL_PINION_TEETH, FINAL_WHEEL_TEETH, load)


def connections() -> list[Connection]:
    bearings = [
        Connection(f"train:{name}", f"housing:{name}", BEARING_STIFFNESS_N_PER_M, BEARING_DAMPING_NS_PER_M)
        for name, kind, *_ in POINTS
        if kind == "bearing"
    ]
    return bearings + [Connection("train:FL1", "housing:M1"), Connection("train:FL2", "housing:M2")]


def substructures() -> dict[str, ModalModel]:
    housing = generate(named=POINTS + MOUNTS)
    return {"housing": housing, "train": gear_train()}


def generate_coupled() -> ModalModel:
    subs = substructures()
    system = assemble(subs, connections())
    housing, train = subs["housing"], subs["train"]
    kept = [p for p in housing.points if p.kind in ("sensor", "reference", "candidate")]
    kept += [p for p in train.points if p.kind == "mesh"]
    model = system.modal_model("coupled demonstration gearbox", kept, train.gears)
    inside = model.freqs_hz <= HIGHEST_MODE_HZ
    model.freqs_hz, model.damping, model.shapes = model.freqs_hz[inside], model.damping[inside], model.shapes[inside]
    model.description = (
        "Seeded synthetic gearbox as two substructures: the demonstration housing and a four-shaft gear train "
        "on bearings (5e8 N/m) with its output flanges tied to the housing's rig mounts (see avc_sim.generate_coupled)"
    )
    model.generator = {"module": "avc_sim.generate_coupled", "highest_mode_hz": HIGHEST_MODE_HZ}
    return model


def main() -> None:
    parser = argparse.ArgumentParser(description="Write the coupled demonstration gearbox model.")
    parser.add_argument("out", nargs="?", default=str(COUPLED_MODEL), help="output JSON (default: the shipped file)")
    args = parser.parse_args()
    generate_coupled().save(Path(args.out))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
