"""The gearbox simulator against independent expectations: the modal-sum formula, the
impedance-coupled actuator, the aliasing sum of the continuous response, least-squares
optima, and identification from recorded runs."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from avc import ControllerConfig
from avc_sim import ModelError, load_model
from avc_sim.actuator import JOINTS, ImaParams, rigid_base_force
from avc_sim.excitation import Broadband, Excitation, GearMesh, RpmProfile, Tones
from avc_sim.export import export_frf
from avc_sim.generate import generate
from avc_sim.plant import continuous_modal, coupled_receptance, coupled_state_space, discretise, joint_forces
from avc_sim.runner import MOUNTING_POINTS, Scenario, build_plant, run

FS = 20000.0
TEST_FREQS = np.geomspace(520.0, 4900.0, 20)


@pytest.fixture(scope="module")
def model():
    return load_model()


def phasor(x: np.ndarray, f: float, start: int, fs: float = FS) -> np.ndarray:
    k = np.arange(start, x.shape[0])
    return 2.0 * (x[start:] * np.exp(-2j * np.pi * f * k / fs)[:, None]).mean(axis=0)


def before_control(result, f: float) -> np.ndarray:
    """Open-loop phasors from 0.1 s to control on."""
    return phasor(result.sensor_volts[: int(result.control_on_s * FS)], f, int(0.1 * FS))


def db(x):
    return 20 * np.log10(np.abs(x))


# -- the model and its file -------------------------------------------------------------------


def test_model_file_round_trips_and_bad_files_name_the_key(model, tmp_path) -> None:
    path = tmp_path / "m.json"
    model.save(path)
    again = load_model(path)
    np.testing.assert_allclose(again.shapes, model.shapes, atol=1e-8)
    assert again.point_names == model.point_names
    data = json.loads(path.read_text())
    data["modes"]["damping"][3] = -0.1
    path.write_text(json.dumps(data))
    with pytest.raises(ModelError, match="damping"):
        load_model(path)
    data = model.to_json()
    del data["gears"]
    path.write_text(json.dumps(data))
    with pytest.raises(ModelError, match="'gears'"):
        load_model(path)
    with pytest.raises(ModelError, match="no such model file"):
        load_model(tmp_path / "missing.json")


def test_generator_builds_the_demonstration_gearbox_the_issue_describes() -> None:
    m = generate()
    f = m.freqs_hz
    assert 100 <= f.size <= 150 and f.min() >= 300 and f.max() <= 8000
    # Density rises with frequency: more modes in the upper half of the band.
    assert np.sum(f > 4150) > 2 * np.sum(f < 4150) * 0.9
    assert np.all((m.damping[f < 2000] >= 0.003) & (m.damping[f < 2000] <= 0.01))
    assert np.all((m.damping[f > 3000] >= 0.001) & (m.damping[f > 3000] <= 0.003))
    # The clutch case responds less than the transverse case.
    clutch = m.indices(["MPF1", "MPF2", "MPF3"])
    trans = m.indices(["MPB1", "MPB2", "MPB3", "MPB4"])
    assert np.abs(m.shapes[:, clutch]).mean() < 0.7 * np.abs(m.shapes[:, trans]).mean()
    # Points on one housing half move together at low frequency; at high frequency their
    # phases are unrelated (same sign about half the time).
    idx = m.indices(m.sensors)
    pairs = [(i, j) for n, i in enumerate(idx) for j in idx[n + 1 :] if m.points[i].housing == m.points[j].housing]

    def same_sign(mask: np.ndarray) -> float:
        return float(np.mean([np.mean(np.sign(m.shapes[mask, i]) == np.sign(m.shapes[mask, j])) for i, j in pairs]))

    low, high = same_sign(f < 2000), same_sign(f > 5000)
    assert low > 0.6 and high < 0.6 and low > high + 0.1
    # 1st gear, 12-tooth pinion: 608 Hz at 3040 rpm.
    assert m.gears.mesh_frequency_hz(1, 3040.0) == pytest.approx(608.0)


# -- plant against the formulas ---------------------------------------------------------------


def test_state_space_matches_the_modal_sum_formula(model) -> None:
    bare = coupled_state_space(model, [])
    outputs = model.indices(list(MOUNTING_POINTS))
    inputs = model.indices(model.excitation_points)
    h = continuous_modal(bare, outputs, inputs).frf(TEST_FREQS)
    expected = model.receptance(TEST_FREQS, list(MOUNTING_POINTS), model.excitation_points)
    assert np.max(np.abs(db(h / expected))) < 0.5
    assert np.max(np.abs(np.degrees(np.angle(h / expected)))) < 3.0


@pytest.mark.parametrize("point", ["P10", "P1"])
def test_coupled_actuator_matches_impedance_coupling(model, point) -> None:
    ss = coupled_state_space(model, [point])
    h = continuous_modal(ss, model.indices(list(MOUNTING_POINTS)), [0]).frf(TEST_FREQS)[:, :, 0]
    expected = coupled_receptance(model, TEST_FREQS, [point], list(MOUNTING_POINTS))[:, :, 0]
    np.testing.assert_allclose(h, expected, rtol=1e-6, atol=1e-6 * np.abs(expected).max())


def test_discrete_secondary_path_is_the_aliasing_sum_of_the_continuous_one(model) -> None:
    disc = discretise(coupled_state_space(model, ["P10"]), FS, model.indices(list(MOUNTING_POINTS)))
    f = np.array([700.0, 2500.0, 4300.0])
    hd = disc.frf(f, [0])[:, :, 0]
    total = np.zeros_like(hd)
    for k in range(-60, 61):
        fk = f + k * FS
        hc = coupled_receptance(model, np.abs(fk), ["P10"], list(MOUNTING_POINTS))[:, :, 0]
        hc = np.where((fk < 0)[:, None], np.conj(hc), hc)
        w = 2 * np.pi * fk / FS
        total += hc * ((1 - np.exp(-1j * w)) / (1j * w))[:, None]  # zero-order hold
    np.testing.assert_allclose(hd, total, rtol=2e-3)


def test_actuator_on_a_rigid_base_gives_the_two_dof_force_and_on_the_housing_it_differs(model) -> None:
    f = np.linspace(500.0, 5000.0, 91)
    heavy = replace(model, shapes=model.shapes * 1e-4)  # 10^8 times the modal mass: a rigid base
    for point in ("P1", "P10"):
        housing = model.housing(point)
        rigid = rigid_base_force(f, joint=JOINTS[housing])
        on_heavy = joint_forces(heavy, f, [point])[:, 0, 0]
        np.testing.assert_allclose(on_heavy, rigid, rtol=1e-3)
    # Independent check far below the stack resonance (10.7 kHz): the moving mass rides on
    # the stack spring, so the force on a rigid base is Ke m_a w^2 / k_p (to (f/f_r)^2).
    ima = ImaParams()
    low = np.array([150.0, 250.0])
    expected = ima.force_constant_n_per_v * ima.moving_mass_kg * (2 * np.pi * low) ** 2 / ima.stack_stiffness_n_per_m
    np.testing.assert_allclose(np.abs(rigid_base_force(low, joint=JOINTS["transverse"])), expected, rtol=0.01)
    on_clutch = joint_forces(model, f, ["P1"])[:, 0, 0]
    rigid_clutch = rigid_base_force(f, joint=JOINTS["clutch"])
    assert np.max(np.abs(db(on_clutch / rigid_clutch))) > 1.0


# -- the closed-loop kernel -------------------------------------------------------------------


# The kernel's plant pass has one form for up to four sensors and one for five to eight,
# each for one actuator and for two.
@pytest.mark.parametrize(
    "sensors,actuators,every",
    [
        (MOUNTING_POINTS, ("P10",), 1),
        (MOUNTING_POINTS[:3], ("P10",), 4),
        (MOUNTING_POINTS[:5], ("P10",), 4),
        (MOUNTING_POINTS + ("EOL",), ("P4", "P10"), 4),
        (MOUNTING_POINTS[:3], ("P4", "P10"), 4),
    ],
)
def test_simulated_sine_response_matches_the_exported_frf(model, sensors, actuators, every) -> None:
    """A tone of up to 40 V through the DAC at each of 20 frequencies (or every 4th), with
    two actuators each at its own frequency; the steady-state response at every sensor
    against the exported discrete FRF (which the tests above tie to the modal-sum formula
    and the impedance-coupled actuator)."""
    plant = build_plant(model, FS, sensors, actuators)
    freqs = np.round(TEST_FREQS)[::every]  # whole hertz: a 1 s window holds whole periods
    expected = plant.secondary(freqs)  # (F, sensors, actuators)
    n = int(1.5 * FS)
    k = np.arange(n)
    for i in range(freqs.size):
        tones = [(i + a) % freqs.size for a in range(len(actuators))]  # actuator a at freqs[tones[a]]
        drive = np.zeros((n, len(actuators)), dtype=np.float32)
        for a, j in enumerate(tones):
            # As much drive as keeps every sensor within the ADC range (0.5 V peak together).
            volts = min(40.0, 0.5 / len(actuators) / np.abs(expected[j, :, a]).max())
            drive[:, a] = volts * np.cos(2 * np.pi * freqs[j] * k / FS)
        scenario = Scenario(
            model=model, duration_s=1.5, sensors=sensors, actuators=actuators, excitation=Excitation(broadband=None)
        )
        result = run(scenario, drive=drive)
        start = n - int(FS)
        for a, j in enumerate(tones):
            f = freqs[j]
            h = phasor(result.sensor_volts, f, start) / phasor(result.actuator_volts, f, start)[a]
            assert np.max(np.abs(db(h / expected[j, :, a]))) < 0.5, (f, actuators[a])
            assert np.max(np.abs(np.degrees(np.angle(h / expected[j, :, a])))) < 3.0, (f, actuators[a])
        c = result.counters
        assert c["adc_protocol_errors"] == 0 and c["adc_id_errors"] == 0 and c["flagged_samples"] == 0
        # Every frame on both buses and every LDAC pulse met its chip's data-sheet timing.
        assert c["timing_violations"] == 0 and c["dac_protocol_errors"] == 0 and c["bus_timeouts"] == 0
        assert c["adc_frames"] == 8 * n + 3 and c["dac_latches"] >= n


def test_identification_from_a_noise_run_gives_back_the_exported_frf(model, tmp_path) -> None:
    n = int(8.0 * FS)
    rng = np.random.default_rng(11)
    b, a = signal.butter(4, [300.0, 6000.0], btype="band", fs=FS)
    drive = (8.0 * signal.lfilter(b, a, rng.standard_normal(n))).astype(np.float32)
    scenario = Scenario(model=model, duration_s=8.0, excitation=Excitation(broadband=None))
    result = run(scenario, drive=drive[:, None])
    exported = export_frf(model, tmp_path / "frf.npz", fs_hz=FS, freqs_hz=np.linspace(500, 5000, 451))
    c = list(exported["candidate_names"]).index("P10")
    points = list(exported["point_names"])
    u = result.actuator_volts[:, 0].astype(float)
    for s, name in enumerate(MOUNTING_POINTS):
        y = result.sensor_volts[:, s].astype(float)
        f, pxy = signal.csd(u, y, fs=FS, nperseg=8192)
        _, pxx = signal.welch(u, fs=FS, nperseg=8192)
        _, coh = signal.coherence(u, y, fs=FS, nperseg=8192)
        h1 = pxy / pxx
        want = np.interp(
            f, exported["freqs_hz"], exported["secondary"][:, points.index(name), c].real
        ) + 1j * np.interp(f, exported["freqs_hz"], exported["secondary"][:, points.index(name), c].imag)
        band = (f > 600) & (f < 4800) & (coh > 0.99)
        assert band.sum() > 200, name
        err_db = np.abs(db(h1[band] / want[band]))
        err_deg = np.abs(np.degrees(np.angle(h1[band] / want[band])))
        assert np.median(err_db) < 0.3 and np.percentile(err_db, 95) < 1.0, name
        assert np.median(err_deg) < 2.0 and np.percentile(err_deg, 95) < 6.0, name


def simo_scenario(model, **kwargs) -> Scenario:
    # P7: on the demonstration gearbox its least-squares optimum is 7.0 and 3.9 dB below
    # the disturbance at these tones (P10's 0.6 and 1.4).
    tones = (2500.0, 2936.0)
    base = Scenario(
        model=model,
        duration_s=2.5,
        actuators=("P7",),
        control_on_s=0.3,
        excitation=Excitation(tones=Tones(freqs_hz=tones, force_n=(2.0, 2.0)), broadband=Broadband(0.005)),
        controller=ControllerConfig(n_sensors=7, algorithm="simo", weights="path", fixed_hz=tones, tau_s=0.05),
    )
    return replace(base, **kwargs)


def test_simo_with_exported_paths_settles_at_the_least_squares_optimum(model, tmp_path) -> None:
    scenario = simo_scenario(model)
    result = run(scenario)
    tones = scenario.controller.fixed_hz
    exported = export_frf(model, tmp_path / "frf.npz", fs_hz=FS, freqs_hz=np.array(tones))
    points = list(exported["point_names"])
    rows = [points.index(p) for p in MOUNTING_POINTS]
    c = list(exported["candidate_names"]).index("P7")
    n = result.sensor_volts.shape[0]
    for i, f in enumerate(tones):
        h = exported["secondary"][i, rows, c][:, None]
        d = before_control(result, f)
        a = np.abs(h[:, 0])
        b = a / np.sum(a**2)  # path weights, docs/CONTROL.md section 4
        w = np.sqrt(b)[:, None]
        u, *_ = np.linalg.lstsq(w * h, -(w[:, 0] * d), rcond=None)
        optimum = np.sum(b * np.abs(d + h @ u) ** 2)
        after = np.sum(b * np.abs(phasor(result.sensor_volts, f, n - int(0.5 * FS))) ** 2)
        before = np.sum(b * np.abs(d) ** 2)
        assert 10 * np.log10(optimum / before) < -3.0, f
        assert abs(10 * np.log10(after / optimum)) < 0.5, f


# -- faults -----------------------------------------------------------------------------------


def test_a_sensor_stuck_at_a_rail_is_dropped_and_control_goes_on(model) -> None:
    result = run(simo_scenario(model, duration_s=1.5, sensor_faults={"MPB2": ("stuck-low", 0.8)}))
    n = result.sensor_volts.shape[0]
    assert np.all(result.sensor_volts[-100:, 4] < -1.6)  # code 0 minus the bias
    assert result.state[-1] == 2  # still running
    # The stuck sensor is not fed back: the others keep their reduction.
    d = before_control(result, 2500.0)
    e = phasor(result.sensor_volts, 2500.0, n - 4000)
    others = [0, 1, 2, 3, 5, 6]
    assert np.sum(np.abs(e[others]) ** 2) < np.sum(np.abs(d[others]) ** 2)


def test_a_run_reports_the_multiplications_of_its_controller(model) -> None:
    # The kernel's own controller against the core library's, configured alike apart.
    from avc.binding import Controller

    for algorithm in ("simo", "mixed"):
        # A sensor dropped during the run leaves the count as configured.
        scenario = simo_scenario(model, duration_s=0.6, sensor_faults={"MPB2": ("stuck-low", 0.35)})
        scenario.controller.algorithm = algorithm
        scenario.controller.stuck_time_s = 0.05
        result = run(scenario)
        assert result.fault_log  # the sensor was dropped
        table = (result.table_freqs_hz, result.secondary)
        expected = Controller(scenario.controller, table, enabled=False).multiplications_per_sample
        assert result.multiplications_per_sample == expected > 0
    assert run(Scenario(model=model, duration_s=0.05)).multiplications_per_sample == 0  # no controller


def test_a_dead_actuator_changes_nothing_at_the_sensors(model) -> None:
    result = run(simo_scenario(model, duration_s=1.5, actuator_dead_s={"P7": 0.0}))
    n = result.sensor_volts.shape[0]
    d = before_control(result, 2500.0)
    e = phasor(result.sensor_volts, 2500.0, n - 4000)
    np.testing.assert_allclose(np.abs(e), np.abs(d), rtol=0.05)


def test_a_secondary_path_off_by_more_than_90_degrees_trips_the_guard(model) -> None:
    scenario = simo_scenario(model, duration_s=3.0, path_phase_error_deg=120.0)
    scenario.controller.guard_time_s = 0.1
    result = run(scenario)
    assert result.state[-1] == 4  # FAULTED
    assert np.all(result.actuator_volts[-100:] < -59.0)  # DAC shut down: amplifier at 0 V


def test_the_controller_tracks_an_rpm_step(model) -> None:
    mesh = GearMesh(gear=3, torque_nm=100.0, harmonics=(1,), final_drive_harmonics=())
    exc = Excitation(mesh=mesh, rpm=RpmProfile.step(5000.0, 5600.0, 1.5), broadband=Broadband(0.005))
    cfg = ControllerConfig(n_sensors=7, algorithm="simo", orders=(1.0,), teeth=23, rpm=5000.0, tau_s=0.05)
    result = run(Scenario(model=model, duration_s=3.0, control_on_s=0.3, excitation=exc, controller=cfg))
    n = result.sensor_volts.shape[0]
    f_after = 5600.0 / 60 * 23
    # Open-loop level at the new frequency from a run without control.
    open_loop = run(Scenario(model=model, duration_s=3.0, excitation=exc))
    before = np.sum(np.abs(phasor(open_loop.sensor_volts, f_after, n - 4000)) ** 2)
    after = np.sum(np.abs(phasor(result.sensor_volts, f_after, n - 4000)) ** 2)
    assert after < 0.8 * before
    assert result.state[-1] == 2


@pytest.mark.parametrize("plant_name", ["housing-demo", "coupled-demo"])
def test_primary_path_depends_on_gear_and_load(plant_name) -> None:
    # The housing alone: the bearing loads shift with torque, so the pattern changes with
    # load. The coupled gearbox: one mesh force between pinion and wheel, whatever the
    # torque (its level only), so the pattern changes with the gear and not with load.
    from avc_sim.excitation import DisplacementSynthesis

    model = load_model(plant_name)
    plant = build_plant(model, FS, MOUNTING_POINTS, ("P10",))

    def shape(gear: int, torque: float) -> np.ndarray:
        exc = Excitation(
            mesh=GearMesh(gear=gear, torque_nm=torque, harmonics=(1,), final_drive_harmonics=()),
            rpm=RpmProfile.steady(3000.0),
            broadband=None,
        )
        y = DisplacementSynthesis(model, plant.primary_response, exc, FS, 4000).next(4000)
        f = 3000.0 / 60 * model.gears.pinion_teeth[gear - 1]
        p = phasor(y, f, 0)
        return p / np.linalg.norm(p)  # the pattern over the mounting points, level removed

    base = shape(3, 100.0)
    load_change = np.linalg.norm(shape(3, 300.0) - base * np.vdot(base, shape(3, 300.0)))
    if model.mesh_excited:
        assert load_change < 1e-9
    else:
        assert load_change > 0.05
    other_gear = shape(4, 100.0)
    assert np.linalg.norm(other_gear - base * np.vdot(base, other_gear)) > 0.05  # gear


def test_kept_grids_keep_the_last_large_answers_read_only() -> None:
    from avc_sim.kept import KeptGrids

    kept, made = KeptGrids(2, smallest=10), []

    def make(key: str) -> np.ndarray:
        made.append(key)
        return np.zeros(3)

    for key in ("a", "b", "a", "c", "b"):  # "b" falls out when "c" comes: "a" was used since
        answer = kept.get(key, 10, lambda key=key: make(key))
        assert not answer.flags.writeable
    kept.get("small", 9, lambda: make("small"))
    kept.get("small", 9, lambda: make("small"))
    assert made == ["a", "b", "c", "b", "small", "small"]


def test_the_plant_cache_keys_on_content(model) -> None:
    from avc_sim.runner import clear_plant_cache

    first = build_plant(model, FS, MOUNTING_POINTS, ("P10",))
    assert build_plant(model, FS, MOUNTING_POINTS, ("P10",)).kernel is first.kernel  # cached
    clear_plant_cache()
    fresh = build_plant(model, FS, MOUNTING_POINTS, ("P10",))
    assert fresh.kernel is not first.kernel
    np.testing.assert_allclose(fresh.secondary(TEST_FREQS), first.secondary(TEST_FREQS), rtol=1e-12)
    # Another damping, rate, actuator or sensor set is another plant.
    softer = replace(model, damping=model.damping * 2.0)
    for other in (
        build_plant(softer, FS, MOUNTING_POINTS, ("P10",)),
        build_plant(model, 2 * FS, MOUNTING_POINTS, ("P10",)),
        build_plant(model, FS, MOUNTING_POINTS, ("P9",)),
        build_plant(model, FS, MOUNTING_POINTS[:3], ("P10",)),
    ):
        assert other.kernel is not first.kernel and other.kernel is not fresh.kernel
    changed = build_plant(softer, FS, MOUNTING_POINTS, ("P10",)).secondary(TEST_FREQS)
    assert np.abs(changed - fresh.secondary(TEST_FREQS)).max() > 1e-3 * np.abs(changed).max()


def test_two_actuators_reach_the_least_squares_optimum(model) -> None:
    tones = (2500.0,)
    scenario = Scenario(
        model=model,
        duration_s=3.0,
        control_on_s=0.3,
        actuators=("P2", "P4"),
        excitation=Excitation(tones=Tones(freqs_hz=tones, force_n=(2.0,)), broadband=Broadband(0.005)),
        controller=ControllerConfig(n_sensors=7, n_actuators=2, algorithm="simo", fixed_hz=tones, tau_s=0.05),
    )
    result = run(scenario)
    plant = build_plant(model, FS, MOUNTING_POINTS, ("P2", "P4"))
    h = plant.secondary(np.array(tones))[0]  # (7, 2)
    d = before_control(result, 2500.0)
    u, *_ = np.linalg.lstsq(h, -d, rcond=None)
    optimum = np.sum(np.abs(d + h @ u) ** 2)
    n = result.sensor_volts.shape[0]
    after = np.sum(np.abs(phasor(result.sensor_volts, 2500.0, n - int(0.5 * FS))) ** 2)
    assert 10 * np.log10(optimum / np.sum(np.abs(d) ** 2)) < -3.0
    assert abs(10 * np.log10(after / optimum)) < 0.5


@pytest.mark.parametrize("plant", ["housing-demo", "coupled-demo"])
@pytest.mark.parametrize("algorithm", ["simo", "switched", "mixed"])
def test_at_low_speed_the_drive_stays_at_the_controlled_orders(model, plant, algorithm) -> None:
    # Starting from rest to 600 rpm the orders (up to 460 Hz) see paths 60-90 dB below
    # the housing's strongest mode near 3.1 kHz. A step normalised at the order alone
    # made the loop ring at that mode with tens of volts; a narrowband controller must
    # drive only its own tones, all of them below 1 kHz here. On the coupled gearbox the
    # path through the gear train's 537 Hz mode (0.12 % damping; its peak at 535 Hz with
    # P10 mounted) is 45 dB above the 2nd order's at 440 Hz and inside the order's band of
    # the loop bound: judged only at the band's far points, the drive rang there (at the
    # mode and its multiples, 2.0 V above 1 kHz of 26 V).
    model = load_model(plant)
    mesh = GearMesh(gear=3, torque_nm=100.0, harmonics=(1, 2), final_drive_harmonics=())
    exc = Excitation(mesh=mesh, rpm=RpmProfile((0.0, 1.0, 6.0), (0.0, 0.0, 600.0)), broadband=Broadband(0.005))
    cfg = ControllerConfig(
        n_sensors=7, algorithm=algorithm, weights="path", orders=(1.0, 2.0), teeth=23, rpm=0.0, tau_s=0.05
    )
    result = run(Scenario(model=model, duration_s=6.0, control_on_s=0.3, excitation=exc, controller=cfg))
    u = result.actuator_volts[int(1.5 * FS) :, 0]
    f, p = signal.welch(u, fs=FS, nperseg=4096)
    above = np.sqrt(np.sum(p[f > 1000.0]) * (f[1] - f[0]))
    print(f"\n{plant} {algorithm}: {above:.3f} V above 1 kHz of {float(np.std(u)):.1f} V RMS drive")
    assert above < 0.05 * max(float(np.std(u)), 0.2), (above, float(np.std(u)))


def exact_out_of_band_share(freqs, h, f0: float, tau: float, step: str) -> float:
    """The step share that keeps g = ||H(f_i) M||_2 k(f_i, f0) / 2 <= 0.5 over the table's
    points farther from f0 than ten adaptation bandwidths (docs/CONTROL.md section 5),
    with M built from the section's formulas for SIMO with path weights and the exact
    spectral norm: an independent second computation of the core's step limit."""
    i0 = int(np.argmin(np.abs(freqs - f0)))
    h0 = h[i0]
    a2 = np.sum(np.abs(h0) ** 2, axis=1)
    b = np.sqrt(a2) / np.sum(a2)
    k = (2.0 / (tau * FS * np.sum(b * a2))) * b[:, None] * np.conj(h0)  # row j: error j's gradient
    if step == "matrix":
        rates = 0.5 * sum(np.outer(k[j], h0[j]) for j in range(h0.shape[0]))
        if rates.shape[0] > 1:  # the section's floor on A (two actuators)
            rates += 1e-4 * np.trace(rates).real * np.eye(rates.shape[0])
        k = (np.linalg.inv(rates) / (tau * FS) @ k.T).T
    guard = max(10.0 / (2.0 * np.pi * tau), 5.0)
    out = np.abs(freqs - f0) >= guard  # within the guard of the tone: the designed loop
    w, w0 = 2.0 * np.pi * freqs[out] / FS, 2.0 * np.pi * f0 / FS
    gain_away = 1.0 / np.abs(2.0 * np.sin((w - w0) / 2.0)) + 1.0 / np.abs(2.0 * np.sin((w + w0) / 2.0))
    loop = np.einsum("isa,ja->isj", h[out], k)
    g = 0.5 * float(np.max(np.linalg.norm(loop, ord=2, axis=(1, 2)) * gain_away))
    return min(1.0, 0.5 / g)


@pytest.mark.parametrize(
    ("plant_name", "actuators", "f0", "step"),
    [("housing-demo", ("P10",), 400.0, "matrix"), ("housing-demo", ("P10",), 1200.0, "matrix"),
     ("housing-demo", ("P1", "P10"), 700.0, "matrix"), ("housing-demo", ("P1", "P10"), 2500.0, "matrix"),
     ("housing-demo", ("P1", "P10"), 2500.0, "scalar"),
     # the gear train's 537 Hz mode in the tone's own band, 97 Hz away
     ("coupled-demo", ("P10",), 440.0, "matrix"), ("coupled-demo", ("P1", "P10"), 440.0, "matrix"),
     # near points where the two paths' relative phase decides the exact norm: with the
     # Gram's off-diagonal conjugated the first is cut to half, the second 12 % unsafe
     ("coupled-demo", ("P5", "P8"), 4056.0, "matrix"), ("coupled-demo", ("P5", "P8"), 3100.0, "matrix")],
)  # fmt: skip
def test_the_out_of_band_step_limit_is_safe_and_not_far_below_the_exact_one(plant_name, actuators, f0, step) -> None:
    # Safe: the core's share never exceeds the exact spectral-norm share. Tight: with one
    # actuator it is that share; with two, its per-actuator bound (sum_a ||h_a|| ||m_a||)
    # stays within 30 %: the matrix step's large gain on the weak actuator is not
    # multiplied by the strong one's path (the product of norms gave 0.32 of 0.93 at 2500 Hz).
    from avc.binding import Controller
    from avc_sim.runner import table_grid

    tau = 0.05
    model = load_model(plant_name)
    plant = build_plant(model, FS, MOUNTING_POINTS, actuators, None, None, None)
    freqs = table_grid(FS, 1024, [f0])
    h = plant.secondary(freqs)
    cfg = ControllerConfig(
        n_sensors=7, n_actuators=len(actuators), algorithm="simo", weights="path", fixed_hz=(f0,), tau_s=tau,
        step_normalisation=step,
    )  # fmt: skip
    a2 = np.sum(np.abs(h[int(np.argmin(np.abs(freqs - f0)))]) ** 2, axis=1)
    nominal_mu = 2.0 / (tau * FS * float(np.sum(np.sqrt(a2) / np.sum(a2) * a2)))
    share = float(Controller(cfg, (freqs, h), enabled=False).status.mu[0]) / nominal_mu
    exact = exact_out_of_band_share(freqs, h, f0, tau, step)
    print(f"\n{actuators} {f0:g} Hz {step}: core share {share:.3f}, exact {exact:.3f}")
    assert share <= exact * (1.0 + 1e-4)
    assert share >= (0.999 if len(actuators) == 1 else 0.7) * exact


def test_two_unequal_actuators_are_within_half_a_db_of_the_optimum_after_3_tau() -> None:
    # The bench's own measurement: the objective in a 20 ms window ending 3 tau_s after
    # control on, against the least-squares optimum of the same window.
    from avc.bench_robustness import convergence

    report = convergence("matrix")
    print(f"\nabove the optimum: {report['above_optimum_db_at_tau']}, step share {report['step_share']}")
    assert report["above_optimum_db_at_tau"]["3"] < 0.5


def test_two_unequal_actuators_converge_with_tau_in_every_direction(model) -> None:
    # P1 and P10 at 2500 Hz with path weights: the two directions of the SIMO update
    # differ about 50-fold in rate. 12 tau_s after control on, the matrix step sits at the
    # least-squares optimum of the objective at every point (the start is 25 dB above it);
    # the scalar step's weak direction is still far from it (its time constant ~50 tau_s).
    from avc.cases import evaluate

    tau = 0.05
    results = {}
    for step in ("matrix", "scalar"):
        cfg = ControllerConfig(
            n_sensors=7, n_actuators=2, algorithm="simo", weights="path", fixed_hz=(2500.0,), tau_s=tau,
            step_normalisation=step,
        )  # fmt: skip
        scenario = Scenario(
            model=model, duration_s=0.3 + 12 * tau + 0.2, control_on_s=0.3, actuators=("P1", "P10"),
            excitation=Excitation(tones=Tones(freqs_hz=(2500.0,), force_n=(3.0,)), broadband=Broadband(0.005)),
            controller=cfg,
        )  # fmt: skip
        case = evaluate(step, scenario, run(scenario), after_window_s=0.2)
        results[step] = max(p["after_db"] - p["optimum_db"] for p in case["points"].values())
    print(f"\nworst point above its optimum 12 tau_s after control on: {results}")
    assert results["matrix"] < 0.5
    assert results["scalar"] > 2.0


def test_bench_sim_reports_the_board_s_frames_and_where_a_sample_s_time_goes() -> None:
    from avc_sim import bench

    report = bench.measure(seconds=0.1, repeats=1)
    samples = int(0.1 * 20000)
    c = report["chip_counters"]
    # The board's bus plan: 8 ADC frames a sample after the power-up (two dummies and the
    # control word), one DAC word per channel and one latch a sample after the first write.
    assert c["adc_frames"] == 8 * samples + 3
    assert c["dac_latches"] == samples + 1 and c["dac_words"] == 2 * (samples + 1)
    assert c["adc_protocol_errors"] == c["dac_protocol_errors"] == c["timing_violations"] == 0
    parts = report["us_per_sample"]
    assert set(parts) == {"plant", "board", "controller", "open_loop"} and parts["plant"] > 0.0


def test_the_plant_alone_follows_its_discrete_modes_and_conditioning_filters(model) -> None:
    """avc_sim_advance_plant against a second implementation: the modal recursion
    z <- lam z + beta u in double precision, y = Re(c z), then scipy's sosfilt."""
    from avc_sim.kernel import KernelSession

    plant = build_plant(model, FS, MOUNTING_POINTS, ("P4", "P10"))
    kp = plant.kernel
    u = np.array([10.0, -4.0])
    steps = (1, 7, 300, 4000)
    session = KernelSession(kp)
    got = []
    for k in range(len(steps)):
        got.append(session.advance_plant(steps[k] - (steps[k - 1] if k else 0), u))
    n = steps[-1]
    forced = kp.beta @ u  # (modes,)
    z = np.zeros(kp.lam.size, dtype=complex)
    raw = np.empty((n, kp.c.shape[0]))
    for k in range(n):
        z = kp.lam * z + forced
        raw[k] = np.real(kp.c @ z)
    expected = signal.sosfilt(kp.sos, raw, axis=0)
    scale = np.abs(expected).max()
    for step, y in zip(steps, got, strict=True):
        # Single precision in the kernel: about 1e-5 of the response (without the filters,
        # or a sample late, the kernel's answer would be 2e-4 to 4e-4 of it away).
        assert np.abs(y - expected[step - 1]).max() <= 3e-5 * scale, step
