"""Design-chain tools against independent expectations: the conditioning formulas, FRFs
of filters known in closed form, a calibration model with known parameters, the true
damping of a perturbed plant, and the force formula."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from avc.design import calibration, conditioning, eseries, force, frf, model_update
from avc_sim.model import load_model


def avc(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "avc.cli", *args], capture_output=True, text=True, check=False, cwd=cwd, timeout=600
    )


# ---------------------------------------------------------------- conditioning


def test_eseries_values_and_rounding() -> None:
    assert len(eseries.E12) == 12 and len(eseries.E24) == 24 and len(eseries.E96) == 96
    assert eseries.nearest(4.6e-9) == pytest.approx(4.7e-9)
    assert eseries.at_least(594e-12) == pytest.approx(680e-12)
    assert eseries.at_most(1.45e3, "E24") == pytest.approx(1.3e3)
    with pytest.raises(ValueError, match="E48"):
        eseries.nearest(1.0, "E48")


def test_conditioning_follows_the_formulas() -> None:
    spec = conditioning.ConditioningSpec()
    r = conditioning.design(spec)
    q = 14e-3 * 7e-3 * 170e-12 * 30.3e9  # l b d31 Y1
    assert r["charge_per_ppm_pc"] == pytest.approx(q * 1e-6 * 1e12)
    assert r["voltage_sensitivity_mv_per_ppm"] == pytest.approx(q / 11e-9 * 1e-3)
    dv = min(2.5 - 1.65, 1.65)
    assert r["exact"]["Cf"] == pytest.approx(q * 1e-6 / dv)
    assert r["exact"]["Rp"] == pytest.approx(1 / (2 * math.pi * 14.5e3 * 11e-9))
    p = r["parts"]
    mantissa = lambda v: round(v / 10 ** math.floor(math.log10(v)), 2)  # noqa: E731
    for name in ("Rp", "Cf", "Rf", "R2", "C1", "Rg2"):
        assert mantissa(p[name]) in eseries.E12, name
    assert p["Cf"] >= r["exact"]["Cf"]  # rounded up: never clips
    gain = 1 + p["Rg1"] / p["Rg2"]
    assert r["gain"] == pytest.approx(gain)
    swing = q * 1e-6 / p["Cf"] * gain
    assert r["output_swing_v"] == pytest.approx(swing) and swing <= dv
    c = r["corners"]
    assert c["charge_amp_highpass_hz"]["with_parts"] == pytest.approx(1 / (2 * math.pi * p["Rf"] * p["Cf"]))
    assert c["antialias_lowpass_hz"]["with_parts"] == pytest.approx(1 / (2 * math.pi * p["R2"] * p["C1"]))
    assert c["input_lowpass_hz"]["with_parts"] == pytest.approx(1 / (2 * math.pi * p["Rp"] * 11e-9))
    e96 = conditioning.design(replace(spec, series="E96"))
    assert abs(e96["corners"]["charge_amp_highpass_hz"]["moved_percent"]) < abs(
        c["charge_amp_highpass_hz"]["moved_percent"]
    )


def test_conditioning_names_where_the_study_disagrees_with_itself() -> None:
    checks = {c["item"]: c for c in conditioning.design()["study_check"]}
    # 1 / (2 pi 20 MOhm 500 pF) is 15.9 Hz, not the 100 Hz the study states.
    assert (
        "15.9 Hz" in checks["charge amplifier cut-off"]["formulas"] and not checks["charge amplifier cut-off"]["agrees"]
    )
    assert not checks["positive swing"]["agrees"] and not checks["Cf"]["agrees"]
    assert not checks["output swing at dS"]["agrees"] and not checks["anti-alias corner"]["agrees"]
    assert checks["input corner"]["agrees"] and checks["charge per ppm"]["agrees"]


def test_design_conditioning_command(tmp_path: Path) -> None:
    result = avc(
        "design",
        "conditioning",
        "--series",
        "E24",
        "--low-cutoff-hz",
        "50",
        "--json",
        "--plot",
        str(tmp_path / "c.png"),
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["spec"]["series"] == "E24" and data["spec"]["low_cutoff_hz"] == 50.0
    assert (tmp_path / "c.png").stat().st_size > 1000


# ---------------------------------------------------------------- FRF


def test_h1_recovers_a_known_filter_and_h2_over_h1_is_the_coherence() -> None:
    fs = 20000.0
    rng = np.random.default_rng(1)
    b, a = signal.butter(2, [800, 3000], btype="band", fs=fs)
    x = rng.standard_normal(200000)
    y = signal.lfilter(b, a, x)
    noisy = y + 0.02 * rng.standard_normal(x.size)
    est = frf.estimate(x, np.stack([y, noisy], axis=1), fs, segments=32)
    _, exact = signal.freqz(b, a, worN=est.freqs_hz, fs=fs)
    passband = np.abs(exact) > 0.1
    clean_db = 20 * np.log10(np.abs(est.h[passband, 0] / exact[passband]))
    assert np.max(np.abs(clean_db)) < 0.05  # no noise: only the window's leakage
    good = est.coherence[:, 1] > 0.99
    assert good.sum() > 100
    # With noise the random error is sqrt(1 - g^2) / (g sqrt(2 n_segments)): about 0.1 dB here.
    err_db = np.abs(20 * np.log10(np.abs(est.h[good, 1] / exact[good])))
    assert np.median(err_db) < 0.1 and np.percentile(err_db, 99) < 0.5
    h2 = frf.estimate(x, noisy[:, None], fs, segments=32, estimator="h2")
    ratio = est.h[:, 1] / h2.h[:, 0]
    np.testing.assert_allclose(ratio[good].real, est.coherence[good, 1], rtol=1e-6)
    with pytest.raises(ValueError, match="two segments"):
        frf.estimate(x, y[:, None], fs, segments=1)


def test_transmissibility_is_the_ratio_of_the_two_paths() -> None:
    fs = 20000.0
    rng = np.random.default_rng(2)
    force = rng.standard_normal(200000)  # not measured
    b1, a1 = signal.butter(2, 1500, fs=fs)
    b2, a2 = signal.butter(1, 400, btype="high", fs=fs)
    ref, other = signal.lfilter(b1, a1, force), signal.lfilter(b2, a2, force)
    est = frf.estimate(ref, other[:, None], fs, segments=32)  # T = G_pi / G_pp
    _, h1 = signal.freqz(b1, a1, worN=est.freqs_hz, fs=fs)
    _, h2 = signal.freqz(b2, a2, worN=est.freqs_hz, fs=fs)
    band = (est.freqs_hz > 200) & (est.freqs_hz < 4000)
    np.testing.assert_allclose(est.h[band, 0], (h2 / h1)[band], rtol=0.02)


def test_frf_of_a_simulated_noise_run_matches_the_plant(tmp_path: Path) -> None:
    run = avc("sim", "run", "frf_noise", "--out", str(tmp_path / "run"), "--json")
    assert run.returncode == 0, run.stderr
    out = tmp_path / "frf.npz"
    made = avc("frf", str(tmp_path / "run" / "timeseries.npz"), "--input", "P10", "--out", str(out), "--json")
    assert made.returncode == 0, made.stderr
    assert (tmp_path / "frf.png").is_file()
    from avc.board_config import load_table
    from avc.placement.frfset import FrfSet
    from avc_sim.runner import MOUNTING_POINTS, build_plant

    frfset = FrfSet.load(out)  # placement reads it as it reads an export
    freqs, h = load_table(out)  # and so does `avc config set --secondary`
    assert frfset.candidate_names == ("P10",) and h.shape == (freqs.size, 7, 1)
    exact = build_plant(load_model(None), 20000.0, MOUNTING_POINTS, ("P10",)).secondary(freqs)
    with np.load(out) as z:
        coh = z["coherence"][z["freqs_hz"] > 0]  # the table leaves out 0 Hz
    band = (coh > 0.95) & (freqs[:, None, None] > 300) & (freqs[:, None, None] < 8000)
    err = np.abs(20 * np.log10(np.abs(h[band] / exact[band])))
    assert np.median(err) < 0.3


# ---------------------------------------------------------------- calibration


def test_calibration_fit_recovers_known_parameters() -> None:
    true = np.array([0.5, 3.0, 4.0, 2.0, 1.5, 3.0])
    w0 = 2 * np.pi * 1000
    f = np.linspace(300, 5000, 400)
    rng = np.random.default_rng(0)
    h = calibration.model_response(true, f, w0) * (
        1 + 0.01 * (rng.standard_normal(f.size) + 1j * rng.standard_normal(f.size))
    )
    theta, stages = calibration.fit(f, h, w0=w0)
    np.testing.assert_allclose(theta, true, rtol=0.02)
    # SK re-weighting improves on Levy's equation-error solution.
    err = lambda t: np.abs(calibration.model_response(t, f, w0) / calibration.model_response(true, f, w0) - 1).max()  # noqa: E731
    assert err(stages["sk"]) <= err(stages["levy"])


def assert_mesh_lines_match_the_accelerometer(cal) -> None:  # noqa: ANN001
    """A steady run no calibration has seen (1st gear at 3000 rpm: GMF 600 Hz and its
    harmonics): the calibrated MFC's mesh lines within 1 dB of the accelerometer's."""
    from avc_sim.calibration import Accelerometer, campaign_run

    model = load_model(None)
    steady = campaign_run(model, ("MPB1", "MPF2"), 1, 150.0, 3.0, rpm=(3000.0, 3000.0), seed=77)
    acc_ref = steady["acc"] / Accelerometer().sensitivity_v_per_ms2
    acc_mfc = calibration.apply(cal, steady["mfc"], 20000.0)
    t = np.arange(acc_ref.shape[0]) / 20000.0
    gmf = 3000.0 / 60.0 * model.gears.pinion_teeth[0]
    for h in (1, 2, 3):
        e = np.exp(-2j * np.pi * h * gmf * t)[:, None]
        ratio_db = 20 * np.log10(np.abs((acc_mfc * e).mean(0)) / np.abs((acc_ref * e).mean(0)))
        print(f"\nGMF harmonic {h} ({h * gmf:.0f} Hz): calibrated MFC - accelerometer = {ratio_db.round(3)} dB")
        assert np.all(np.abs(ratio_db) < 1.0), (h, ratio_db)


def test_calibrated_mfc_reproduces_the_mesh_lines_of_the_accelerometer(tmp_path: Path) -> None:
    from avc_sim.calibration import write_campaign

    runs = write_campaign(
        tmp_path / "camp", points=("MPB1", "MPF2"), gears=(1, 3), torques=(100.0,), seconds=6.0, progress=False
    )
    cal = calibration.calibrate(runs, ["MPB1", "MPF2"])
    assert max(e["rms_db"] for e in cal.fit_error) < 1.0
    assert_mesh_lines_match_the_accelerometer(cal)
    cal.save(tmp_path / "cal.json")
    applied = avc("calibrate", "apply", str(tmp_path / "cal.json"), str(runs[0]), "--json")
    assert applied.returncode == 0, applied.stderr
    assert set(json.loads(applied.stdout)["rms_db_re_1um_s2"]) == {"MPB1", "MPF2"}


def test_a_low_coherence_calibration_keeps_to_the_band_it_fitted(tmp_path: Path) -> None:
    # White noise at 2 % of the MFC's RMS on the MFC channels: the coherence falls below
    # 0.9 at the top of the requested 100-8000 Hz. The calibration must store and report
    # the band it used (its edges: the coherent frequencies, by scipy.signal.coherence on
    # the same segments), warn, and refuse to be applied beyond it unless asked.
    from scipy import signal

    from avc_sim.calibration import write_campaign

    runs = write_campaign(
        tmp_path / "camp", points=("MPB1", "MPF2"), gears=(1, 3), torques=(100.0,), seconds=6.0, progress=False
    )
    rng = np.random.default_rng(5)
    coherent = []
    for run in runs:
        with np.load(run) as z:
            data = dict(z)
        v = data["sensor_volts"].astype(float)
        data["sensor_volts"] = (v + 0.02 * v.std(axis=0) * rng.standard_normal(v.shape)).astype(np.float32)
        np.savez(run, **data)
        nperseg = 2 * (v.shape[0] // 33)
        for k in range(v.shape[1]):
            f, coh = signal.coherence(
                data["sensor_volts"][:, k].astype(float), data["accel_volts"][:, k].astype(float), fs=20000.0,
                nperseg=nperseg,
            )  # fmt: skip
            coherent.append(f[(f >= 100.0) & (f <= 8000.0) & (coh >= 0.9)])
    edges = (min(c.min() for c in coherent), max(c.max() for c in coherent))
    assert edges[1] < 7000.0  # the case: the top of the band is lost
    out = tmp_path / "cal.json"
    fitted = avc(
        "calibrate", "mfc", *map(str, runs), "--band", "100", "8000", "--out", str(out), "--json",
        "--plot", str(tmp_path / "cal.png"),
    )  # fmt: skip
    assert fitted.returncode == 0, fitted.stderr
    report = json.loads(fitted.stdout)
    print(f"\nrequested 100-8000 Hz, fitted {report['band_hz'][0]:.0f}-{report['band_hz'][1]:.0f} Hz")
    assert report["band_hz"] == pytest.approx(edges)
    assert report["requested_band_hz"] == [100.0, 8000.0]
    assert "fitted only" in fitted.stderr and "fitted only" in report["warnings"][0]
    assert calibration.Calibration.load(out).band_hz == pytest.approx(edges)
    refused = avc("calibrate", "apply", str(out), str(runs[0]), "--band", "100", "8000")
    assert refused.returncode == 2 and "--extrapolate" in refused.stderr, refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1
    asked = avc("calibrate", "apply", str(out), str(runs[0]), "--band", "100", "8000", "--extrapolate", "--json")
    assert asked.returncode == 0, asked.stderr
    assert json.loads(asked.stdout)["band_hz"] == [100.0, 8000.0]


def test_separately_recorded_runs_calibrate_the_mfc_level(tmp_path: Path) -> None:
    # The MFC at 20 kHz and the accelerometer apart at 25.6 kHz, the same run-ups (gears 1
    # and 3): the order-tracked magnitude ratio, fitted with the minimum-phase model, must
    # match the simulator's true ratio (accelerometer response over MFC chain, known in
    # closed form) and convert an unseen steady run's mesh lines to the accelerometer's
    # levels.
    from avc_sim.calibration import Accelerometer
    from avc_sim.sensor import SensorChain

    camp = tmp_path / "camp"
    made = avc(
        "calibrate", "campaign", "--out", str(camp), "--gears", "1,3", "--torques", "100", "--seconds", "6",
        "--separate", "25600",
    )  # fmt: skip
    assert made.returncode == 0, made.stderr
    out = tmp_path / "cal.json"
    fitted = avc(
        "calibrate", "mfc", *sorted(map(str, camp.glob("mfc_*.npz"))), "--accel-runs",
        *sorted(map(str, camp.glob("acc_*.npz"))), "--out", str(out), "--json", "--plot", str(tmp_path / "c.png"),
    )  # fmt: skip
    assert fitted.returncode == 0, fitted.stderr
    report = json.loads(fitted.stdout)
    assert report["phase"] == "minimum phase (separate runs)"
    assert any("separate runs" in w for w in report["warnings"])
    cal = calibration.Calibration.load(out)
    f = np.geomspace(cal.band_hz[0], cal.band_hz[1], 60)
    chain = SensorChain()
    true = Accelerometer().response(f) / (chain.volts_per_m * chain.response(f, 20000.0))
    error_db = 20 * np.log10(np.abs(cal.response(f)) / np.abs(true))
    # The phase is the minimum-phase one, not measured: printed, not asserted.
    phase_error = np.degrees(np.abs(np.angle(cal.response(f) / true))).max()
    print(f"\nseparate runs: the assumed phase is up to {phase_error:.0f} degrees from the true one")
    print(
        f"\nseparate runs: |G| within {np.abs(error_db).max():.2f} dB over {cal.band_hz[0]:.0f}-{cal.band_hz[1]:.0f} Hz"
    )
    assert np.abs(error_db).max() < 0.5
    assert_mesh_lines_match_the_accelerometer(cal)
    # A run without its counterpart: one line naming the operating point.
    lonely = avc("calibrate", "mfc", str(camp / "mfc_g1_t100.npz"), "--accel-runs", str(camp / "acc_g3_t100.npz"))
    assert lonely.returncode == 2 and "no accelerometer run at gear 1" in lonely.stderr
    assert len(lonely.stderr.strip().splitlines()) == 1


def test_unstable_fitted_poles_are_warned_about() -> None:
    # A ratio whose denominator has its poles in the right half plane (Pa < 0), fitted
    # exactly: the fit reproduces it, and the warning names it.
    true = np.array([0.5, 3.0, 4.0, 2.0, -1.5, 3.0])
    assert np.any(np.roots([1.0, true[4], true[5]]).real > 0)
    warnings = calibration.fit_warnings(true, (300.0, 5000.0), (300.0, 5000.0), "coherence below 0.9")
    assert len(warnings) == 1 and "right half plane" in warnings[0]
    stable = np.array([0.5, 3.0, 4.0, 2.0, 1.5, 3.0])
    assert calibration.fit_warnings(stable, (300.0, 5000.0), (300.0, 5000.0), "coherence below 0.9") == []


# ---------------------------------------------------------------- damping update


@pytest.fixture(scope="module")
def perturbed():
    true = load_model("housing-demo")
    rng = np.random.default_rng(3)
    factors = np.exp(rng.uniform(np.log(0.3), np.log(3.0), true.damping.size))
    return true, replace(true, damping=true.damping * factors)


def test_damping_update_from_receptances_recovers_the_true_damping(perturbed) -> None:
    true, start = perturbed
    freqs = np.arange(300.0, 8000.0, 0.25)
    meas = model_update.measure(true, freqs, ["MPF1", "MPF3", "MPB1", "MPB3", "MPB4"], ["P1", "P10"], noise=0.01)
    result = model_update.update_damping(start, meas)
    ident = result["identified"]
    assert len(ident) > 60  # most modes in 300-8000 Hz show in these FRFs
    errors = np.array([r["updated"] / true.damping[r["mode"]] - 1 for r in ident])
    worst = 100 * np.max(np.abs(errors))
    print(f"\nreceptance update: {len(ident)} modes identifiable, worst damping error {worst:.2f} %")
    assert np.max(np.abs(errors)) < 0.05
    assert result["cost_after"] < 1e-2 * result["cost_before"]


def test_damping_update_from_transmissibilities(perturbed) -> None:
    """Output only (the study's case): uncorrelated forces at the bearings, reference MPB1."""
    true, start = perturbed
    freqs = np.arange(300.0, 8000.0, 0.25)
    meas = model_update.measure(
        true, freqs, ["MPF1", "MPF2", "MPF3", "MPB2", "MPB3", "MPB4"], true.bearings, reference="MPB1", noise=0.01
    )
    result = model_update.update_damping(start, meas)
    errors = np.abs([r["updated"] / true.damping[r["mode"]] - 1 for r in result["identified"]])
    before = np.abs([r["initial"] / true.damping[r["mode"]] - 1 for r in result["identified"]])
    print(
        f"\ntransmissibility update: {len(errors)} modes, median error {100 * np.median(errors):.2f} % "
        f"(from {100 * np.median(before):.0f} %), {100 * np.mean(errors < 0.05):.0f} % within 5 %"
    )
    assert len(errors) > 60 and np.median(before) > 0.3
    assert np.median(errors) < 0.01 and np.mean(errors < 0.05) > 0.9


def test_model_commands_write_an_updated_plant(tmp_path: Path, perturbed) -> None:
    """The CLI round trip: a measurement of the true plant, an update of a perturbed one
    written to a file, and the written plant carries the true damping of the modes seen."""
    true, start = perturbed
    start_file = tmp_path / "start.json"
    start_file.write_text(json.dumps(start.to_json()))
    meas = tmp_path / "m.npz"
    made = avc("model", "measure", "--plant", "housing-demo", "--inputs", "P10", "--outputs", "MPB1,MPB3",
               "--band", "400", "1500", "--out", str(meas))  # fmt: skip
    assert made.returncode == 0, made.stderr
    out = tmp_path / "updated.json"
    upd = avc("model", "update", str(meas), "--plant", str(start_file), "--out", str(out), "--json")
    assert upd.returncode == 0, upd.stderr
    updated = load_model(out)
    modes = [r["mode"] for r in json.loads(upd.stdout)["identified"]]
    assert len(modes) >= 3
    np.testing.assert_allclose(updated.damping[modes], true.damping[modes], rtol=0.05)
    others = np.setdiff1d(np.arange(true.damping.size), modes)
    # Untouched (the plant file keeps damping to 8 decimals).
    np.testing.assert_allclose(updated.damping[others], start.damping[others], rtol=1e-5)


# ---------------------------------------------------------------- force requirement


def mesh_pattern(model, mesh) -> np.ndarray:
    """The docs' force law at unit F_ref: the bearing shares with their load shift for a
    housing alone, +1 and -1 at the engaged pinion and wheel for a mesh force."""
    load_row = model.gears.bearing_load[mesh.gear - 1]
    return load_row.astype(complex) if model.mesh_excited else mesh.bearing_pattern(load_row)


@pytest.mark.parametrize("plant", ["housing-demo", "coupled-demo"])
def test_force_requirement_is_acceleration_over_accelerance(plant) -> None:
    model = load_model(plant)
    op = force.OperatingRange(gear=3, torque_nm=100.0, rpm_lo=3000.0, rpm_hi=3000.0, rpm_step=1.0)
    r = force.requirement(model, op, ["MPB1"], ["P10"], band_hz=(500.0, 5000.0))
    # Independent: the 1st mesh order at 3000 rpm, F_b = F_ref (T/T_ref)^0.8 sqrt(n/n_ref) pattern_b.
    from avc_sim.excitation import GearMesh, excitation_phases

    f = 3000.0 / 60.0 * model.gears.pinion_teeth[2]
    mesh = GearMesh(gear=3, torque_nm=100.0)
    pattern = mesh_pattern(model, mesh) * np.exp(1j * excitation_phases(model, 1, 5)[0])
    forces = mesh.force_ref_n * 1.0 * 1.0 * pattern
    x = model.receptance(np.array([f]), ["MPB1"], model.excitation_points)[0, 0] @ forces
    h_act = model.receptance(np.array([f]), ["MPB1"], ["P10"])[0, 0, 0]
    expected = abs(x / h_act)  # the w^2 of both accelerations cancels
    k = int(np.argmin(np.abs(r["freqs_hz"] - f)))
    assert r["required_n"][k, 0, 0] == pytest.approx(expected, rel=1e-9)
    from avc_sim.plant import joint_forces

    assert r["available_n"][k, 0] == pytest.approx(abs(joint_forces(model, np.array([f]), ["P10"])[0, 0, 0]) * 60.0)


@pytest.mark.parametrize("plant", ["housing-demo", "coupled-demo"])
def test_the_voltage_drives_the_force_the_mounted_structure_needs(plant) -> None:
    # Independent: the voltage that cancels MPB1 on the plant with P10 mounted, from the
    # coupled state space (the disturbance with P10 attached) and the impedance-coupled
    # receptance per volt (plant.coupled_receptance); times the joint force per volt that
    # is the force the margins must compare with the force available at the limit.
    from avc_sim.excitation import GearMesh, excitation_phases
    from avc_sim.plant import continuous_modal, coupled_receptance, coupled_state_space, joint_forces

    model = load_model(plant)
    op = force.OperatingRange(gear=3, torque_nm=100.0, rpm_lo=3000.0, rpm_hi=3000.0, rpm_step=1.0)
    r = force.requirement(model, op, ["MPB1"], ["P10"], band_hz=(500.0, 5000.0))
    f = np.array([3000.0 / 60.0 * model.gears.pinion_teeth[2]])
    mesh = GearMesh(gear=3, torque_nm=100.0)
    forces = mesh.force_ref_n * mesh_pattern(model, mesh) * np.exp(1j * excitation_phases(model, 1, 5)[0])
    ss = coupled_state_space(model, ["P10"])
    inputs = [ss.n_actuators + i for i in model.indices(model.excitation_points)]
    mounted = continuous_modal(ss, model.indices(["MPB1"]), inputs).frf(f)[0, 0] @ forces
    volts = -mounted / coupled_receptance(model, f, ["P10"], ["MPB1"])[0, 0, 0]
    expected = abs(volts * joint_forces(model, f, ["P10"])[0, 0, 0])
    k = int(np.argmin(np.abs(r["freqs_hz"] - f[0])))
    assert r["required_active_n"][k, 0, 0] == pytest.approx(expected, rel=1e-9)
    assert r["required_active_n"][k, 0, 0] != pytest.approx(r["required_n"][k, 0, 0], rel=1e-6)


def test_force_requirement_command(tmp_path: Path) -> None:
    result = avc("force-requirement", "--candidates", "P9,P10", "--json", "--plot", str(tmp_path / "f.png"))
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert {c["candidate"] for c in data["per_candidate"]} == {"P9", "P10"}
    assert data["worst_case_n"] >= max(c["max_required_n"] for c in data["per_candidate"])


def test_frf_from_a_board_log(tmp_path: Path) -> None:
    """A virtual board logs while its on-board identification sweeps the actuator; the
    converted log goes through `avc frf` like any recording."""
    from avc.binding import IdentifySettings
    from avc.identify import run as run_identification
    from avc.link import Board
    from avc.virtual_board import VirtualBoardOptions, serving

    with serving(VirtualBoardOptions(log_dir=tmp_path)) as board, Board(board.port) as link:
        link.log_start("sweep.avclog")
        settings = IdentifySettings(points=12, f_start_hz=500.0, f_stop_hz=4000.0, amplitude_v=30.0, settle_s=0.05,
                                    measure_s=0.25)  # fmt: skip
        run_identification(link, settings, progress=False)
        link.log_stop()
    conv = avc("logs", "convert", str(tmp_path / "sweep.avclog"), "--to", "npz", "--out", str(tmp_path / "log.npz"))
    assert conv.returncode == 0, conv.stderr
    made = avc("frf", str(tmp_path / "log.npz"), "--input", "actuator0", "--segments", "24", "--out",
               str(tmp_path / "f.npz"), "--json")  # fmt: skip
    assert made.returncode == 0, made.stderr
    assert json.loads(made.stdout)["outputs"] == [f"sensor{s}" for s in range(7)]
    from avc_sim.runner import MOUNTING_POINTS, build_plant

    with np.load(tmp_path / "f.npz") as z:
        freqs, h, coh = z["freqs_hz"], z["H"], z["coherence"]
    exact = build_plant(load_model(None), 20000.0, MOUNTING_POINTS, ("P10",)).secondary(freqs)
    strong = (coh > 0.98) & (np.abs(exact) > 0.1 * np.abs(exact).max(axis=0))
    assert strong.sum() > 20
    assert np.median(np.abs(20 * np.log10(np.abs(h[strong] / exact[strong])))) < 1.0
