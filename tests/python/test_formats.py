"""Files for other tools, read back with those tools' own readers (asammdf, pyuff,
soundfile, scipy.io): a board log and a live recording of the virtual board, with named
sensors in engineering units, drives in amplifier volts, rpm and gear as channels. The
expected values come from the raw codes (the npz conversion) and the settings applied."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from avc.board_config import load
from avc.link import Board
from avc.logs import read_log
from avc.logs.convert import to_npz
from avc.virtual_board import VirtualBoardOptions, serving

NAMES = ["MPF1", "MPF2", "MPF3", "MPB1", "MPB2", "MPB3", "MPB4"]
BENCH = Path(__file__).parents[2] / "examples" / "bench.toml"
# MPB1 (ADC channel 3) as an accelerometer of 10 mV/(m/s^2); the rest stay in volts.
UNITS = (
    BENCH.read_text()
    .replace(
        'sensor_unit = ["V", "V", "V", "V", "V", "V", "V"]', 'sensor_unit = ["V", "V", "V", "m/s^2", "V", "V", "V"]'
    )
    .replace("sensor_v_per_unit = [0, 0, 0, 0, 0, 0, 0]", "sensor_v_per_unit = [0, 0, 0, 0.01, 0, 0, 0]")
)


def avc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def board_log(tmp_path_factory) -> tuple[Path, Path]:
    """A log of the named bench at 3000 1/min in 3rd gear, then 3500 1/min in 4th."""
    folder = tmp_path_factory.mktemp("card")
    cfg = folder / "units.toml"
    cfg.write_text(UNITS.split("[controller]")[0])  # the board's sections only
    with serving(VirtualBoardOptions(log_dir=folder)) as board, Board(board.port) as link:
        link.set_config(load(cfg, link.get_config()), board_only=True)
        link.set_rpm(3000.0, gear=3)
        link.log_start("units.avclog")
        time.sleep(0.5)
        link.set_rpm(3500.0, gear=4)
        time.sleep(0.5)
        link.log_stop()
    return folder / "units.avclog", folder


def _raw(log_path: Path, tmp: Path) -> dict[str, np.ndarray]:
    with np.load(to_npz(read_log(log_path), tmp / "raw.npz")) as z:
        return {k: z[k] for k in ("adc_volts", "dac_volts", "rpm", "gear", "time_s")}


def test_a_log_converts_to_mdf4_with_names_units_and_speed(board_log, tmp_path) -> None:
    from asammdf import MDF

    log, _ = board_log
    out = tmp_path / "run.mf4"
    result = avc("logs", "convert", str(log), "--to", "mf4", "--out", str(out))
    assert result.returncode == 0, result.stderr
    raw = _raw(log, tmp_path)
    with MDF(out) as mdf:
        names = {ch.name for group in mdf.groups for ch in group.channels}
        assert set(NAMES) | {"rpm", "gear", "drive_P10"} <= names
        mpb1, mpf1, rpm = mdf.get("MPB1"), mdf.get("MPF1"), mdf.get("rpm")
        drive = mdf.get("drive_P10")
        gear = mdf.get("gear")
    assert mpb1.unit == "m/s^2" and mpf1.unit == "V" and rpm.unit == "1/min" and drive.unit == "V"
    np.testing.assert_allclose(mpb1.samples, raw["adc_volts"][:, 3] / 0.01, rtol=1e-6)
    np.testing.assert_allclose(mpf1.samples, raw["adc_volts"][:, 0], rtol=1e-6)
    np.testing.assert_allclose(mpb1.timestamps, raw["time_s"], atol=1e-9)
    # The speed the test set, as a channel: 3000 1/min then 3500.
    assert set(np.unique(rpm.samples)) == {3000.0, 3500.0}
    assert set(np.unique(gear.samples)) == {3.0, 4.0}
    # The drive in volts at the amplifier output: DAC volts times the default 45 V/V.
    np.testing.assert_allclose(drive.samples, raw["dac_volts"][:, 0] * 45.0, rtol=1e-6)
    # The name asked for is the name written (asammdf itself would write RUN.MF4 as RUN.mf4).
    upper = tmp_path / "RUN.MF4"
    assert avc("logs", "convert", str(log), "--to", "mf4", "--out", str(upper)).returncode == 0
    assert upper.name in {p.name for p in tmp_path.iterdir()} and "RUN.mf4" not in {p.name for p in tmp_path.iterdir()}
    with MDF(upper) as mdf:
        assert mdf.get("MPB1").unit == "m/s^2"


def test_a_log_converts_to_uff58_wav_and_mat_read_by_their_own_readers(board_log, tmp_path) -> None:
    import pyuff
    import soundfile
    from scipy.io import loadmat

    log, _ = board_log
    raw = _raw(log, tmp_path)
    for kind in ("uff", "wav", "mat"):
        result = avc("logs", "convert", str(log), "--to", kind, "--out", str(tmp_path / f"run.{kind}"))
        assert result.returncode == 0, (kind, result.stderr)
    # A folder that is not there, or a name that is not the format's, is refused before anything is written.
    missing = avc("logs", "convert", str(log), "--to", "wav", "--out", str(tmp_path / "nodir" / "x.wav"))
    assert missing.returncode == 2 and "does not exist" in missing.stderr
    other = avc("logs", "convert", str(log), "--to", "mf4", "--out", str(tmp_path / "x.wav"))
    assert other.returncode == 2 and "--to mf4" in other.stderr and not (tmp_path / "x.mf4").exists()
    sets = pyuff.UFF(str(tmp_path / "run.uff")).read_sets()
    by_name = {s["id1"]: s for s in sets}
    assert all(s["type"] == 58 and s["func_type"] == 1 for s in sets)
    assert by_name["MPB1"]["ordinate_axis_units_lab"] == "m/s^2"
    # The universal file's own data types: 12 acceleration, 19 rpm, 0 (unknown) for volts.
    assert by_name["MPB1"]["ordinate_spec_data_type"] == 12 and by_name["rpm"]["ordinate_spec_data_type"] == 19
    assert by_name["MPF1"]["ordinate_spec_data_type"] == 0
    np.testing.assert_allclose(by_name["MPB1"]["data"], raw["adc_volts"][:, 3] / 0.01, rtol=1e-5)
    np.testing.assert_allclose(np.diff(by_name["MPB1"]["x"]), 1 / 20000.0, rtol=1e-6)
    data, rate = soundfile.read(str(tmp_path / "run.wav"))
    assert rate == 20000 and data.shape[0] == raw["adc_volts"].shape[0]
    assert np.max(np.abs(data)) == pytest.approx(1.0, abs=1e-6)  # one scale: the largest channel at full scale
    # Channel order is the file's: ADC 0-7 then the drives, rpm, gear. Ratios survive the scale.
    np.testing.assert_allclose(data[:, 3] / data[:, 0], (raw["adc_volts"][:, 3] / 0.01) / raw["adc_volts"][:, 0],
                               rtol=1e-4)  # fmt: skip
    mat = loadmat(str(tmp_path / "run.mat"))
    names = [str(np.ravel(n)[0]) for n in np.ravel(mat["channel_names"])]
    units = [str(np.ravel(u)[0]) if np.size(u) else "" for u in np.ravel(mat["units"])]
    assert names[:7] == NAMES and units[3] == "m/s^2"
    np.testing.assert_allclose(mat["data"][:, 3], raw["adc_volts"][:, 3] / 0.01, rtol=1e-6)


def test_a_live_recording_writes_each_format_by_its_extension(board_log, tmp_path) -> None:
    from asammdf import MDF

    _, folder = board_log
    with serving(VirtualBoardOptions(log_dir=folder / "rec")) as board:
        assert avc("config", "set", "--port", board.port, str(_board_only(tmp_path))).returncode == 0
        assert avc("rpm", "--port", board.port, "3000", "--gear", "3").returncode == 0
        out = tmp_path / "live.mf4"
        result = avc("record", "--port", board.port, "--seconds", "0.5", "--out", str(out))
        assert result.returncode == 0, result.stderr
        bad = avc("record", "--port", board.port, "--seconds", "0.5", "--out", str(tmp_path / "live.xlsx"))
    assert bad.returncode == 2 and "live.xlsx" in bad.stderr and ".mf4" in bad.stderr
    nowhere = avc("record", "--port", "/dev/null", "--seconds", "0.5", "--out", str(tmp_path / "nodir" / "r.wav"))
    assert nowhere.returncode == 2 and "does not exist" in nowhere.stderr  # before any port is opened
    with MDF(out) as mdf:
        mpb1 = mdf.get("MPB1")
        assert mpb1.unit == "m/s^2" and mpb1.samples.size == 10000
        assert set(np.unique(mdf.get("rpm").samples)) == {3000.0}
        # 3rd gear mesh at 3000 1/min: 23 x 50 Hz = 1150 Hz is the strongest line in the band.
        x = mpb1.samples - mpb1.samples.mean()
        spectrum = np.abs(np.fft.rfft(x * np.hanning(x.size)))
        f = np.fft.rfftfreq(x.size, 1 / 20000.0)
        band = (f > 800) & (f < 1500)
        assert abs(f[band][np.argmax(spectrum[band])] - 1150.0) <= 2.0


def _board_only(tmp_path: Path) -> Path:
    cfg = tmp_path / "board.toml"
    cfg.write_text(UNITS.split("[controller]")[0])
    return cfg


# ---------------------------------------------------------------- FRFs as universal files


def test_frf_writes_uff58_frfs_and_coherence_that_pyuff_reads(tmp_path) -> None:
    import pyuff

    from avc.identify import save

    freqs = np.geomspace(500.0, 5000.0, 64)  # log-spaced, as avc identify measures
    rng = np.random.default_rng(7)
    h = (rng.normal(size=(64, 3, 2)) + 1j * rng.normal(size=(64, 3, 2))) * 0.1
    save(tmp_path / "id.npz", freqs, h, 20000.0, [0, 1, 2])
    for out in ("f.npz", "f.uff"):
        result = avc("frf", "--stepped", str(tmp_path / "id.npz"), "--out", str(tmp_path / out))
        assert result.returncode == 0, result.stderr
    assert not (tmp_path / "f.uff.npz").exists()
    sets = pyuff.UFF(str(tmp_path / "f.uff")).read_sets()
    frfs = [s for s in sets if s["func_type"] == 4]
    coherences = [s for s in sets if s["func_type"] == 6]
    assert len(frfs) == 3 * 2 and len(coherences) == 3 * 2
    with np.load(tmp_path / "f.npz") as z:
        names, inputs = [str(n) for n in z["point_names"]], [str(n) for n in z["candidate_names"]]
        for s in frfs:
            r, q = names.index(s["rsp_ent_name"].strip()), inputs.index(s["ref_ent_name"].strip())
            # ASCII universal files keep an uneven axis in six digits (4 mHz at 1 kHz).
            np.testing.assert_allclose(s["x"], z["freqs_hz"], rtol=5e-6)
            np.testing.assert_allclose(s["data"], z["H"][:, r, q], rtol=1e-5, atol=1e-9)


def _write_uff(path: Path, freqs, frf, responses, references, ordinate_type: int, unit: str) -> None:
    """A universal file written with pyuff alone (as a modal-test package would)."""
    import pyuff

    sets = []
    for r, rname in enumerate(responses):
        for q, qname in enumerate(references):
            sets.append(
                pyuff.prepare_58(
                    func_type=4,
                    rsp_node=r + 1,
                    rsp_dir=3,
                    ref_node=100 + q,
                    ref_dir=3,
                    rsp_ent_name=rname,
                    ref_ent_name=qname,
                    abscissa_spacing=1,
                    abscissa_spec_data_type=18,
                    abscissa_axis_units_lab="Hz",
                    ordinate_spec_data_type=ordinate_type,
                    ordinate_axis_units_lab=unit,
                    orddenom_spec_data_type=13,
                    orddenom_axis_units_lab="N",
                    z_axis_spec_data_type=0,
                    data=frf[:, r, q],
                    x=freqs,
                    id1="test",
                )  # fmt: skip
            )
    pyuff.UFF(str(path)).write_sets(sets, mode="add")


def test_model_update_reads_a_hammer_tests_accelerances_from_a_universal_file(tmp_path) -> None:
    """The same update from an npz of receptances and from a UFF of accelerances
    (-w^2 x receptance, as impact hammer tests give them)."""
    import json

    meas = tmp_path / "m.npz"
    made = avc("model", "measure", "--inputs", "P10", "--outputs", "MPB1,MPB3", "--band", "400", "1500", "--out",
               str(meas))  # fmt: skip
    assert made.returncode == 0, made.stderr
    with np.load(meas) as z:
        freqs, h = z["freqs_hz"], z["H"]
        outputs, inputs = [str(n) for n in z["point_names"]], [str(n) for n in z["candidate_names"]]
    accelerance = h * (-((2 * np.pi * freqs) ** 2))[:, None, None]
    uff = tmp_path / "hammer.uff"
    _write_uff(uff, freqs, accelerance, outputs, inputs, 12, "m/s^2/N")
    results = []
    for source in (meas, uff):
        out = tmp_path / f"updated_{source.suffix[1:]}.json"
        upd = avc("model", "update", str(source), "--out", str(out), "--json")
        assert upd.returncode == 0, upd.stderr
        results.append({r["mode"]: r["updated"] for r in json.loads(upd.stdout)["identified"]})
    assert results[0].keys() == results[1].keys() and len(results[0]) >= 3
    for mode, zeta in results[0].items():
        assert results[1][mode] == pytest.approx(zeta, rel=1e-3)
    wrong = tmp_path / "volts.uff"
    _write_uff(wrong, freqs, accelerance, outputs, inputs, 0, "V/V")
    refused = avc("model", "update", str(wrong), "--out", str(tmp_path / "x.json"))
    assert refused.returncode == 2 and "over force" in refused.stderr


def test_place_reads_secondary_paths_from_a_universal_file(tmp_path) -> None:
    import json

    from avc_sim.export import export_frf
    from avc_sim.model import load_model

    full = tmp_path / "export.npz"
    # An axis UFF stores exactly (start and step in five digits, as universal files keep them).
    export_frf(load_model(None), full, freqs_hz=np.arange(300.0, 6000.0, 15.0))
    with np.load(full) as z:
        freqs, sec = z["freqs_hz"], z["secondary"]
        points, cands = [str(n) for n in z["point_names"]], [str(n) for n in z["candidate_names"]]
    uff = tmp_path / "paths.uff"
    _write_uff(uff, freqs, sec, points, cands, 0, "V/V")
    singles = [json.loads(avc("place", "single", str(f), "--json").stdout) for f in (full, uff)]
    assert singles[0]["choice"] == singles[1]["choice"]
    for a, b in zip(singles[0]["candidates"], singles[1]["candidates"], strict=True):
        assert a["name"] == b["name"] and a["housing"] == b["housing"]
        for key in ("modal_score", "spatial_hat"):
            assert b[key] == pytest.approx(a[key], rel=1e-4), (a["name"], key)


def test_an_mfc_calibration_turns_a_sensor_into_acceleration_in_an_export(board_log, tmp_path) -> None:
    import json

    from asammdf import MDF

    log, _ = board_log
    params = {"Gs": 0.8, "Lm": 2.0, "Mm": 3.0, "Nm": 1.5, "Pa": 0.7, "Qa": 2.5}
    w0, sensitivity = 2 * np.pi * 1000.0, 0.01
    cal = tmp_path / "mpf2.json"
    cal.write_text(json.dumps({"params": params, "w0_rad_s": w0, "band_hz": [100.0, 8000.0],
                               "sensitivity_v_per_ms2": sensitivity, "fit_error": []}))  # fmt: skip
    out = tmp_path / "cal.mf4"
    result = avc("logs", "convert", str(log), "--to", "mf4", "--out", str(out), "--calibration", f"MPF2={cal}")
    assert result.returncode == 0, result.stderr
    raw = _raw(log, tmp_path)
    with MDF(out) as mdf:
        mpf2, mpf1 = mdf.get("MPF2"), mdf.get("MPF1")
    assert mpf2.unit == "m/s^2" and mpf1.unit == "V"
    # The 3rd gear mesh at 3000 1/min (23 teeth): the calibrated tone is the raw tone times
    # the model Gs (s^3 + Lm s^2 + Mm s + Nm) / (s^2 + Pa s + Qa), s = j f / 1 kHz, over the
    # accelerometer's sensitivity.
    f = 3000.0 / 60 * 23
    s = 1j * f / 1000.0
    model = params["Gs"] * (s**3 + params["Lm"] * s**2 + params["Mm"] * s + params["Nm"])
    model /= s**2 + params["Pa"] * s + params["Qa"]
    first = raw["rpm"] == 3000.0
    t = raw["time_s"][first]
    # Hann-weighted: the model rises with f^3, so the other mesh harmonics leaking into a
    # rectangular window would weigh more after calibration than before.
    carrier = np.exp(-2j * np.pi * f * t) * np.hanning(t.size) / np.hanning(t.size).mean()
    raw_tone = 2 * np.mean(raw["adc_volts"][first, 1] * carrier)
    calibrated_tone = 2 * np.mean(mpf2.samples[first] * carrier)
    assert abs(raw_tone) > 1e-3
    np.testing.assert_allclose(calibrated_tone, raw_tone * model / sensitivity, rtol=0.02)
    for bad, message in [("MPX=" + str(cal), "no sensor 'MPX'"), ("MPF2", "give SENSOR=FILE"),
                         ("MPF2=" + str(tmp_path / "none.json"), "none.json")]:  # fmt: skip
        refused = avc("logs", "convert", str(log), "--to", "mf4", "--out", str(out), "--calibration", bad)
        assert refused.returncode == 2 and message in refused.stderr, refused.stderr
        assert len(refused.stderr.strip().splitlines()) == 1
    for key, value, message in [
        ("fit_error", 5, "fit_error: expected a list"),
        ("band_hz", [12000.0, 50000.0], "lies above the 10000 Hz"),
        ("band_hz", [300.0, 300.0], "is empty"),
        ("params", {**params, "Gs": 1e300}, "no MFC calibration does"),
    ]:
        broken = tmp_path / f"broken-{key}.json"
        broken.write_text(json.dumps({"params": params, "w0_rad_s": w0, "band_hz": [100.0, 8000.0],
                                      "sensitivity_v_per_ms2": sensitivity, "fit_error": [], key: value}))  # fmt: skip
        refused = avc("logs", "convert", str(log), "--to", "mf4", "--out", str(out), "--calibration", f"MPF2={broken}")
        assert refused.returncode == 2 and message in refused.stderr, (key, refused.stderr)
        assert len(refused.stderr.strip().splitlines()) == 1
    # Without --to the format is the one --out names.
    inferred = avc("logs", "convert", str(log), "--out", str(tmp_path / "inferred.mf4"), "--calibration", f"MPF2={cal}")
    assert inferred.returncode == 0 and (tmp_path / "inferred.mf4").is_file(), inferred.stderr
    npz = avc(
        "logs", "convert", str(log), "--to", "npz", "--out", str(tmp_path / "x.npz"), "--calibration", f"MPF2={cal}"
    )
    assert npz.returncode == 2 and "keeps the log's volts" in npz.stderr
