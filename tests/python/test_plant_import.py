"""`avc plant import` against the modal sum of the model that was written: a universal
file written by pyuff (nodes, modes with modal masses and damping, shapes in three
translations at nodes, points read along signed directions) and a plain modal table
must give receptances equal to sum_r phi_j phi_k / (w_r^2 - w^2 + 2 j zeta_r w_r w) of
the original numbers; bad files get one line naming the file and what was expected."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import pyuff

from avc_sim import load_model

DIRECTIONS = ("z", "-x", "y", "-z")


def avc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, check=False)


def modal_sum(freqs_hz, damping, shapes, f, j: int, k: int) -> np.ndarray:
    w = 2 * np.pi * f[:, None]
    wr = 2 * np.pi * freqs_hz[None, :]
    return np.sum(shapes[:, j] * shapes[:, k] / (wr**2 - w**2 + 2j * damping * wr * w), axis=1)


@pytest.fixture(scope="module")
def demo():
    # The housing alone: a plain modal model with bearing points, what the importers read.
    return load_model("housing-demo")


def write_points(path: Path, demo, with_nodes: bool) -> None:
    lines = ["name,kind,housing" + (",node,direction" if with_nodes else "")]
    for i, p in enumerate(demo.points):
        lines.append(f"{p.name},{p.kind},{p.housing}" + (f",{101 + i},{DIRECTIONS[i % 4]}" if with_nodes else ""))
    path.write_text("\n".join(lines) + "\n")


def test_a_universal_file_of_nodes_and_modes_imports_to_the_same_receptances(tmp_path, demo) -> None:
    rng = np.random.default_rng(11)
    n_points = len(demo.points)
    masses = rng.uniform(0.5, 3.0, demo.freqs_hz.size)  # kg: the file's shapes are not mass-normalised
    uff_path = tmp_path / "housing.uff"
    uff = pyuff.UFF(str(uff_path))
    nodes = np.arange(101, 101 + n_points)
    xyz_mm = rng.uniform(-300.0, 300.0, (n_points, 3))
    uff.write_sets(
        pyuff.prepare_15(node_nums=nodes, def_cs=[0] * n_points, disp_cs=[0] * n_points, color=[1] * n_points,
                         x=xyz_mm[:, 0], y=xyz_mm[:, 1], z=xyz_mm[:, 2]),
        mode="add",
    )  # fmt: skip
    for r in range(demo.freqs_hz.size):
        translations = rng.standard_normal((3, n_points))  # the components the points do not read: noise
        for i in range(n_points):
            axis = "xyz".index(DIRECTIONS[i % 4][-1])
            sign = -1.0 if DIRECTIONS[i % 4].startswith("-") else 1.0
            # mm, t, s: a mass-normalised shape in 1/sqrt(t) is sqrt(1000) times the one in 1/sqrt(kg)
            translations[axis, i] = sign * demo.shapes[r, i] * np.sqrt(1e3) * np.sqrt(masses[r])
        uff.write_sets(
            pyuff.prepare_55(
                model_type=1, id1="NONE", id2="NONE", id3="NONE", id4="NONE", id5="NONE", analysis_type=2,
                data_ch=2, spec_data_type=8, data_type=2, n_data_per_node=3, node_nums=nodes,
                r1=translations[0], r2=translations[1], r3=translations[2], load_case=1, mode_n=r + 1,
                modal_m=float(masses[r]), freq=float(demo.freqs_hz[r]), modal_damp_vis=float(demo.damping[r]),
                modal_damp_his=0.0,
            ),
            mode="add",
        )  # fmt: skip
    points = tmp_path / "points.csv"
    write_points(points, demo, with_nodes=True)
    out = tmp_path / "imported.json"
    result = avc("plant", "import", str(uff_path), "--points", str(points), "--out", str(out), "--units", "mm-t-s")
    assert result.returncode == 0, result.stderr
    imported = load_model(out)
    # The universal file keeps 6 significant digits (E13.5): the expectation is the modal
    # sum of the numbers as written, the shapes divided by the root of the modal masses and
    # turned from 1/sqrt(t) into 1/sqrt(kg) (the file is in mm, t, s; its modal masses in t).
    stored = np.vectorize(lambda v: float(f"{v:.5e}"))
    freqs, damping = stored(demo.freqs_hz), stored(demo.damping)
    shapes = stored(demo.shapes * np.sqrt(1e3) * np.sqrt(masses)[:, None]) / np.sqrt(1e3 * stored(masses))[:, None]
    f = np.linspace(200.0, 8000.0, 400)
    for j, k in ((0, 0), (1, 5), (n_points - 1, 3)):
        expected = modal_sum(freqs, damping, shapes, f, j, k)
        got = imported.receptance(f, [demo.points[j].name], [demo.points[k].name])[:, 0, 0]
        np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())
        # and within the file's precision of the model it was written from
        original = modal_sum(demo.freqs_hz, demo.damping, demo.shapes, f, j, k)
        assert np.max(np.abs(got - original)) < 2e-3 * np.abs(original).max()
    np.testing.assert_allclose(imported.points[2].xyz_m, xyz_mm[2] * 1e-3, atol=1e-6)  # E13.5 in mm
    assert [p.kind for p in imported.points] == [p.kind for p in demo.points]
    assert imported.gears.pinion_teeth == demo.gears.pinion_teeth


def test_a_modal_table_imports_to_the_same_receptances(tmp_path, demo) -> None:
    table = tmp_path / "modes.csv"
    header = "freq_hz,damping," + ",".join(p.name for p in demo.points)
    rows = [
        f"{float(f)!r},{float(z)!r}," + ",".join(repr(float(v)) for v in demo.shapes[r])
        for r, (f, z) in enumerate(zip(demo.freqs_hz, demo.damping, strict=True))
    ]
    table.write_text("\n".join([header, *rows]) + "\n")
    points = tmp_path / "points.csv"
    write_points(points, demo, with_nodes=False)
    out = tmp_path / "imported.json"
    result = avc("plant", "import", str(table), "--points", str(points), "--out", str(out))
    assert result.returncode == 0, result.stderr
    imported = load_model(out)
    f = np.linspace(200.0, 8000.0, 400)
    expected = modal_sum(demo.freqs_hz, demo.damping, demo.shapes, f, 2, 9)
    got = imported.receptance(f, [demo.points[2].name], [demo.points[9].name])[:, 0, 0]
    np.testing.assert_allclose(got, expected, rtol=1e-6, atol=1e-9 * np.abs(expected).max())


def refused_in_one_line(capsys, args: list[str], expected: str) -> None:
    """`avc plant import ARGS` in this process (an import of the toolkit per case would take
    longer than the cases): status 2 and one line on stderr that says expected."""
    from avc.cli import main

    code = main(["plant", "import", *args])
    err = capsys.readouterr().err
    assert code == 2, (args, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], (args, err)


def test_bad_import_files_get_one_line(tmp_path, demo, capsys) -> None:
    points = tmp_path / "points.csv"
    write_points(points, demo, with_nodes=True)
    out = tmp_path / "m.json"
    nodes_only = tmp_path / "nodes.uff"
    pyuff.UFF(str(nodes_only)).write_sets(
        pyuff.prepare_15(
            node_nums=[1, 2], def_cs=[0, 0], disp_cs=[0, 0], color=[1, 1], x=[0.0, 1.0], y=[0.0, 0.0], z=[0.0, 0.0]
        ),
        mode="add",
    )
    garbage = tmp_path / "garbage.uff"
    garbage.write_text("    -1\n    55\nnot a dataset\n")
    table = tmp_path / "modes.csv"
    table.write_text("freq_hz,damping,MPF1\n100,0.01,0.5\n")
    bad_points = tmp_path / "bad_points.csv"
    bad_points.write_text("name,kind,housing\nMPF1,gauge,clutch\n")
    mesh_points = tmp_path / "mesh_points.csv"
    mesh_points.write_text("name,kind,housing\nMPF1,mesh,clutch\n")
    cases = [
        (nodes_only, points, "no real normal modes"),
        (garbage, points, "it holds datasets none"),
        (table, points, "no column for the points"),
        (table, bad_points, "kind 'gauge' is not one of"),
        (table, mesh_points, "give --gears with a model whose gears load them"),
        (tmp_path / "missing.csv", points, "no such file"),
        (tmp_path / "model.txt", points, "expected a universal file"),
    ]
    (tmp_path / "model.txt").write_text("x")
    for source, pts, expected in cases:
        refused_in_one_line(capsys, [str(source), "--points", str(pts), "--out", str(out)], expected)
    assert not out.exists()


def write_state_space(tmp_path: Path, demo, similarity: bool, units_mass: float) -> tuple[Path, list[str], list[str]]:
    """The demo model as x' = A x + B f, y = C x in SPMWRITE's modal form (states: the
    modal displacements, then their velocities), or another realisation: the states
    w_r q_r and q_r' under a random orthogonal change of states (scaled first, so that the
    mixing keeps A's eigenvalues as well conditioned as the modal form has them), written
    with scipy's Matrix Market writer. Shapes in the unit system of units_mass kg per mass
    unit (lengths in mm when not 1)."""
    from scipy.io import mmwrite
    from scipy.stats import ortho_group

    inputs = demo.candidates + demo.bearings
    outputs = demo.sensors + demo.names("reference") + demo.candidates
    wr = 2 * np.pi * demo.freqs_hz
    r = wr.size
    shapes = demo.shapes * np.sqrt(units_mass)  # phi^T M phi = 1 with M in the file's mass unit
    a = np.block([[np.zeros((r, r)), np.eye(r)], [-np.diag(wr**2), -np.diag(2 * demo.damping * wr)]])
    b = np.vstack([np.zeros((r, len(inputs))), shapes[:, demo.indices(inputs)]])
    c = np.hstack([shapes[:, demo.indices(outputs)].T, np.zeros((len(outputs), r))])
    if similarity:
        scale = np.concatenate([wr, np.ones(r)])
        a, b, c = scale[:, None] * a / scale[None, :], scale[:, None] * b, c / scale[None, :]
        t = ortho_group.rvs(2 * r, random_state=7)
        a, b, c = t @ a @ t.T, t @ b, c @ t.T
    for name, m in (("A", a), ("B", b), ("C", c)):
        mmwrite(str(tmp_path / f"{name}.mtx"), m)
    return tmp_path / "A.mtx", inputs, outputs


def import_collocated(tmp_path, a, b, c, *options: str):
    """A, B, C to Matrix Market files, points P1..Pn each the input and output of its
    index, and `avc plant import` on them: (the finished process, the model file)."""
    from scipy.io import mmwrite

    for name, mat in (("A", a), ("B", b), ("C", c)):
        mmwrite(str(tmp_path / f"{name}.mtx"), mat)
    points = tmp_path / "points.csv"
    points.write_text(
        "name,kind,housing,input,output\n"
        + "".join(f"P{j},candidate,clutch,{j},{j}\n" for j in range(1, b.shape[1] + 1))
    )
    out = tmp_path / "m.json"
    result = avc(
        "plant", "import", str(tmp_path / "A.mtx"), "--b", str(tmp_path / "B.mtx"), "--c", str(tmp_path / "C.mtx"),
        "--points", str(points), *options, "--out", str(out),
    )  # fmt: skip
    return result, out


@pytest.mark.parametrize(("similarity", "units"), [(False, "mm-t-s"), (True, "m-kg-s")])
def test_a_state_space_model_imports_to_the_same_receptances(tmp_path, demo, similarity, units) -> None:
    a_file, inputs, outputs = write_state_space(tmp_path, demo, similarity, 1000.0 if units == "mm-t-s" else 1.0)
    points = tmp_path / "points.csv"
    lines = ["name,kind,housing,input,output"]
    for p in demo.points:
        i = str(inputs.index(p.name) + 1) if p.name in inputs else ""
        o = str(outputs.index(p.name) + 1) if p.name in outputs else ""
        lines.append(f"{p.name},{p.kind},{p.housing},{i},{o}")
    points.write_text("\n".join(lines) + "\n")
    out = tmp_path / "imported.json"
    result = avc(
        "plant", "import", str(a_file), "--b", str(tmp_path / "B.mtx"), "--c", str(tmp_path / "C.mtx"),
        "--points", str(points), "--units", units, "--out", str(out),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    imported = load_model(out)
    np.testing.assert_allclose(imported.freqs_hz, demo.freqs_hz, rtol=1e-9)
    np.testing.assert_allclose(imported.damping, demo.damping, rtol=1e-6)
    f = np.linspace(200.0, 8000.0, 400)
    # An output-only point (sensor) from an input-only one (bearing), a collocated pair
    # (candidates), and a sensor from a candidate.
    for out_name, in_name in (("MPB1", "B2"), ("P3", "P9"), ("MPF1", "P10")):
        j, k = demo.index(out_name), demo.index(in_name)
        expected = modal_sum(demo.freqs_hz, demo.damping, demo.shapes, f, j, k)
        got = imported.receptance(f, [out_name], [in_name])[:, 0, 0]
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-7 * np.abs(expected).max())


def test_bad_state_space_files_get_one_line(tmp_path, demo, capsys) -> None:
    a_file, inputs, outputs = write_state_space(tmp_path, demo, False, 1.0)
    from scipy.io import mmwrite

    b_file, c_file = tmp_path / "B.mtx", tmp_path / "C.mtx"
    good = tmp_path / "points.csv"
    good.write_text("name,kind,housing,input,output\nP1,candidate,clutch,1,9\nMPF1,sensor,clutch,,1\n")
    apart = tmp_path / "apart.csv"
    apart.write_text("name,kind,housing,input,output\nP1,candidate,clutch,1,\nMPF1,sensor,clutch,,1\n")
    beyond = tmp_path / "beyond.csv"
    beyond.write_text("name,kind,housing,input,output\nP1,candidate,clutch,99,9\n")
    zero = tmp_path / "zero.csv"
    zero.write_text("name,kind,housing,input,output\nP1,candidate,clutch,0,9\n")
    rigid = tmp_path / "rigid.mtx"  # a free mass: x'' = f, poles at 0
    mmwrite(str(rigid), np.array([[0.0, 1.0], [0.0, 0.0]]))
    w0 = 2 * np.pi * 100.0
    mmwrite(str(tmp_path / "damped.mtx"), np.array([[0.0, 1.0], [-(w0**2), -0.02 * w0]]))
    mmwrite(str(tmp_path / "b1.mtx"), np.array([[0.0], [1.0]]))
    mmwrite(str(tmp_path / "c1.mtx"), np.array([[1.0, 0.0]]))
    one = tmp_path / "one.csv"
    one.write_text("name,kind,housing,input,output\nP1,candidate,clutch,1,1\n")
    oblong = tmp_path / "oblong.mtx"
    mmwrite(str(oblong), np.ones((4, 3)))
    garbage = tmp_path / "garbage.mtx"
    garbage.write_text("%%MatrixMarket matrix array real general\n2 2\n1\nx\n")
    (tmp_path / "model.uff").write_text("x")
    complex_file = tmp_path / "complex.mtx"
    mmwrite(str(complex_file), np.array([[1j, 0.0], [0.0, 1.0]]))
    huge = tmp_path / "huge.mtx"
    huge.write_text("%%MatrixMarket matrix coordinate real general\n100000 100000 1\n1 1 1.0\n")
    unstable = tmp_path / "unstable.mtx"
    w = 2 * np.pi * 100.0
    mmwrite(str(unstable), np.array([[0.0, 1.0], [-(w**2), +0.02 * w]]))
    # A flipped output row at a shared point that is not the strongest: not reciprocal.
    flipped = tmp_path / "flipped.mtx"
    c_matrix = np.hstack([demo.shapes[:, demo.indices(outputs)].T, np.zeros((len(outputs), demo.freqs_hz.size))])
    c_matrix[outputs.index("P2")] *= -1.0
    mmwrite(str(flipped), c_matrix)
    shared = tmp_path / "shared.csv"
    shared.write_text(
        "name,kind,housing,input,output\n"
        + "".join(
            f"{name},candidate,clutch,{inputs.index(name) + 1},{outputs.index(name) + 1}\n" for name in demo.candidates
        )
    )
    # One shared point whose output is the opposite of its input: a negative residue.
    mmwrite(str(tmp_path / "c_neg.mtx"), np.array([[-1.0, 0.0]]))
    # Forces entered on the displacement states (B's halves swapped): not a structure's
    # force input; its "modes" would not reproduce the model's own transfer.
    b_swapped = tmp_path / "b_swapped.mtx"
    r = demo.freqs_hz.size
    mmwrite(str(b_swapped), np.vstack([demo.shapes[:, demo.indices(inputs)], np.zeros((r, len(inputs)))]))
    cases = [
        ([str(a_file), "--b", str(b_swapped), "--c", str(c_file), "--points", str(shared)], "only to"),
        ([str(complex_file), "--b", str(b_file), "--c", str(c_file), "--points", str(good)], "a complex matrix"),
        ([str(huge), "--b", str(b_file), "--c", str(c_file), "--points", str(good)], "at most 3000 x 3000"),
        (
            [str(unstable), "--b", str(tmp_path / "b1.mtx"), "--c", str(tmp_path / "c1.mtx"), "--points", str(one)],
            "2 unstable poles",
        ),
        ([str(a_file), "--b", str(b_file), "--c", str(flipped), "--points", str(shared)], "not reciprocal"),
        (
            [
                str(rigid.with_name("damped.mtx")),
                "--b",
                str(tmp_path / "b1.mtx"),
                "--c",
                str(tmp_path / "c_neg.mtx"),
                "--points",
                str(one),
            ],
            "residue from its input to its output is negative",
        ),
        ([str(a_file), "--b", str(b_file), "--c", str(c_file), "--points", str(apart)], "no point is both"),
        ([str(a_file), "--b", str(b_file), "--c", str(c_file), "--points", str(beyond)], "input 99, but B has 19"),
        ([str(a_file), "--b", str(b_file), "--c", str(c_file), "--points", str(zero)], "must be a whole number from 1"),
        (
            [str(rigid), "--b", str(tmp_path / "b1.mtx"), "--c", str(tmp_path / "c1.mtx"), "--points", str(one)],
            "poles at 0 Hz",
        ),
        ([str(oblong), "--b", str(b_file), "--c", str(c_file), "--points", str(good)], "expected a square matrix"),
        ([str(garbage), "--b", str(b_file), "--c", str(c_file), "--points", str(good)], "not a Matrix Market file"),
        ([str(a_file), "--b", str(c_file), "--c", str(c_file), "--points", str(good)], "B has 19 rows; A has 260"),
        ([str(a_file), "--points", str(good)], "--b and --c go with an A.mtx only"),
        ([str(tmp_path / "model.uff"), "--b", str(b_file), "--c", str(c_file), "--points", str(good)], "--b and --c"),
        ([str(a_file), "--b", str(tmp_path / "none.mtx"), "--c", str(c_file), "--points", str(good)], "no such file"),
    ]
    out = tmp_path / "m.json"
    for args, expected in cases:
        refused_in_one_line(capsys, [*args, "--out", str(out)], expected)
    assert not out.exists()
    assert len(inputs) == 19 and len(outputs) == 19


def test_state_space_repeated_undamped_and_overdamped_poles(tmp_path) -> None:
    # Two modes with one frequency and damping (a symmetric part: only the sum of their
    # residues is fixed, whatever realisation), an undamped mode (takes --damping), and an
    # overdamped one (real poles: no mode, left out), mixed by a random orthogonal change
    # of (scaled) states; the receptances must be the modal sum with those damping values.
    from scipy.stats import ortho_group

    freqs = np.array([200.0, 200.0, 450.0, 800.0, 1300.0])
    damping = np.array([0.02, 0.02, 0.0, 0.03, 1.5])  # the 1300 Hz "mode" is overdamped
    rng = np.random.default_rng(3)
    shapes = rng.standard_normal((5, 4))  # 4 points, all shared
    wr = 2 * np.pi * freqs
    r = freqs.size
    a = np.block([[np.zeros((r, r)), np.diag(wr)], [-np.diag(wr), -np.diag(2 * damping * wr)]])
    b = np.vstack([np.zeros((r, 4)), shapes])
    c = np.hstack([(shapes / wr[:, None]).T, np.zeros((4, r))])
    t = ortho_group.rvs(2 * r, random_state=11)
    result, out = import_collocated(tmp_path, t @ a @ t.T, t @ b, c @ t.T, "--damping", "0.01")
    assert result.returncode == 0, result.stderr
    assert "2 real poles" in result.stdout and "1 repeated poles" in result.stdout and "--damping 0.01" in result.stdout
    imported = load_model(out)
    np.testing.assert_allclose(imported.freqs_hz, freqs[:4], rtol=1e-9)
    np.testing.assert_allclose(imported.damping, [0.02, 0.02, 0.01, 0.03], rtol=1e-6)
    f = np.linspace(100.0, 1000.0, 300)
    kept, zeta = shapes[:4], np.array([0.02, 0.02, 0.01, 0.03])
    for j, k in ((0, 1), (2, 2), (3, 0)):
        expected = modal_sum(freqs[:4], zeta, kept, f, j, k)
        got = imported.receptance(f, [f"P{j + 1}"], [f"P{k + 1}"])[:, 0, 0]
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-7 * np.abs(expected).max())


def test_a_state_space_model_with_local_damping_imports_with_its_real_shapes(tmp_path) -> None:
    # A 4-mass chain in physical coordinates with one local damper (damping not
    # proportional: complex modes); the import keeps the real parts, says so, and its own
    # check against C (jw I - A)^-1 B passes; the receptance against the direct solution.
    m = np.diag([2.0, 1.5, 1.0, 0.8])
    k = 1e6 * np.array([[3.0, -1, 0, 0], [-1, 2, -1, 0], [0, -1, 2, -1], [0, 0, -1, 1]])
    c = 1e-5 * k + 2.0 * m
    c[3, 3] += 30.0
    minv = np.linalg.inv(m)
    a = np.block([[np.zeros((4, 4)), np.eye(4)], [-minv @ k, -minv @ c]])
    b = np.vstack([np.zeros((4, 4)), minv])
    cm = np.hstack([np.eye(4), np.zeros((4, 4))])
    result, out = import_collocated(tmp_path, a, b, cm)
    assert result.returncode == 0, result.stderr
    assert "shapes complex by up to" in result.stdout and "reproduce C (jw I - A)^-1 B" in result.stdout
    model = load_model(out)
    f = np.linspace(30.0, 400.0, 200)
    direct = np.array([np.linalg.inv(k - (2 * np.pi * x) ** 2 * m + 2j * np.pi * x * c)[3, 0] for x in f])
    got = model.receptance(f, ["P4"], ["P1"])[:, 0, 0]
    assert np.abs(got - direct).max() < 0.05 * np.abs(direct).max()
