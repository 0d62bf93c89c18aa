"""Bad input from a user ends in one line naming the file (or option), the key and what
was expected, with exit status 2: never a traceback, never a silent run on nonsense.
Each case here was found by a hostile pass over the command line (and ended in a
traceback or in an absurd result before)."""

from __future__ import annotations

import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
POINTS = ["MPF1", "MPF2", "MPF3", "MPB1", "MPB2", "MPB3", "MPB4"]
CANDIDATES = [f"P{i}" for i in range(1, 12)]


def avc(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


def frf_arrays() -> dict[str, np.ndarray]:
    """A small file in the export layout (avc plant export), random but well-formed."""
    rng = np.random.default_rng(3)
    freqs = np.linspace(400.0, 6000.0, 120)
    sec = rng.standard_normal((freqs.size, len(POINTS), len(CANDIDATES))) * (1 + 1j)
    return {
        "freqs_hz": freqs,
        "point_names": np.array(POINTS),
        "point_housing": np.array(["clutch"] * 3 + ["transverse"] * 4),
        "candidate_names": np.array(CANDIDATES),
        "candidate_housing": np.array(["clutch", "clutch"] + ["transverse"] * 9),
        "secondary": sec,
        "primary": sec[:, :, 0],
    }


def recording_arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(4)
    n = 20000
    return {
        "fs_hz": np.array(20000.0),
        "sensor_names": np.array(POINTS),
        "sensor_volts": 0.01 * rng.standard_normal((n, len(POINTS))),
        "actuator_names": np.array(["P10"]),
        "actuator_volts": rng.standard_normal((n, 1)),
        "control_on_s": np.array(0.0),
    }


def write_npz(path: Path, arrays: dict[str, np.ndarray]) -> Path:
    np.savez(path, **arrays)
    return path


def changed(base: Callable[[], dict[str, np.ndarray]], **edits: object) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        arrays = base()
        for key, value in edits.items():
            if value is None:
                arrays.pop(key)
            else:
                arrays[key] = np.asarray(value)
        return write_npz(folder / "input.npz", arrays)

    return make


def truncated(base: Callable[[], dict[str, np.ndarray]]) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        whole = write_npz(folder / "whole.npz", base())
        data = whole.read_bytes()
        (folder / "input.npz").write_bytes(data[: len(data) // 2])
        return folder / "input.npz"

    return make


def text_file(text: str, name: str = "input.toml") -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        (folder / name).write_text(text)
        return folder / name

    return make


def json_file(data: object, name: str = "input.json") -> Callable[[Path], Path]:
    return text_file(json.dumps(data), name)


def calibration(**params: float) -> dict[str, object]:
    p = {"Gs": 0.02, "Lm": 8.0, "Mm": 0.5, "Nm": 0.5, "Pa": 6.0, "Qa": 0.5}
    p.update(params)
    return {"params": p, "w0_rad_s": 6283.2, "band_hz": [100.0, 8000.0], "sensitivity_v_per_ms2": 0.01}


def demo_model(edit: Callable[[dict], None]) -> Callable[[Path], Path]:
    def make(folder: Path) -> Path:
        data = json.loads((ROOT / "sim/avc_sim/data/demo_gearbox.json").read_text())
        edit(data)
        (folder / "plant.json").write_text(json.dumps(data))
        return folder / "plant.json"

    return make


def without_candidates(d: dict) -> None:
    keep = [i for i, p in enumerate(d["points"]) if p["kind"] != "candidate"]
    d["points"] = [d["points"][i] for i in keep]
    d["modes"]["shapes"] = [[row[i] for i in keep] for row in d["modes"]["shapes"]]


def zero_shapes(d: dict) -> None:
    d["modes"]["shapes"] = [[0.0] * len(row) for row in d["modes"]["shapes"]]


def scaled(section: str, key: str, factor: float) -> Callable[[dict], None]:
    def edit(d: dict) -> None:
        d[section][key] = (np.asarray(d[section][key]) * factor).tolist()

    return edit


def measurement(**edits: object) -> Callable[[Path], Path]:
    def base() -> dict[str, np.ndarray]:
        rng = np.random.default_rng(6)
        return {
            "kind": np.array("receptance"),
            "freqs_hz": np.linspace(300.0, 3000.0, 50),
            "H": rng.standard_normal((50, 3, 1)) * (1 + 1j),
            "point_names": np.array(POINTS[:3]),
            "candidate_names": np.array(["P10"]),
            "reference": np.array(""),
        }

    return changed(base, **edits)


def calibration_run(folder: Path) -> Path:
    """MFC and accelerometer at one point, without the accelerometer's sensitivity."""
    rng = np.random.default_rng(7)
    x = rng.standard_normal((40000, 1))
    return write_npz(
        folder / "input.npz",
        {"fs_hz": np.array(20000.0), "sensor_names": np.array(["MPB1"]), "sensor_volts": x, "accel_volts": x},
    )


STEADY = """
[run]
duration_s = 0.5
control_on_s = 0.1
[excitation]
gear = 3
rpm = 3000
"""

# (id, how to make the input file or None, arguments with {file} for it, words the one line must hold)
CASES: list[tuple[str, Callable[[Path], Path] | None, list[str], list[str]]] = [
    ("place-truncated-npz", truncated(frf_arrays), ["place", "single", "{file}"], ["not a readable npz"]),
    ("place-empty-file", text_file("", "input.npz"), ["place", "single", "{file}"], ["not a readable npz"]),
    ("place-missing-key", changed(frf_arrays, secondary=None), ["place", "single", "{file}"], ["no key 'secondary'"]),
    ("place-names-0d", changed(frf_arrays, point_names="MPF1"), ["place", "single", "{file}"], ["'point_names'"]),
    (
        "place-names-disagree-with-arrays",
        changed(frf_arrays, point_names=np.array(POINTS[:5])),
        ["place", "single", "{file}"],
        ["'secondary'", "does not match"],
    ),
    (
        "place-secondary-2d",
        changed(frf_arrays, secondary=np.ones((120, 7))),
        ["place", "single", "{file}"],
        ["'secondary'", "dimensions"],
    ),
    (
        "place-secondary-text",
        changed(frf_arrays, secondary=np.full((120, 7, 11), "x")),
        ["place", "single", "{file}"],
        ["'secondary'", "expected numbers"],
    ),
    (
        "place-secondary-nan",
        changed(frf_arrays, secondary=np.full((120, 7, 11), np.nan)),
        ["place", "single", "{file}"],
        ["'secondary'", "NaN"],
    ),
    (
        "place-housing-unknown",
        changed(frf_arrays, point_housing=np.array(["mars"] * 7)),
        ["place", "single", "{file}"],
        ["'point_housing'", "clutch"],
    ),
    (
        "place-frequencies-reversed",
        changed(frf_arrays, freqs_hz=np.linspace(6000.0, 400.0, 120)),
        ["place", "single", "{file}"],
        ["'freqs_hz'", "increasing"],
    ),
    ("place-pairs-size-0", None, ["place", "pairs", "x.npz", "--size", "0"], ["--size", "outside 2 .. 4"]),
    ("place-beta-nan", None, ["place", "single", "x.npz", "--beta", "nan"], ["--beta", "outside"]),
    (
        "place-band-reversed",
        changed(frf_arrays),
        ["place", "single", "{file}", "--band", "5000", "500"],
        ["lower edge"],
    ),
    (
        "frf-truncated-recording",
        truncated(recording_arrays),
        ["frf", "{file}", "--input", "P10"],
        ["not a readable npz"],
    ),
    (
        "frf-missing-key",
        changed(recording_arrays, fs_hz=None),
        ["frf", "{file}", "--input", "P10"],
        ["no key 'fs_hz'"],
    ),
    (
        "frf-names-disagree",
        changed(recording_arrays, sensor_names=np.array(POINTS[:3])),
        ["frf", "{file}", "--input", "P10"],
        ["'sensor_volts'", "columns"],
    ),
    (
        "config-secondary-truncated",
        truncated(frf_arrays),
        # the table is read (and refused) before the board is even opened
        ["config", "set", "--port", "/nonexistent-port", "bench.toml", "--secondary", "{file}"],
        ["not a readable npz"],
    ),
    (
        "sim-nested-list-in-numbers",
        text_file(STEADY.replace("gear = 3", "gear = 3\ntones_hz = [[1000, 2000]]")),
        ["sim", "run", "{file}"],
        ["[excitation] tones_hz", "item 0"],
    ),
    (
        "sim-string-in-numbers",
        text_file(STEADY.replace("gear = 3", 'gear = 3\nharmonics = ["one"]')),
        ["sim", "run", "{file}"],
        ["[excitation] harmonics", "item 0"],
    ),
    (
        "sim-nan-torque",
        text_file(STEADY.replace("gear = 3", "gear = 3\ntorque_nm = nan")),
        ["sim", "run", "{file}"],
        ["[excitation] torque_nm", "0 .. 5000 N m"],
    ),
    (
        "sim-infinite-broadband",
        text_file(STEADY.replace("gear = 3", "gear = 3\nbroadband_n_rms = inf")),
        ["sim", "run", "{file}"],
        ["[excitation] broadband_n_rms"],
    ),
    (
        "sim-harmonic-zero",
        text_file(STEADY.replace("gear = 3", "gear = 3\nharmonics = [0]")),
        ["sim", "run", "{file}"],
        ["[excitation] harmonics", "1 .. 50"],
    ),
    ("plant-json-list", text_file("[1, 2, 3]", "plant.json"), ["plant", "show", "--plant", "{file}"], ["JSON object"]),
    (
        "plant-json-wrong-types",
        text_file(json.dumps({"format": "avc-modal-model", "version": 1, "points": "all"}), "plant.json"),
        ["plant", "show", "--plant", "{file}"],
        ["points"],
    ),
    (
        "rpm-gear-300",
        None,
        ["rpm", "--port", "/nonexistent-port", "1000", "--gear", "300"],
        ["--gear", "outside 0 .. 10"],
    ),
    ("rpm-negative", None, ["rpm", "--port", "/nonexistent-port", "--", "-5"], ["outside 0 .. 30000"]),
    (
        "identify-out-not-npz",
        None,
        ["identify", "--port", "/nonexistent-port", "--out", "table.txt"],
        ["--out table.txt", ".npz"],
    ),
    (
        "identify-plot-unknown-format",
        None,
        ["identify", "--port", "/nonexistent-port", "--plot", "bode.xyz"],
        ["--plot bode.xyz", ".png"],
    ),
    (
        "sim-too-short-for-a-report",
        text_file(
            STEADY.replace("duration_s = 0.5\ncontrol_on_s = 0.1", "duration_s = 0.3\ncontrol_on_s = 0.25")
            + '[controller]\nalgorithm = "simo"\norders = [1]\n'
        ),
        ["sim", "run", "{file}"],
        ["[run] duration_s", "0.1 s of control"],
    ),
    (
        "sim-orders-repeat",
        text_file(STEADY + '[controller]\nalgorithm = "simo"\norders = [1, 1]\n'),
        ["sim", "run", "{file}"],
        ["[controller] orders", "repeats"],
    ),
    ("record-decimation-0", None, ["record", "--port", "/nonexistent-port", "--decimation", "0"], ["--decimation"]),
    ("record-seconds-negative", None, ["record", "--port", "/nonexistent-port", "--seconds", "-1"], ["--seconds"]),
    (
        "logs-convert-not-a-log",
        text_file("\x01\x02 not a log at all" * 50, "x.avclog"),
        ["logs", "convert", "{file}"],
        ["no intact record"],
    ),
    (
        "model-update-truncated",
        truncated(frf_arrays),
        ["model", "update", "{file}", "--out", "/tmp/never-written.json"],
        ["not a readable npz"],
    ),
    ("sim-deep-nesting", text_file("x = " + "[" * 5000), ["sim", "run", "{file}"], ["not valid TOML"]),
    (
        "sim-orders-with-the-gearbox-at-rest",
        text_file(STEADY.replace("rpm = 3000", "rpm = 0") + '[controller]\nalgorithm = "simo"\norders = [1]\n'),
        ["sim", "run", "{file}"],
        ["[controller] orders", "at rest"],
    ),
    (
        "sim-rpm-and-a-profile",
        text_file(STEADY.replace("rpm = 3000", 'rpm = 3000\nrpm_profile = "runup"')),
        ["sim", "run", "{file}"],
        ["rpm_profile", "not both"],
    ),
    (
        "sim-orders-above-nyquist",
        text_file(STEADY + '[controller]\nalgorithm = "simo"\norders = [100]\n'),
        ["sim", "run", "{file}"],
        ["[controller] orders", "above 0.45 fs"],
    ),
    (
        "sim-fault-after-the-end",
        text_file(STEADY + '[faults]\nsensors = [{name = "MPF1", kind = "stuck-low", at_s = 500}]\n'),
        ["sim", "run", "{file}"],
        ["at_s", "after the run's end"],
    ),
    ("sim-empty-file", text_file(""), ["sim", "run", "{file}"], ["sets nothing"]),
    (
        "plant-without-candidates",
        demo_model(without_candidates),
        ["plant", "export", "/tmp/never-written.npz", "--plant", "{file}"],
        ["no candidate points"],
    ),
    (
        "plant-with-zero-mode-shapes",
        demo_model(zero_shapes),
        ["plant", "export", "/tmp/never-written.npz", "--plant", "{file}"],
        ["all zero"],
    ),
    (
        "plant-with-absurd-mode-shapes",
        demo_model(scaled("modes", "shapes", 1e6)),
        ["force-requirement", "--plant", "{file}"],
        ["modes.shapes", "at most 1000 1/sqrt(kg)"],
    ),
    (
        "plant-with-a-50-MHz-mode",
        demo_model(scaled("modes", "freqs_hz", 1e4)),
        ["force-requirement", "--plant", "{file}"],
        ["modes.freqs_hz", "up to 1e+06 Hz"],
    ),
    (
        "plant-with-absurd-mesh-force-shares",
        demo_model(scaled("gears", "bearing_load", 1e30)),
        ["force-requirement", "--plant", "{file}"],
        ["bearing_load", "at most 100"],
    ),
    (
        "place-unknown-clutch-candidate",
        changed(frf_arrays),
        ["place", "single", "{file}", "--clutch-candidates", "NOPE"],
        ["--clutch-candidates", "NOPE"],
    ),
    ("force-gear-beyond-the-model", None, ["force-requirement", "--gear", "8"], ["--gear 8", "gears 1 .. 7"]),
    ("force-unknown-point", None, ["force-requirement", "--points", "NOPE"], ["--points", "NOPE"]),
    ("force-zero-torque", None, ["force-requirement", "--torque", "0"], ["--torque", "outside 1 .. 5000"]),
    ("model-measure-empty-band", None, ["model", "measure", "--band", "0", "0"], ["--band", "lower edge"]),
    (
        "model-update-unknown-kind",
        measurement(kind="banana"),
        ["model", "update", "{file}", "--out", "/tmp/never-written.json"],
        ["'kind'", "banana"],
    ),
    (
        "model-update-real-receptance",
        measurement(H=np.ones((50, 3, 1))),
        ["model", "update", "{file}", "--out", "/tmp/never-written.json"],
        ["'H'", "complex"],
    ),
    (
        "calibrate-apply-zero-gain",
        json_file(calibration(Gs=0.0), "cal.json"),
        ["calibrate", "apply", "{file}", "x.npz"],
        ["Gs = 0"],
    ),
    (
        "calibrate-apply-pole-at-0-hz",
        json_file(calibration(Qa=0.0), "cal.json"),
        ["calibrate", "apply", "{file}", "x.npz"],
        ["Qa = 0", "0 Hz"],
    ),
    (
        "calibrate-mfc-without-accelerometer-sensitivity",
        calibration_run,
        ["calibrate", "mfc", "{file}", "--points", "MPB1", "--out", "/tmp/never-written.json"],
        ["accel_sensitivity_v_per_ms2", "--accel-sensitivity"],
    ),
    (
        "frf-zero-input-channel",
        changed(recording_arrays, actuator_volts=np.zeros((20000, 1))),
        ["frf", "{file}", "--input", "P10"],
        ["P10 is zero"],
    ),
    (
        "config-secondary-is-a-receptance",
        measurement(),
        ["config", "set", "--port", "/nonexistent-port", "bench.toml", "--secondary", "{file}"],
        ["receptance measurement", "V/V"],
    ),
    (
        "config-secondary-all-zero",
        changed(lambda: {"freqs_hz": np.linspace(100, 5000, 10), "H": np.zeros((10, 7, 1), complex)}),
        ["config", "set", "--port", "/nonexistent-port", "bench.toml", "--secondary", "{file}"],
        ["every path is zero"],
    ),
    (
        "config-section-as-array-of-tables",
        text_file("[[board]]\nfs_hz = 20000\n", "array.toml"),
        ["config", "check", "{file}"],
        ["[[board]] repeats a section: write [board] once"],
    ),
    (
        "config-key-above-every-section",
        text_file("bus_pipeline = true\n[board]\nfs_hz = 20000\n", "top.toml"),
        ["config", "check", "{file}"],
        ["bus_pipeline stands before any [section]", "put it under [board]"],
    ),
    (
        "scenario-key-above-every-section",
        text_file("bus_pipeline = true\n[plant]\nfs_hz = 20000\n", "top.toml"),
        ["sim", "run", "{file}", "--out", "out"],
        ["bus_pipeline stands before any [section]", "put it under [plant]"],
    ),
    (
        "config-rate-the-timer-cannot-make",
        text_file("[board]\nfs_hz = 85000\n", "rate.toml"),
        ["config", "check", "{file}"],
        ["[board] fs_hz", "24 MHz / n only"],
    ),
    (
        "config-secondary-beyond-float32",
        changed(lambda: {"freqs_hz": np.linspace(100, 5000, 10), "H": np.full((10, 7, 1), 1e39, complex)}),
        ["config", "set", "--port", "/nonexistent-port", "bench.toml", "--secondary", "{file}"],
        ["key 'H'", "float32"],
    ),
    (
        "config-secondary-underflows-float32",
        changed(lambda: {"freqs_hz": np.linspace(100, 5000, 10), "H": np.full((10, 7, 1), 1e-50, complex)}),
        ["config", "set", "--port", "/nonexistent-port", "bench.toml", "--secondary", "{file}"],
        ["key 'H'", "float32"],
    ),
    (
        "config-secondary-one-point-above-0-hz",
        changed(lambda: {"freqs_hz": np.array([0.0, 3000.0]), "H": np.ones((2, 7, 1), complex)}),
        ["config", "set", "--port", "/nonexistent-port", "bench.toml", "--secondary", "{file}"],
        ["key 'freqs_hz'", "two frequencies above 0 Hz"],
    ),
    ("conditioning-zero-length", None, ["design", "conditioning", "--length-m", "0"], ["length-m", "expected"]),
    ("campaign-gear-beyond-the-model", None, ["calibrate", "campaign", "--gears", "8"], ["--gears 8", "gears 1 .. 7"]),
    ("bench-link-rate-0", None, ["bench", "link", "--rates", "0"], ["--rates", "outside"]),
    ("bench-link-rate-not-made", None, ["bench", "link", "--rates", "33333"], ["--rates 33333 Hz", "24 MHz / n"]),
    (
        "calibrate-apply-malformed",
        text_file(json.dumps({"params": {"Gs": "big"}}), "cal.json"),
        ["calibrate", "apply", "{file}", "x.npz"],
        ["'Gs'", "finite number"],
    ),
]


@pytest.mark.parametrize(("name", "make", "args", "words"), CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_clear_line_with_status_2(tmp_path: Path, name, make, args, words) -> None:
    file = make(tmp_path) if make is not None else None
    argv = [a.replace("{file}", str(file)) if file is not None else a for a in args]
    result = avc(*argv)
    assert result.returncode == 2, (name, result.returncode, result.stderr[-2000:])
    assert "Traceback" not in result.stderr and "internal error" not in result.stderr, result.stderr
    # argparse puts its usage above its one error line; everything else is the line alone.
    lines = [line for line in result.stderr.splitlines() if line.startswith("avc") and "error:" in line]
    assert len(lines) == 1 and result.stderr.rstrip().endswith(lines[0]), result.stderr
    for word in words:
        assert word in lines[0], lines[0]
    # A bad file is named; a bad option value names the option instead.
    if file is not None and "{file}" in " ".join(args) and "band" not in name:
        assert str(file) in lines[0], lines[0]
