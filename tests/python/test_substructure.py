"""Substructure coupling against the direct assembly of the same spring-mass system: a
3-mass "gear train" and a 4-mass "housing", each reduced to its own modes, joined by a
spring-damper (a bearing), a rigid tie (a locked flange) and tied to the ground rigidly
and through a mount; the coupled receptances by FRF-based substructuring and by the
modal-coordinate assembly must equal those of the physical mass, damping and stiffness
matrices written out directly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import linalg

from avc_sim import load_model
from avc_sim.model import ModalModel, Point
from avc_sim.substructure import Connection, assemble, couple_frf

ALPHA, BETA = 3.0, 2e-5  # Rayleigh damping of both substructures: C = alpha M + beta K


def chain(masses: list[float], springs: list[float]) -> tuple[np.ndarray, np.ndarray]:
    """Masses in a line; springs[0] to the ground at the first mass, then between neighbours."""
    n = len(masses)
    k = np.zeros((n, n))
    k[0, 0] += springs[0]
    for i in range(1, n):
        s = springs[i]
        k[i - 1, i - 1] += s
        k[i, i] += s
        k[i - 1, i] -= s
        k[i, i - 1] -= s
    return np.diag(masses), k


def as_modal(name: str, m: np.ndarray, k: np.ndarray, beta: float) -> ModalModel:
    evals, vecs = linalg.eigh(k, m)  # mass-normalised
    wr = np.sqrt(evals)
    zeta = ALPHA / (2 * wr) + beta * wr / 2
    gears = load_model().gears
    points = [Point(f"m{i + 1}", "sensor", "clutch", (0.0, 0.0, 0.0)) for i in range(m.shape[0])]
    return ModalModel(name, points, wr / (2 * np.pi), zeta, vecs.T, replace(gears, bearing_load=np.zeros((7, 0))))


TRAIN = chain([1.0, 2.0, 1.5], [4e6, 2e6, 3e6])
HOUSING = chain([3.0, 1.0, 2.0, 0.5], [1e7, 5e6, 8e6, 2e6])


def direct(beta: float, joint_damping: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, int]]:
    """The whole system written out: DOFs A1 A2 A3 B1 B2 B3 B4, then A2 = B4 merged and B1
    removed (grounded)."""
    (ma, ka), (mb, kb) = TRAIN, HOUSING
    m = linalg.block_diag(ma, mb)
    k = linalg.block_diag(ka, kb)
    c = ALPHA * m + beta * k
    a3, b2, b3 = 2, 4, 5

    def spring(i: int, j: int | None, value: float, target: np.ndarray) -> None:
        target[i, i] += value
        if j is not None:
            target[j, j] += value
            target[i, j] -= value
            target[j, i] -= value

    spring(a3, b2, 5e5, k)  # the bearing A3-B2
    spring(a3, b2, joint_damping, c)
    spring(b3, None, 1e6, k)  # a mount B3-ground
    spring(b3, None, 40.0, c)
    # A2 = B4 (rigid): q = T x with x = (A1, A2, A3, B1, B2, B3); B1 = 0: drop it.
    t = np.zeros((7, 6))
    for full, reduced in ((0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (6, 1)):
        t[full, reduced] = 1.0
    t = np.delete(t, 3, axis=1)
    index = {"T:m1": 0, "T:m2": 1, "T:m3": 2, "H:m2": 3, "H:m3": 4, "H:m4": 1}
    return t.T @ m @ t, t.T @ c @ t, t.T @ k @ t, index


def subs(beta: float) -> dict[str, ModalModel]:
    return {"T": as_modal("train", *TRAIN, beta), "H": as_modal("housing", *HOUSING, beta)}


def connections(joint_damping: float) -> list[Connection]:
    return [
        Connection("T:m3", "H:m2", 5e5, joint_damping),
        Connection("T:m2", "H:m4"),  # rigid
        Connection("H:m1"),  # rigid to the ground
        Connection("H:m3", None, 1e6, 40.0),
    ]


def direct_receptance(freqs, beta, joint_damping, outputs, inputs) -> np.ndarray:
    m, c, k, index = direct(beta, joint_damping)
    out = np.empty((freqs.size, len(outputs), len(inputs)), dtype=complex)
    for i, f in enumerate(freqs):
        w = 2 * np.pi * f
        h = np.linalg.inv(k - w**2 * m + 1j * w * c)
        out[i] = h[np.ix_([index[o] for o in outputs], [index[p] for p in inputs])]
    return out


OUTPUTS = ["H:m2", "H:m3", "T:m1", "H:m4"]
INPUTS = ["T:m1", "T:m3", "H:m3"]


def test_frf_based_and_modal_assembly_equal_the_direct_assembly() -> None:
    freqs = np.geomspace(5.0, 2000.0, 300)
    expected = direct_receptance(freqs, BETA, 30.0, OUTPUTS, INPUTS)
    scale = np.abs(expected).max()
    fbs = couple_frf(freqs, subs(BETA), connections(30.0), OUTPUTS, INPUTS)
    np.testing.assert_allclose(fbs, expected, rtol=1e-8, atol=1e-10 * scale)
    system = assemble(subs(BETA), connections(30.0))
    np.testing.assert_allclose(system.receptance(freqs, OUTPUTS, INPUTS), expected, rtol=1e-8, atol=1e-10 * scale)
    # The rigid tie makes its two ends one point.
    np.testing.assert_allclose(
        system.receptance(freqs, ["T:m2"], INPUTS), system.receptance(freqs, ["H:m4"], INPUTS), rtol=1e-9
    )


def test_the_assembly_as_a_modal_model_is_exact_for_proportional_damping() -> None:
    # Mass-proportional damping everywhere (beta 0, no joint damper): the assembly's
    # damping stays proportional and its modal model is exact.
    freqs = np.geomspace(5.0, 2000.0, 300)
    conns = [Connection("T:m3", "H:m2", 5e5), Connection("T:m2", "H:m4"), Connection("H:m1"),
             Connection("H:m3", None, 1e6, 0.0)]  # fmt: skip
    system = assemble(subs(0.0), conns)
    points = [Point(n, "sensor", "clutch", (0.0, 0.0, 0.0)) for n in OUTPUTS]
    model = system.modal_model("assembly", points, replace(load_model().gears, bearing_load=np.zeros((7, 0))))
    m, c, k, index = direct(0.0, 0.0)
    c = c - 40.0 * np.diag([0, 0, 0, 0, 1.0])  # no mount damper in this case
    expected = np.empty((freqs.size, len(OUTPUTS), 1), dtype=complex)
    for i, f in enumerate(freqs):
        w = 2 * np.pi * f
        expected[i] = np.linalg.inv(k - w**2 * m + 1j * w * c)[np.ix_([index[o] for o in OUTPUTS], [index["H:m3"]])]
    got = model.receptance(freqs, OUTPUTS, ["H:m3"])
    np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-10 * np.abs(expected).max())
    assert model.freqs_hz.size == 5  # 7 masses, one tie, one point grounded


def test_a_joint_damper_makes_the_modal_model_an_approximation() -> None:
    # With a bearing damper the assembly's damping is not proportional: the modal model
    # keeps diag(Phi^T C Phi) and drops the cross terms. Measured against the direct
    # assembly, the error is small but not zero (docs/TOOLS.md states the figure).
    freqs = np.geomspace(5.0, 2000.0, 300)
    system = assemble(subs(BETA), connections(30.0))
    points = [Point(n, "sensor", "clutch", (0.0, 0.0, 0.0)) for n in OUTPUTS]
    model = system.modal_model("assembly", points, replace(load_model().gears, bearing_load=np.zeros((7, 0))))
    expected = direct_receptance(freqs, BETA, 30.0, OUTPUTS, INPUTS[:1])
    error = np.abs(model.receptance(freqs, OUTPUTS, INPUTS[:1]) - expected).max() / np.abs(expected).max()
    print(f"\nmodal model with a 30 N s/m bearing damper: {100 * error:.2f} % of the peak receptance off")
    assert 1e-5 < error < 0.01


def test_bad_connections_are_named() -> None:
    with pytest.raises(ValueError, match="expected SUB:POINT"):
        couple_frf(np.array([10.0]), subs(BETA), [Connection("X:m1")], ["T:m1"], ["T:m1"])
    with pytest.raises(ValueError, match="no point 'm9'"):
        assemble(subs(BETA), [Connection("T:m9", "H:m1")])


def test_plant_couple_writes_the_assembly_as_a_model(tmp_path) -> None:
    import subprocess
    import sys

    for name, model in subs(0.0).items():
        model.save(tmp_path / f"{name}.json")
    (tmp_path / "assembly.toml").write_text(
        'name = "two chains"\n[substructures]\nT = "T.json"\nH = "H.json"\n'
        '[[connection]]\na = "T:m3"\nb = "H:m2"\nstiffness_n_per_m = 5e5\n'
        '[[connection]]\na = "T:m2"\nb = "H:m4"\n'
        '[[connection]]\na = "H:m1"\n'
        '[[connection]]\na = "H:m3"\nstiffness_n_per_m = 1e6\n'
    )  # fmt: skip
    out = tmp_path / "assembly.json"
    run = subprocess.run(
        [sys.executable, "-m", "avc.cli", "plant", "couple", str(tmp_path / "assembly.toml"), "--out", str(out)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    model = load_model(out)
    freqs = np.geomspace(5.0, 2000.0, 200)
    m, c, k, index = direct(0.0, 0.0)
    c = c - 40.0 * np.diag([0, 0, 0, 0, 1.0])
    expected = np.array(
        [np.linalg.inv(k - (2 * np.pi * f) ** 2 * m + 2j * np.pi * f * c)[index["H:m3"], index["T:m1"]] for f in freqs]
    )
    # The names two substructures share become SUB.POINT.
    got = model.receptance(freqs, ["H.m3"], ["T.m1"])[:, 0, 0]
    np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-8 * np.abs(expected).max())  # JSON keeps 8 digits

    (tmp_path / "bad.toml").write_text('[substructures]\nT = "T.json"\n[[connection]]\na = "T:m1"\nspring = 3\n')
    bad = subprocess.run(
        [sys.executable, "-m", "avc.cli", "plant", "couple", str(tmp_path / "bad.toml"), "--out", str(out)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert bad.returncode == 2 and "unknown key 'spring'" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


def test_the_coupled_demonstration_gearbox_is_its_two_substructures_joined() -> None:
    # The shipped coupled model against its housing and gear train joined by LM-FBS (a
    # second implementation), the mesh force of gear 3 (+1 pinion, -1 wheel) to every
    # sensor: the exact modal-coordinate assembly to rounding, the shipped modal model
    # within its modal damping (the bearing dampers' cross terms dropped) and its cut at
    # 10 kHz; the frame ties (the fixture path) change the transfer, so both paths carry.
    from avc_sim.generate_coupled import connections, generate_coupled, substructures

    shipped = load_model("coupled-demo")
    assert shipped.mesh_excited and shipped.excitation_points[:2] == ["PIN1", "PIN3"]
    subs = substructures()
    freqs = np.linspace(400.0, 4000.0, 400)
    sensors = shipped.sensors
    mesh = np.array([1.0, -1.0])
    fbs = couple_frf(freqs, subs, connections(), [f"housing:{s}" for s in sensors], ["train:PIN3", "train:WHL3"])
    fbs = fbs @ mesh
    peak = np.abs(fbs).max(axis=0)
    exact = assemble(subs, connections()).receptance(
        freqs, [f"housing:{s}" for s in sensors], ["train:PIN3", "train:WHL3"]
    )
    assert np.abs(exact @ mesh - fbs).max() < 1e-9 * peak.max()
    modal = shipped.receptance(freqs, sensors, ["PIN3", "WHL3"]) @ mesh
    error = np.abs(modal - fbs).max(axis=0) / peak
    print(f"\ncoupled demo modal model against LM-FBS, 400-4000 Hz: at most {100 * error.max():.1f} % of each peak")
    assert error.max() < 0.05
    regenerated = generate_coupled().receptance(freqs, sensors, ["PIN3", "WHL3"]) @ mesh  # eigenvector signs aside
    assert np.abs(regenerated - modal).max() < 1e-4 * peak.min()
    springs = [c for c in connections() if c.stiffness_n_per_m is not None]  # the bearings, no frame ties
    bearings_only = couple_frf(freqs, subs, springs, [f"housing:{s}" for s in sensors], ["train:PIN3", "train:WHL3"])
    change_db = np.abs(20 * np.log10(np.abs(fbs) / np.abs(bearings_only @ mesh)))
    print(f"the frame ties change it by a median {np.median(change_db, axis=0).min():.1f} dB or more per sensor")
    assert np.all(np.median(change_db, axis=0) > 3.0)


def test_control_on_the_coupled_gearbox_reaches_its_optimum(tmp_path) -> None:
    import json
    import subprocess
    import sys

    result = subprocess.run(
        [sys.executable, "-m", "avc.cli", "sim", "run", "coupled_gearbox", "--out", str(tmp_path), "--json"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    points = json.loads(result.stdout)["cases"][0]["points"]
    power = {k: sum(10 ** (p[k] / 10) for p in points.values()) for k in ("before_db", "after_db", "optimum_db")}
    assert 10 * np.log10(power["optimum_db"] / power["before_db"]) < -3.0  # P10 can reduce what the mesh sends
    assert abs(10 * np.log10(power["after_db"] / power["optimum_db"])) < 0.5


def test_the_gear_trains_beam_elements_give_a_free_beams_modes() -> None:
    # A free-free uniform beam: w_n = (beta_n L)^2 sqrt(EI / (rho A L^4)), beta_1 L = 4.7300,
    # beta_2 L = 7.8532 (the roots of cos(x) cosh(x) = 1), from 20 of the generator's elements.
    from avc_sim.generate_coupled import beam_matrices

    length, ei, rho_a, n = 0.3, 15000.0, 7.5, 20
    k, m = np.zeros((2 * n + 2, 2 * n + 2)), np.zeros((2 * n + 2, 2 * n + 2))
    for e in range(n):
        ke, me = beam_matrices(length / n, ei, rho_a)
        k[2 * e : 2 * e + 4, 2 * e : 2 * e + 4] += ke
        m[2 * e : 2 * e + 4, 2 * e : 2 * e + 4] += me
    w = np.sqrt(np.clip(linalg.eigh(k, m, eigvals_only=True), 0.0, None))
    expected = np.array([4.7300408, 7.8532046]) ** 2 * np.sqrt(ei / (rho_a * length**4))
    np.testing.assert_allclose(w[:2], 0.0, atol=1e-3 * expected[0])  # two rigid-body modes
    np.testing.assert_allclose(w[2:4], expected, rtol=1e-4)
    assert np.isclose(m[::2, ::2].sum(), rho_a * length)  # the consistent mass keeps the beam's mass


def test_the_mesh_force_is_one_force_on_the_engaged_pair() -> None:
    # On the coupled model: +1 on the engaged pinion, -1 on its wheel, nothing elsewhere,
    # whatever the torque (no bearing load shift), one phase per tone; on the housing
    # alone the bearings keep their own phases.
    from avc_sim.excitation import GearMesh, excitation_phases, mesh_orders

    coupled = load_model("coupled-demo")
    names = coupled.excitation_points
    for torque in (50.0, 300.0):
        orders = mesh_orders(coupled, GearMesh(gear=5, torque_nm=torque), seed=4)
        for order in orders:
            pattern = dict(zip(names, order.pattern, strict=True))
            assert abs(pattern["PIN5"]) == pytest.approx(1.0) and pattern["WHL5"] == pytest.approx(-pattern["PIN5"])
            assert all(v == 0 for k, v in pattern.items() if k not in ("PIN5", "WHL5"))
        assert len({round(float(np.angle(o.pattern[names.index("PIN5")])), 6) for o in orders}) == len(orders)
    phases = excitation_phases(load_model("housing-demo"), 4, 3)
    assert phases.shape == (3, 8) and np.ptp(phases, axis=1).min() > 0
