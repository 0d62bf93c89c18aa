"""The Python binding of the control core, against independent expectations."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import FS, FirPlant, phasors

import avc
from avc.native import builder, constants


def table(plant: FirPlant, exact: list[float]) -> tuple[np.ndarray, np.ndarray]:
    f = np.union1d(np.arange(500.0, 5001.0, 50.0), exact)
    return f, np.stack([plant.response(x) for x in f])


def test_python_enums_match_the_shared_header() -> None:
    c = constants()
    for member in avc.Algorithm:
        assert c[f"AVC_ALGO_{member.name}"] == member.value
    for member in avc.Fault:
        if member.name != "NONE":
            assert c[f"AVC_FAULT_{member.name}"] == member.value
    for member in avc.State:
        assert c[f"AVC_STATE_{member.name}"] == member.value


def test_mimo_reaches_the_numpy_least_squares_optimum(rng: np.random.Generator) -> None:
    ns, na, f = 7, 2, 2500.0
    taps = 0.3 * rng.standard_normal((ns, na, 5))
    probe = FirPlant(taps, {})
    h = probe.response(f)
    d = -(h @ (0.2 * (rng.standard_normal(na) + 1j * rng.standard_normal(na))))
    d += 0.01 * (rng.standard_normal(ns) + 1j * rng.standard_normal(ns))
    plant = FirPlant(taps, {f: d})
    cfg = avc.ControllerConfig(n_sensors=ns, n_actuators=na, algorithm="simo", fixed_hz=[f], tau_s=0.05)
    controller = avc.Controller(cfg, table(plant, [f]))
    n = int(3.0 * FS)
    e = plant.run(controller, n)
    u_opt, *_ = np.linalg.lstsq(h, -d, rcond=None)
    optimum = np.sum(np.abs(d + h @ u_opt) ** 2)
    achieved = np.sum(np.abs(phasors(e, f, n - 2000)) ** 2)
    assert 10 * np.log10(optimum / np.sum(np.abs(d) ** 2)) < -10.0
    assert abs(10 * np.log10(achieved / optimum)) < 0.1
    w = controller.coefficients
    assert w.shape == (na, 1, 2)
    np.testing.assert_allclose(w[:, 0, 0] - 1j * w[:, 0, 1], u_opt, rtol=0.01, atol=1e-4)


def test_block_form_equals_sample_by_sample(rng: np.random.Generator) -> None:
    plant = FirPlant(0.3 * rng.standard_normal((3, 1, 4)), {})
    cfg = avc.ControllerConfig(n_sensors=3, algorithm="simo", fixed_hz=[1500.0, 3000.0])
    e = (0.02 * rng.standard_normal((5000, 3))).astype(np.float32)
    one = avc.Controller(cfg, table(plant, []))
    two = avc.Controller(cfg, table(plant, []))
    u_block, dac = one.process(e)
    u_steps = np.array([two.step(x) for x in e])
    np.testing.assert_array_equal(u_block, u_steps)
    assert dac.shape == (5000, 1) and dac.dtype == np.uint16
    np.testing.assert_array_equal(one.coefficients, two.coefficients)


def test_bad_config_raises_with_code_and_field_and_keeps_the_running_one(rng: np.random.Generator) -> None:
    plant = FirPlant(0.3 * rng.standard_normal((1, 1, 4)), {2500.0: np.array([0.05 + 0.02j])})
    good = avc.ControllerConfig(fixed_hz=[2500.0])
    path = table(plant, [2500.0])
    running, twin = avc.Controller(good, path), avc.Controller(good, path)
    plant.run(running, 2000)
    FirPlant(plant.taps, plant.tones).run(twin, 2000)

    freqs, values = path
    bad_freqs = freqs.copy()
    bad_freqs[10] = bad_freqs[9]
    with pytest.raises(avc.ConfigError) as info:
        running.configure(good, (bad_freqs, values))
    assert info.value.code == constants()["AVC_ERR_TABLE_ORDER"]
    assert info.value.field == "secondary_path.freqs_hz" and info.value.index == 10

    with pytest.raises(avc.ConfigError) as info:
        running.configure(avc.ControllerConfig(fixed_hz=[2500.0], tau_s=-1.0), path)
    assert info.value.code == constants()["AVC_ERR_STEP_SIZE"] and info.value.field == "tau_s"

    e = 0.01 * rng.standard_normal((3000, 1))
    np.testing.assert_array_equal(running.process(e)[0], twin.process(e)[0])


@pytest.mark.parametrize(
    ("config", "code", "field"),
    [
        (dict(n_sensors=9), "SIZE", "n_sensors"),
        (dict(fixed_hz=[9500.0]), "FREQUENCY", "fixed_hz"),
        (dict(algorithm="lms"), "UNKNOWN_MODE", "algorithm"),
        (dict(weights="loud"), "UNKNOWN_MODE", "weights"),
        (dict(orders=[1.0, 2.0], teeth=-3.0), "RANGE", "teeth"),
        (dict(algorithm="projected"), "TABLE_MISSING", "transmissibility"),
        (dict(mu=-0.1), "STEP_SIZE", "mu"),
    ],
)
def test_config_errors_name_the_field(config: dict, code: str, field: str) -> None:
    f = np.linspace(500.0, 5000.0, 10)
    n_sensors = config.get("n_sensors", 1)
    h = np.full((10, n_sensors, 1), 0.2 + 0.1j)
    with pytest.raises(avc.ConfigError) as info:
        avc.Controller(avc.ControllerConfig(**config), (f, h))
    assert info.value.code == constants()[f"AVC_ERR_{code}"]
    assert info.value.field == field
    assert field in str(info.value)


def test_table_shape_mismatch_is_a_config_error() -> None:
    f = np.linspace(500.0, 5000.0, 10)
    with pytest.raises(avc.ConfigError, match="secondary_path.values"):
        avc.Controller(avc.ControllerConfig(n_sensors=3), (f, np.ones((10, 2, 1))))


def test_nan_input_raises_the_fault_and_fades_out() -> None:
    f = np.linspace(500.0, 5000.0, 10)
    controller = avc.Controller(avc.ControllerConfig(), (f, np.full((10, 1, 1), 0.3)))
    k = np.arange(4000)
    for x in 0.05 * np.cos(2 * np.pi * 2500 * k / FS):
        controller.step([x])
    controller.step([float("nan")])
    assert controller.faults & avc.Fault.NOT_FINITE_INPUT
    for _ in range(int(0.05 * FS) + 1):
        u = controller.step([0.0])
    assert u[0] == 0.0 and controller.status.state == avc.State.FAULTED


def test_rpm_sets_the_harmonic_frequencies() -> None:
    f = np.linspace(100.0, 9000.0, 90)
    cfg = avc.ControllerConfig(orders=[1.0, 2.0, 3.0], teeth=12, rpm=3000.0)
    controller = avc.Controller(cfg, (f, np.full((90, 1, 1), 0.3)))
    np.testing.assert_allclose(controller.status.frequencies_hz, [600.0, 1200.0, 1800.0])
    controller.set_rpm(1500.0)
    np.testing.assert_allclose(controller.status.frequencies_hz, [300.0, 600.0, 900.0])


def test_fingerprint_changes_when_a_source_changes(tmp_path) -> None:
    root = tmp_path
    for rel in ("firmware/core/src/a.cpp", "firmware/abi/avc_core.h", "shared/avc/config.h"):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text("x")
    (root / "CMakeLists.txt").write_text("y")
    before = builder.fingerprint(root)
    (root / "firmware/core/src/a.cpp").write_text("x2")
    assert builder.fingerprint(root) != before


def _avc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, check=False)


def test_cli_bench_core_json_keys() -> None:
    result = _avc("bench", "core", "--json", "--samples", "3000")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    names = [c["name"] for c in report["configs"]]
    assert {"siso-1", "simo-7x1", "simo-7x4x2", "switched-7", "mixed-7", "projected-7"} <= set(names)
    for c in report["configs"]:
        assert {
            "name",
            "algorithm",
            "sensors",
            "actuators",
            "harmonics",
            "multiplications_per_sample",
            "native_ns_per_step",
        } <= set(c)
        assert c["native_ns_per_step"] > 0


def test_cli_help_lists_the_subcommands() -> None:
    result = _avc("--help")
    assert result.returncode == 0
    for word in ("demo", "bench", "version"):
        assert word in result.stdout
