"""FE-to-test correlation and the joint fit against known truths: a "test" measured on
one model and an "FE" model with known frequency errors (two close modes swapped in
order), known damping errors and the same shapes; a secondary path measured with a known
joint, fitted back from the nominal joint."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from avc.design.correlate import correlate, mac
from avc.design.joint_fit import fit_joint
from avc.design.model_update import measure
from avc_sim import load_model
from avc_sim.actuator import JOINTS, Joint
from avc_sim.runner import build_plant


def avc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, check=False)


@pytest.fixture(scope="module")
def truth():
    return load_model("housing-demo")  # well-separated housing modes to pair


def test_mac_is_one_for_scaled_shapes_and_zero_for_orthogonal_ones() -> None:
    a = np.array([[1.0, 2.0, -1.0], [1.0, 0.0, 1.0]])
    b = np.array([[-3.0, -6.0, 3.0], [1.0, -1.0, -1.0]])  # -3 x the first; orthogonal to both
    m = mac(a, b)
    assert m[0, 0] == pytest.approx(1.0) and m[0, 1] == pytest.approx(0.0) and m[1, 1] == pytest.approx(0.0)
    assert m[1, 0] == pytest.approx(0.0)


def test_correlation_pairs_by_shape_and_measures_the_known_deviations(truth, tmp_path) -> None:
    rng = np.random.default_rng(2)
    delta = rng.uniform(-0.03, 0.03, truth.freqs_hz.size)
    freqs = truth.freqs_hz * (1 + delta)
    # Modes 10 and 11 (2196 and 2270 Hz) swap order in the "FE": pairing by frequency
    # would cross them, by shape it must not.
    freqs[9], freqs[10] = truth.freqs_hz[10] * 1.005, truth.freqs_hz[9] * 0.995
    delta[9], delta[10] = freqs[9] / truth.freqs_hz[9] - 1, freqs[10] / truth.freqs_hz[10] - 1
    fe = replace(truth, freqs_hz=freqs, damping=truth.damping * 1.5)
    outputs = [p for p in truth.sensors if p != "EOL"] + truth.candidates
    test = measure(truth, np.arange(300.0, 3000.0, 0.25), outputs, ["P1", "P9", "P10"], None, 0.0, 1)
    r = correlate(fe, test)
    assert len(r["pairs"]) >= 8
    for p in r["pairs"]:
        # The test mode is the true mode nearest its picked frequency; the pair must be it.
        true_mode = int(np.argmin(np.abs(truth.freqs_hz - p["test_hz"]))) + 1
        assert p["model_mode"] == true_mode, p
        # Peak picking finds the true frequency within 0.2 % (a neighbour's tail shifts the
        # summed power's peak), so the deviation is the known one within that.
        assert p["test_hz"] == pytest.approx(truth.freqs_hz[true_mode - 1], rel=0.002)
        assert p["model_hz"] == fe.freqs_hz[true_mode - 1]
        assert p["frequency_deviation_percent"] == pytest.approx(100 * delta[true_mode - 1], abs=0.2)
        assert p["mac"] > 0.99
    assert {p["model_mode"] for p in r["pairs"]} >= {10, 11}
    assert np.median([p["damping_deviation_percent"] for p in r["pairs"]]) == pytest.approx(50.0, abs=5.0)

    # The command, from a hammer test's universal file (acceleration over force).
    from avc.export import write_frf_uff

    w2 = (2 * np.pi * test.freqs_hz) ** 2
    uff = write_frf_uff(
        tmp_path / "hammer.uff", test.freqs_hz, -w2[:, None, None] * test.data, test.outputs, test.inputs,
        unit="m/s^2/N", response_type=12, reference_type=13,
    )  # fmt: skip
    fe_path = tmp_path / "fe.json"
    fe.save(fe_path)
    out = avc("model", "correlate", str(uff), "--plant", str(fe_path), "--json", "--plot", str(tmp_path / "mac.png"))
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert [p["model_mode"] for p in report["pairs"]] == [p["model_mode"] for p in r["pairs"]]
    assert (tmp_path / "mac.png").stat().st_size > 10000


def test_the_joint_fit_recovers_a_known_joint_from_its_path(truth, tmp_path) -> None:
    points = [p for p in truth.sensors if p != "EOL"]
    f = np.linspace(500.0, 5000.0, 120)
    joint = Joint(1.2e7, 300.0)  # the clutch joint, nominal 3e7 N/m and 500 N s/m
    measured = build_plant(truth, 20000.0, tuple(points), ("P1",), joints=dict(JOINTS) | {"clutch": joint})
    h = measured.secondary(f)[:, :, 0]
    rng = np.random.default_rng(1)
    h = h * (1 + 0.01 * (rng.standard_normal(h.shape) + 1j * rng.standard_normal(h.shape)) / np.sqrt(2))
    r = fit_joint(truth, f, h, points, "P1", 20000.0)
    print(f"\njoint fit: {r['fitted']}, path error {r['rms_db']['before']:.2f} -> {r['rms_db']['after']:.2f} dB rms")
    assert r["fitted"]["stiffness_n_per_m"] == pytest.approx(joint.stiffness_n_per_m, rel=0.01)
    assert r["fitted"]["damping_ns_per_m"] == pytest.approx(joint.damping_ns_per_m, rel=0.03)
    assert r["rms_db"]["before"] > 3.0 and r["rms_db"]["after"] < 0.2  # 1 % complex noise is 0.06 dB rms
    assert not r["notes"]

    # The command on an FRF file in the export layout.
    np.savez(
        tmp_path / "path.npz", freqs_hz=f, fs_hz=20000.0, point_names=np.array(points),
        candidate_names=np.array(["P1"]), secondary=h[:, :, None],
    )  # fmt: skip
    out = avc("model", "update", str(tmp_path / "path.npz"), "--plant", "housing-demo", "--joints", "--out",
              str(tmp_path / "j.json"), "--json")  # fmt: skip
    assert out.returncode == 0, out.stderr
    fitted = json.loads((tmp_path / "j.json").read_text())["joints"][0]["fitted"]
    assert fitted["stiffness_n_per_m"] == pytest.approx(joint.stiffness_n_per_m, rel=0.01)
    bad = avc("model", "update", str(tmp_path / "path.npz"), "--joints", "--candidates", "P7")
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
