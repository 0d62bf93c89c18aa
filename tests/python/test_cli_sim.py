"""The `avc` front door on the simulator: the demo, scenario runs and their reports, and
scenario files that must be refused with a message a user can act on."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest


def avc(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, check=False)


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("demo")
    result = avc("demo", "--json", "--out", str(out))
    assert result.returncode == 0, result.stderr
    return {"out": out, "printed": json.loads(result.stdout)}


def test_demo_writes_the_report_folder(demo) -> None:
    out: Path = demo["out"]
    results = json.loads((out / "results.json").read_text())
    assert results["fs_hz"] == 20000.0
    names = [c["name"] for c in results["cases"]]
    for wanted in (
        "SIMO equal weights",
        "SIMO path weights",
        "switched 1 ms",
        "switched 0.1 s",
        "mixed clutch case",
        "mixed transverse case",
        "projected MPB4 -> MPF1",
        "SIMO all four tones",
        "two actuators P5 + P4",
    ):
        assert wanted in names
    for case in results["cases"]:
        assert {"name", "algorithm", "frequencies_hz", "points", "convergence_s", "multiplications_per_sample"} <= set(
            case
        )
        assert set(case["points"]) == {"MPF1", "MPF2", "MPF3", "MPB1", "MPB2", "MPB3", "MPB4"}
        for plot in case["plots"]:
            assert (out / plot).stat().st_size > 10000
    assert (out / "change.png").is_file() and "MPB4" in (out / "summary.html").read_text()
    assert "dB re 1 um/s^2" in (out / "summary.txt").read_text()


def test_demo_simo_cases_with_exact_paths_sit_at_their_optimum(demo) -> None:
    for case in demo["printed"]["cases"]:
        if case["algorithm"] != "simo":
            continue
        for name, p in case["points"].items():
            assert abs(p["after_db"] - p["optimum_db"]) < 0.5, (case["name"], name)
        assert case["convergence_s"] is not None


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return path


SHORT = """
[run]
duration_s = 1.2
control_on_s = 0.3
[excitation]
tones_hz = [2500]
[controller]
algorithm = "simo"
harmonics_hz = [2500]
tau_s = 0.05
"""


def test_sim_run_writes_results_series_and_plots(tmp_path) -> None:
    out = tmp_path / "report"
    result = avc("sim", "run", str(write(tmp_path, SHORT)), "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    results = json.loads(result.stdout)
    assert results["fs_hz"] == 20000.0 and results["bus_pipeline"] is False  # the board setting it ran with
    case = results["cases"][0]
    assert case["frequencies_hz"] == [2500.0]
    # The run reduced the level where the optimum says it can.
    total_before = sum(10 ** (p["before_db"] / 10) for p in case["points"].values())
    total_after = sum(10 ** (p["after_db"] / 10) for p in case["points"].values())
    assert total_after < total_before
    series = np.load(out / "timeseries.npz")
    n = int(1.2 * 20000)
    assert series["fs_hz"] == 20000.0 and float(series["control_on_s"]) == 0.3
    assert series["sensor_volts"].shape == (n, 7) and series["actuator_volts"].shape == (n, 1)
    assert list(series["sensor_names"]) == ["MPF1", "MPF2", "MPF3", "MPB1", "MPB2", "MPB3", "MPB4"]
    assert abs(float(np.mean(series["sensor_volts"]))) < 0.01  # bias removed
    assert (out / "summary.html").is_file() and (out / "change.png").is_file()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (SHORT.replace("tau_s = 0.05", "tau_s = 0.05\nspeed = 3"), ["[controller] speed", "unknown key", "allowed"]),
        (SHORT + "\n[gearbox]\nx = 1\n", ["unknown section [gearbox]", "allowed"]),
        (SHORT.replace("duration_s = 1.2", 'duration_s = "long"'), ["[run] duration_s", "expected"]),
        (SHORT.replace("duration_s = 1.2", "duration_s = -1"), ["[run] duration_s", "0.001 .. 600 s", "got -1"]),
        (SHORT.replace("harmonics_hz = [2500]", "harmonics_hz = [9500]"), ["[controller] harmonics_hz", "0.45 fs"]),
        (SHORT.replace('algorithm = "simo"', 'algorithm = "fast"'), ["[controller] algorithm", "one of 'siso'"]),
        (SHORT.replace("tau_s = 0.05", "tau_s = -0.1"), ["[controller] tau_s", "0 .. 3600 s", "got -0.1"]),
        (SHORT + '\n[sensors]\nnames = ["MPF1", "MPX9"]\n', ["[sensors] names", "'MPX9' is not one of"]),
        ('[plant]\nfile = " "\n' + SHORT, ["[plant] file", "is empty"]),
        ('[plant]\nfile = "coupled"\n' + SHORT, ["[plant] file", "the shipped ones: demo, coupled-demo"]),
        (
            SHORT + '\n[faults]\nsensors = [{name = "MPF1", kind = "melted", at_s = 0.5}]\n',
            ["[faults] sensors", "item 0: kind", "stuck-low"],
        ),
        (
            SHORT + '\n[faults]\nsensors = [{name = "MPF1", kind = "stuck-low", at_s = 0.5}, '
            '{name = "MPF1", kind = "stuck-high", at_s = 0.8}]\n',
            ["[faults] sensors[1].name", "MPF1 already has a fault"],
        ),
        (
            SHORT.replace('algorithm = "simo"', 'algorithm = "projected"\nprojected_virtual = "MPF1"'),
            ["[controller] projected_measured", "needs projected_measured and projected_virtual"],
        ),
        (
            SHORT + '\n[faults]\nactuators_dead = [{name = "P10", at_s = 0.5}, {name = "P10", at_s = 0.8}]\n',
            ["[faults] actuators_dead[1].name", "P10 is already dead"],
        ),
    ],
)
def test_bad_scenarios_name_the_file_the_key_and_what_is_allowed(tmp_path, text, expected) -> None:
    path = write(tmp_path, text)
    result = avc("sim", "run", str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2, result.stdout + result.stderr
    assert str(path) in result.stderr
    for part in expected:
        assert part in result.stderr, result.stderr
    assert not (tmp_path / "out" / "timeseries.npz").exists()  # nothing ran


def test_shipped_examples_all_load() -> None:
    from avc.scenario import EXAMPLES, load

    names = sorted(p.stem for p in EXAMPLES.glob("*.toml"))
    assert {"steady_state", "runup", "rig_tones", "fault_stuck_sensor", "fault_phase_error", "projected_error"} <= set(
        names
    )
    for name in names:
        assert load(name).scenario.duration_s > 0


def test_fault_example_trips_the_guard_and_the_report_says_the_output_is_off(tmp_path) -> None:
    result = avc("sim", "run", "fault_phase_error", "--out", str(tmp_path), "--json")
    assert result.returncode == 0, result.stderr
    case = json.loads(result.stdout)["cases"][0]
    assert case["final_state"] == 4  # FAULTED
    series = np.load(tmp_path / "timeseries.npz")
    fs = float(series["fs_hz"])
    first = int(np.flatnonzero(series["state"] == 4)[0])
    assert case["faulted_at_s"] == pytest.approx(first / fs, abs=1e-4)
    # From the fault on the amplifier sits at 0 V, V_DC (60 V) below the operating point:
    # the report says so rather than calling it the controller's drive at the limit.
    assert np.all(series["actuator_volts"][first:] == -60.0)
    assert case["notes"][0].startswith(f"the controller faulted at {first / fs:.3f} s (divergence) and shut")
    assert case["drive_run"]["P4"]["peak_v"] < 60.0


def test_a_failed_sensor_is_marked_not_reported_as_a_reduction(tmp_path) -> None:
    result = avc("sim", "run", "fault_stuck_sensor", "--out", str(tmp_path), "--json")
    assert result.returncode == 0, result.stderr
    case = json.loads(result.stdout)["cases"][0]
    failed = {name: p["failed"] for name, p in case["points"].items() if "failed" in p}
    assert failed == {"MPB2": {"kind": "stuck-low", "at_s": 1.3}}  # the example's [faults]
    assert any(note.startswith("MPB2 failed (stuck-low) at 1.3 s") for note in case["notes"])
    assert "MPB2 (failed)" in (tmp_path / "summary.html").read_text()
    # SIMO with exact paths settles at the least-squares optimum of the sensors it still
    # has: the optimum must leave the failed one out (with it MPF2 sat 5.5 dB below it).
    for name, p in case["points"].items():
        if name != "MPB2":
            assert abs(p["after_db"] - p["optimum_db"]) < 0.5, name


def test_sensors_the_adc_reads_at_its_rails_are_marked_clipped(tmp_path) -> None:
    # A tone 50 times the default force: before control the sensors read bias + primary,
    # so a point clips exactly where its disturbance leaves the ADC's 0-2.5 V.
    text = SHORT.replace("tones_hz = [2500]", "tones_hz = [2500]\ntone_force_n = 150.0")
    out = tmp_path / "out"
    result = avc("sim", "run", str(write(tmp_path, text)), "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    case = json.loads(result.stdout)["cases"][0]
    series = np.load(out / "timeseries.npz")
    fs = float(series["fs_hz"])
    start, stop = (int(round(t * fs)) for t in case["before_window_s"])
    primary = series["primary_volts"][start:stop]
    lsb = 2.5 / 4096
    low, high = -1.65, 2.5 - 1.65  # the rails around the 1.65 V bias
    clipped = {name for name, p in case["points"].items() if p.get("clipped")}
    expected, unsure = set(), set()
    for i, name in enumerate(series["sensor_names"]):
        margin = max(float(primary[:, i].max()) - high, low - float(primary[:, i].min()))
        if abs(margin) < 3 * lsb:
            unsure.add(str(name))
        elif margin > 0:
            expected.add(str(name))
    assert expected and len(expected) < len(series["sensor_names"])  # the case tells both kinds apart
    assert clipped - unsure == expected - unsure
    assert sum("at the ADC's rails" in note for note in case["notes"]) == len(clipped)


def test_plant_show_and_export(tmp_path) -> None:
    result = avc("plant", "show", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "142 modes" in result.stdout and (tmp_path / "secondary_paths.png").is_file()
    result = avc("plant", "export", str(tmp_path / "frf.npz"))
    assert result.returncode == 0, result.stderr
    data = np.load(tmp_path / "frf.npz")
    assert data["secondary"].shape == (data["freqs_hz"].size, data["point_names"].size, data["candidate_names"].size)
    assert np.iscomplexobj(data["secondary"]) and "P10" in list(data["candidate_names"])
    # The shipped coupled model by name (its primary path from the mesh points); a name
    # that is neither a file nor a shipped model is refused with the names.
    result = avc("plant", "export", str(tmp_path / "coupled.npz"), "--plant", "coupled-demo", "--fs", "10000")
    assert result.returncode == 0, result.stderr
    coupled = np.load(tmp_path / "coupled.npz")
    assert coupled["primary"].shape[1] == data["primary"].shape[1] and np.abs(coupled["primary"]).max() > 0
    result = avc("plant", "export", str(tmp_path / "x.npz"), "--plant", "coupled")
    assert result.returncode == 2 and "the shipped ones: demo, coupled-demo, housing-demo" in result.stderr


RUNUP = """
[run]
duration_s = 8.0
control_on_s = 0.5
[excitation]
gear = 3
rpm_profile = [[0, 0], [1, 0], [6, 4000], [8, 4000]]
torque_nm = 150
[controller]
algorithm = "simo"
orders = [1, 2]
tau_s = 0.05
"""


def test_a_run_up_with_rpm_tracking_ends_at_the_optimum_without_a_false_fault(tmp_path) -> None:
    result = avc("sim", "run", str(write(tmp_path, RUNUP)), "--out", str(tmp_path / "out"), "--json")
    assert result.returncode == 0, result.stderr
    case = json.loads(result.stdout)["cases"][0]
    assert case["final_state"] == 2  # still running: the guard re-took its reference as the speed rose
    assert case["frequencies_hz"] == pytest.approx([4000 / 60 * 23, 2 * 4000 / 60 * 23])
    for name, p in case["points"].items():
        assert abs(p["after_db"] - p["optimum_db"]) < 0.5, name


ORDERS = ("gear_mesh_order_1", "gear_mesh_order_2")


def test_a_run_up_reports_order_tracks_against_its_open_loop_twin_and_a_campbell_diagram(tmp_path) -> None:
    out = tmp_path / "report"
    result = avc("sim", "run", str(write(tmp_path, RUNUP)), "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    case = json.loads(result.stdout)["cases"][0]
    assert case["speed_changes"] and "open-loop twin" in case["before_source"]
    assert case["before_window_s"] == case["evaluation_window_s"]  # the twin, same window
    for plot in ("scenario-spectra.png", "scenario-order-tracks.png", "scenario-campbell.png"):
        assert plot in case["plots"] and (out / plot).stat().st_size > 20000, plot
    assert "scenario-convergence.png" not in case["plots"]
    table = np.genfromtxt(out / "scenario-order-tracks.csv", delimiter=",", names=True)
    # The hold at 4000 rpm: the order tracks (Hann blocks along each order's phase) and the
    # table (rectangular demodulation at the fixed frequencies) are two estimates of one level.
    t0, t1 = case["evaluation_window_s"]
    hold = (table["time_s"] > t0) & (table["time_s"] < t1)
    assert hold.sum() >= 3

    def power_sum(point: str, which: str) -> float:
        power = [np.mean(10 ** (table[f"{point}_{order}_{which}_dB"][hold] / 10)) for order in ORDERS]
        return float(10 * np.log10(np.sum(power)))

    for point, levels in case["points"].items():
        assert abs(power_sum(point, "uncontrolled") - levels["before_db"]) < 0.5, point
        assert abs(power_sum(point, "controlled") - levels["after_db"]) < 1.0, point
    for k, order in enumerate(ORDERS):
        np.testing.assert_allclose(table[f"{order}_Hz"][hold], (k + 1) * 4000.0 / 60 * 23, rtol=1e-3)
    html = (out / "summary.html").read_text()
    for part in ("optimum: the level at each point", "Before: ", "open-loop twin", "<summary>configuration",
                 "V below the 60 V limit", "flattop"):  # fmt: skip
        assert part in html, part


def test_a_run_without_controller_reports_its_spectra_and_no_empty_change_plot(tmp_path) -> None:
    out = tmp_path / "report"
    text = "[run]\nduration_s = 1.0\ncontrol_on_s = 0.0\n[excitation]\ntones_hz = [2500]\n"
    result = avc("sim", "run", str(write(tmp_path, text)), "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert not (out / "change.png").exists()
    assert (out / "spectra.png").stat().st_size > 20000
    assert "No controller ran" in (out / "summary.html").read_text()


COAST_DOWN = """
[run]
duration_s = 3.0
control_on_s = 0.2
[excitation]
gear = 3
torque_nm = 100
rpm_profile = [[0.0, 5000.0], [3.0, 1000.0]]
[controller]
algorithm = "simo"
orders = [1]
tau_s = 0.05
"""


def test_a_coast_down_is_judged_after_control_has_settled_and_gets_its_campbell_diagram(tmp_path) -> None:
    out = tmp_path / "report"
    result = avc("sim", "run", str(write(tmp_path, COAST_DOWN)), "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    case = json.loads(result.stdout)["cases"][0]
    # Never before control started plus five time constants.
    assert case["evaluation_window_s"][0] >= 0.2 + 5 * 0.05 - 1e-9
    low, high = case["window_rpm"]
    assert 1000.0 < low < high < 5000.0
    assert "scenario-campbell.png" in case["plots"]
    assert set(case["drive_run"]["P10"]) == {"peak_v", "seconds_at_limit"}
    assert case["drive_run"]["P10"]["peak_v"] >= case["drive"]["P10"]["peak_v"]


def test_orders_at_a_steady_speed_report_a_convergence_time_not_order_tracks(tmp_path) -> None:
    # 6522 1/min: the 23-tooth mesh at 2500 Hz, where one actuator at P4 reduces the sum well.
    text = COAST_DOWN.replace("rpm_profile = [[0.0, 5000.0], [3.0, 1000.0]]", "rpm = 6522")
    text += '[actuators]\npositions = ["P4"]\n'
    out = tmp_path / "report"
    result = avc("sim", "run", str(write(tmp_path, text)), "--out", str(out), "--json")
    assert result.returncode == 0, result.stderr
    case = json.loads(result.stdout)["cases"][0]
    assert not case["speed_changes"] and case["before_source"] == "this run before control started"
    assert case["convergence_s"] is not None and 0.0 < case["convergence_s"] < 1.0
    assert "scenario-convergence.png" in case["plots"] and "scenario-order-tracks.png" not in case["plots"]
    # A folder used again holds the new report only.
    (out / "old-campbell.png").write_bytes(b"x")
    assert avc("sim", "run", str(write(tmp_path, text)), "--out", str(out)).returncode == 0
    assert not (out / "old-campbell.png").exists()


PROJECTED = """
[run]
duration_s = 1.5
control_on_s = 0.3
[actuators]
positions = ["P4"]
[excitation]
tones_hz = [2500]
[controller]
algorithm = "projected"
harmonics_hz = [2500]
projected_measured = "MPB4"
projected_virtual = "MPF1"
tau_s = 0.05
"""


def test_projected_error_measures_its_transmissibility_open_loop_and_reaches_the_optimum(tmp_path) -> None:
    result = avc("sim", "run", str(write(tmp_path, PROJECTED)), "--out", str(tmp_path / "out"), "--json")
    assert result.returncode == 0, result.stderr
    results = json.loads(result.stdout)
    measured = results["transmissibility"]
    assert measured["points"] == 1 and measured["measured_hz"] == [2500.0, 2500.0]
    case = results["cases"][0]
    # One actuator can null one sensor: the least-squares optimum of the virtual sensor alone
    # is (near) silence there, and it fixes the other points' levels. An estimate from a
    # wrong transmissibility would null the wrong combination.
    virtual = case["points"]["MPF1"]
    assert virtual["after_db"] < virtual["before_db"] - 30.0
    for name, p in case["points"].items():
        if name != "MPF1":
            assert abs(p["after_db"] - p["optimum_db"]) < 1.0, name


def run_up(algorithm: str) -> str:
    chosen = (
        'algorithm = "projected"\nprojected_measured = "MPB4"\nprojected_virtual = "MPF1"\n'
        if algorithm == "projected"
        else 'algorithm = "siso"\nsiso_sensor = "MPF1"\n'
    )
    return (
        "[run]\nduration_s = 6.0\ncontrol_on_s = 1.0\n"
        "[excitation]\ngear = 3\nrpm_profile = [[0, 1500], [1, 1500], [6, 2500]]\ntorque_nm = 10\n"
        f"[controller]\norders = [1]\ntau_s = 0.05\n{chosen}"
    )


def test_projected_error_through_a_run_up_does_about_as_well_as_siso_on_the_virtual_sensor(tmp_path) -> None:
    # SISO on the virtual sensor itself is what projected error would do with a perfect
    # transmissibility: the measured one (H1 over the sweep) should come close to it.
    after = {}
    for algorithm in ("projected", "siso"):
        folder = tmp_path / algorithm
        folder.mkdir()
        result = avc("sim", "run", str(write(folder, run_up(algorithm))), "--out", str(folder / "out"), "--json")
        assert result.returncode == 0, result.stderr
        results = json.loads(result.stdout)
        point = results["cases"][0]["points"]["MPF1"]
        after[algorithm] = point["after_db"]
        assert point["after_db"] < point["before_db"] - 4.0, algorithm
        if algorithm == "projected":
            assert results["transmissibility"]["points"] > 10
            assert results["transmissibility"]["coherence_median"] > 0.5
    assert after["projected"] < after["siso"] + 2.0


def test_projected_error_with_a_measured_sensor_dead_from_the_start_is_refused_and_leaves_the_old_report(
    tmp_path,
) -> None:
    out = tmp_path / "out"
    assert avc("sim", "run", str(write(tmp_path, SHORT)), "--out", str(out)).returncode == 0
    assert (out / "timeseries.npz").is_file()
    text = PROJECTED + '[faults]\nsensors = [{name = "MPB4", kind = "stuck-low", at_s = 0.0}]\n'
    path = write(tmp_path, text)
    result = avc("sim", "run", str(path), "--out", str(out))
    assert result.returncode == 2, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.startswith("avc:")]  # not the progress bar
    assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in result.stderr
    assert "[controller] projected_measured: MPB4 fails at 0 s ([faults])" in lines[0]
    # Refused before anything ran: the earlier run's report is left whole, as a refused
    # scenario file leaves it.
    assert (out / "timeseries.npz").is_file() and (out / "results.json").is_file()
    assert json.loads((out / "results.json").read_text())["cases"][0]["algorithm"] == "simo"


def test_a_fault_during_the_recording_leaves_the_transmissibility_of_the_healthy_stretch(tmp_path) -> None:
    # A bench measures on healthy sensors: the recording ends for the table at the first
    # fault of either sensor, and gives the ratio a recording without the fault gives.
    from avc import projected
    from avc.cases import open_loop_twin
    from avc.scenario import load

    (tmp_path / "healthy.toml").write_text(PROJECTED)
    (tmp_path / "faulted.toml").write_text(
        PROJECTED + '[faults]\nsensors = [{name = "MPB4", kind = "stuck-low", at_s = 0.8}]\n'
    )
    healthy = load(str(tmp_path / "healthy.toml")).scenario
    faulted = load(str(tmp_path / "faulted.toml")).scenario
    expected = projected.transmissibility(healthy, open_loop_twin(healthy))
    got = projected.transmissibility(faulted, open_loop_twin(faulted))
    assert got.span_s == (0.1, 0.8)
    assert abs(got.t_vp[0] - expected.t_vp[0]) < 0.01 * abs(expected.t_vp[0])


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        (("tones_hz = [2500]", "tones_hz = [1958]"), "[controller] harmonics_hz: neither MPB4 nor MPF1 carries"),
        (
            ("tau_s = 0.05", 'tau_s = 0.05\n[faults]\nsensors = [{name = "MPF1", kind = "disconnected", at_s = 0.1}]'),
            "[controller] projected_virtual: MPF1 fails at 0.1 s ([faults]): the open-loop run has no healthy",
        ),
    ],
)
def test_a_projected_run_the_recording_cannot_measure_is_refused_in_one_line(tmp_path, change, expected) -> None:
    path = write(tmp_path, PROJECTED.replace(*change))
    result = avc("sim", "run", str(path), "--out", str(tmp_path / "out"), "--json")
    assert result.returncode == 2, result.stdout + result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"avc: error: {path}: {expected}"), result.stderr


def test_a_drifting_structure_warns_that_the_measured_transmissibility_is_an_average(tmp_path) -> None:
    text = PROJECTED + "[drift]\nfrequency_percent = -2.0\n"
    result = avc("sim", "run", str(write(tmp_path, text)), "--out", str(tmp_path / "out"), "--json")
    assert result.returncode == 0, result.stderr
    warning = json.loads(result.stdout)["transmissibility"]["warning"]
    assert "changes by" in warning and "between the open-loop run's halves" in warning
    assert "avc: warning:" in result.stderr
    # Without the drift the halves agree: no warning.
    steady = avc("sim", "run", str(write(tmp_path, PROJECTED)), "--out", str(tmp_path / "out"), "--json")
    assert json.loads(steady.stdout)["transmissibility"]["warning"] is None


def test_a_stronger_tone_beside_the_harmonic_is_not_taken_for_noise(tmp_path) -> None:
    # The rig tones together, the 2936 Hz one 20 dB under the strongest at the sensors: the
    # ratio at each harmonic is the one a recording of that tone alone gives (T does not
    # depend on a tone's force or phase, one factor over the whole force pattern).
    from avc import projected
    from avc.cases import open_loop_twin
    from avc.scenario import load

    def measured(tones: str, harmonics: str) -> projected.Measured:
        text = PROJECTED.replace("duration_s = 1.5", "duration_s = 1.0")
        text = text.replace("tones_hz = [2500]", f"tones_hz = {tones}").replace("harmonics_hz = [2500]", harmonics)
        path = tmp_path / f"s{len(tones)}{len(harmonics)}.toml"
        path.write_text(text)
        scenario = load(str(path)).scenario
        return projected.transmissibility(scenario, open_loop_twin(scenario))

    together = measured("[1958, 2500, 2936, 4056]", "harmonics_hz = [2500, 2936]")
    for i, tone in enumerate((2500, 2936)):
        alone = measured(f"[{tone}]", f"harmonics_hz = [{tone}]")
        assert abs(together.t_vp[i] - alone.t_vp[0]) < 0.02 * abs(alone.t_vp[0]), tone
