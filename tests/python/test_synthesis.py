"""The disturbance synthesis in pieces: phases against the exact formula, the pieces
against one piece of the whole run, the broadband noise against the cross-spectrum white
force gives through the response, and a failing piece against the run that waits for it."""

from __future__ import annotations

import os
import signal as signal_module
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from avc_sim import runner
from avc_sim.drift import Drift
from avc_sim.excitation import (
    Broadband,
    BroadbandNoise,
    DisplacementSynthesis,
    Excitation,
    GearMesh,
    RpmProfile,
    Tones,
    excitation_phases,
    tone_carriers,
)
from avc_sim.kernel import KernelSession
from avc_sim.model import load_model
from avc_sim.runner import MOUNTING_POINTS, PrimaryVolts, Scenario, build_plant, run
from avc_sim.sensor import SensorChain

FS = 20000.0


@pytest.fixture(scope="module")
def model():
    return load_model()


@pytest.fixture(scope="module")
def plant(model):
    return build_plant(model, FS, MOUNTING_POINTS + ("EOL",), ("P10",))


def test_tone_carriers_keep_the_exact_phase_deep_into_a_long_run() -> None:
    freqs = np.array([1958.0, 2936.0, 4056.7])
    start, count = 9_999_000, 5000  # about 500 s into a run, across several blocks
    got = tone_carriers(freqs, FS, start, count, block=1024)
    assert got.shape == (count, freqs.size)
    # The phase itself is only as exact as 2 pi f k / fs in doubles: k w is 3e7 rad here.
    assert np.abs(got - exact_phasors(freqs, start, count)).max() < 2e-8
    assert np.abs(tone_carriers(freqs, FS, 0, 3000) - exact_phasors(freqs, 0, 3000)).max() < 1e-12


def exact_phasors(freqs: np.ndarray, start: int, count: int) -> np.ndarray:
    """e^{j 2 pi f k / fs}, each phase reduced modulo whole periods in integers first
    (f and fs in tenths of a hertz are whole numbers)."""
    k = np.arange(start, start + count, dtype=np.int64)
    tenths = np.round(freqs * 10).astype(np.int64)
    cycles = (np.outer(k, tenths) % int(FS * 10)) / (FS * 10)
    return np.exp(2j * np.pi * cycles)


def test_steady_tones_are_the_response_to_their_forces(model, plant) -> None:
    """Re(F H(f) p e^{j 2 pi f t}) summed over the tones, H the continuous response at the
    excitation points and p each tone's seeded phase on its gear's load pattern."""
    tones = Tones(freqs_hz=(1958.0, 2500.0, 4056.0), force_n=(3.0, 1.0, 2.0), gear=2)
    exc = Excitation(tones=tones, broadband=None, seed=5)
    n, start = 30000, 25000
    y = DisplacementSynthesis(model, plant.primary_response, exc, FS, n).next(n)
    phases = excitation_phases(model, exc.seed + 1, 3)
    t = np.arange(n) / FS
    expected = np.zeros_like(y)
    for i, (f, force) in enumerate(zip(tones.freqs_hz, tones.force_n, strict=True)):
        pattern = model.gears.bearing_load[tones.gear - 1] * np.exp(1j * phases[i])
        h = plant.primary_response.frf(np.array([f]))[0] @ pattern
        expected += np.real(force * h[None, :] * np.exp(2j * np.pi * f * t)[:, None])
    assert np.abs(y[start:] - expected[start:]).max() <= 1e-9 * np.abs(expected).max()


def test_a_tone_at_or_above_nyquist_is_refused_not_aliased(model, plant) -> None:
    exc = Excitation(tones=Tones(freqs_hz=(2500.0, 12000.0)), broadband=None)
    with pytest.raises(ValueError, match="12000 Hz is outside 0 .. 10000 Hz"):
        DisplacementSynthesis(model, plant.primary_response, exc, FS, 100)


def test_tones_take_three_newtons_each_unless_told_and_one_force_per_tone() -> None:
    assert Tones(freqs_hz=(2500.0,)).force_n == (3.0,)
    assert Tones().force_n == (3.0,) * len(Tones().freqs_hz)
    with pytest.raises(ValueError, match="force_n has 1 values for 2 tones"):
        Tones(freqs_hz=(2500.0, 4056.0), force_n=(1.0,))


EXCITATIONS = {
    "tones and noise": (Excitation(tones=Tones(), broadband=Broadband(0.02)), None),
    "run-up with a gear change": (
        Excitation(
            mesh=GearMesh(gear=3, torque_nm=150.0),
            rpm=RpmProfile((0.0, 3.0), (1000.0, 5000.0)),
            gear_changes=((1.7, 4),),
            broadband=Broadband(0.01),
        ),
        None,
    ),
    "drifting plant": (
        Excitation(
            mesh=GearMesh(gear=3), rpm=RpmProfile.steady(3000.0), tones=Tones(freqs_hz=(2500.0,), force_n=(3.0,))
        ),
        Drift(start_s=0.2, duration_s=1.5, frequency_percent=-2.0, damping_percent=10.0),
    ),
}


@pytest.mark.parametrize("name", list(EXCITATIONS))
def test_pieces_join_to_the_whole_run(model, plant, name) -> None:
    exc, drift = EXCITATIONS[name]
    n = 60000
    cuts = [0, 1, 997, 16384, 16385, 40000, n]  # inside and on the noise's blocks
    whole = DisplacementSynthesis(model, plant.primary_response, exc, FS, n, drift=drift).next(n)
    synthesis = DisplacementSynthesis(model, plant.primary_response, exc, FS, n, drift=drift)
    pieces = np.concatenate([synthesis.next(b - a) for a, b in zip(cuts, cuts[1:], strict=False)])
    assert np.abs(whole).max() > 0
    assert np.abs(pieces - whole).max() <= 1e-9 * np.abs(whole).max()
    # In volts: the sensor noise's generator carries over.
    volts_whole = PrimaryVolts(plant, exc, n, drift=drift).next(n)
    volts = PrimaryVolts(plant, exc, n, drift=drift)
    volts_pieces = np.concatenate([volts.next(b - a) for a, b in zip(cuts, cuts[1:], strict=False)])
    assert np.abs(volts_pieces - volts_whole).max() <= 1e-6 * np.abs(volts_whole).max()


def test_broadband_noise_has_the_cross_spectrum_of_white_force_through_the_response(plant) -> None:
    force_rms, n = 0.5, 400_000
    y = BroadbandNoise(plant.primary_response, force_rms, FS, seed=4).next(n)
    freqs, s01 = signal.csd(y[:, 0], y[:, 3], fs=FS, nperseg=2048)
    _, s00 = signal.welch(y[:, 0], fs=FS, nperseg=2048)
    band = (freqs > 1500.0) & (freqs < 5000.0)
    h = plant.primary_response.frf(freqs[band])  # (F, out, inputs)
    # White force of variance sigma^2 per sample at each input, independent: one-sided
    # density 2 sigma^2 / fs, so S_ab = 2 sigma^2 / fs sum_i H_ai conj(H_bi).
    density = 2.0 * force_rms**2 / FS
    expected_00 = density * np.sum(np.abs(h[:, 0, :]) ** 2, axis=1)
    expected_01 = density * np.sum(h[:, 0, :] * np.conj(h[:, 3, :]), axis=1)
    # Band averages: each bin carries ~1 / sqrt(390 segments) of estimation error.
    assert np.mean(s00[band]) == pytest.approx(np.mean(expected_00), rel=0.05)
    # scipy's csd is conj(X_0) X_3, the conjugate of the convention above.
    assert np.abs(np.sum(np.conj(s01[band]) - expected_01)) < 0.1 * np.sum(np.abs(expected_01))


def test_the_noise_is_conditioned_per_output_as_its_spectrum_times_the_filter(plant) -> None:
    # One block (16384 samples): the filtered noise is the unfiltered one, same seed, with
    # each output's spectrum multiplied by its own gain (distinct per output here, so a
    # gain on the wrong axis shows).
    n, force, seed = 1 << 14, 0.5, 4
    freqs = np.fft.rfftfreq(n, 1.0 / FS)
    n_out = plant.primary_response.c.shape[0]

    def gains(f: np.ndarray) -> np.ndarray:
        return (1.0 + np.arange(n_out))[None, :] * np.exp(-2j * np.pi * f[:, None] * (1 + np.arange(n_out)) / FS)

    bare = BroadbandNoise(plant.primary_response, force, FS, seed).next(n)
    filtered = BroadbandNoise(plant.primary_response, force, FS, seed, output_filter=gains).next(n)
    expected = np.fft.irfft(np.fft.rfft(bare, axis=0) * gains(freqs), n=n, axis=0)
    assert np.abs(filtered - expected).max() < 1e-5 * np.abs(expected).max()
    # A run's disturbance: the same noise through the chain (its own noise off, no tones).
    chain = SensorChain(noise_v_rms=0.0)
    quiet = build_plant(load_model(), FS, MOUNTING_POINTS + ("EOL",), ("P10",), chain)
    exc = Excitation(broadband=Broadband(force))
    volts = PrimaryVolts(quiet, exc, n).next(n)
    noise = BroadbandNoise(quiet.primary_response, force, FS, exc.seed + 2).next(n)
    in_chain = np.fft.irfft(
        np.fft.rfft(noise, axis=0) * (chain.volts_per_m * chain.response(freqs, FS))[:, None], n=n, axis=0
    )
    assert np.abs(volts - in_chain).max() < 1e-5 * np.abs(in_chain).max()


@pytest.mark.parametrize(("fs", "match_hz"), [(20000.0, 2500.0), (5000.0, 2000.0)])
def test_the_conditioning_is_the_analog_chain_at_its_match_frequency(fs, match_hz) -> None:
    # The bilinear transform pre-warped at the match frequency gives the analog chain
    # there exactly, H_c(s) = w1 w2 s / ((s + w1)(s + w2)(s + w_hp)); at 5 kHz the study's
    # 2500 Hz is Nyquist itself, where the warping diverges, so the match is 0.4 fs.
    chain = SensorChain()
    corners = chain.corners_hz
    w1, w2, w_hp = (2 * np.pi * corners[k] for k in ("input_lowpass", "antialias_lowpass", "charge_amp_highpass"))
    s = 2j * np.pi * match_hz
    analog = w1 * w2 * s / ((s + w1) * (s + w2) * (s + w_hp))
    assert chain.response(np.array([match_hz]), fs)[0] == pytest.approx(analog, rel=1e-9)
    assert np.all(np.isfinite(chain.response(np.linspace(0.0, fs / 2, 257), fs)))


@pytest.mark.parametrize("case", ["tones", "run-up"])
def test_the_primary_volts_are_the_displacement_through_the_conditioning_filters(model, case) -> None:
    # The frequency-domain conditioning against the chain's filters run in time on the
    # displacement, once their start from rest has decayed (the charge amplifier's
    # high-pass: 10 ms; 0.2 s is twenty of them).
    chain = SensorChain(noise_v_rms=0.0)
    plant = build_plant(model, FS, MOUNTING_POINTS, ("P10",), chain)
    exc = (
        Excitation(tones=Tones(), broadband=None)
        if case == "tones"
        else Excitation(mesh=GearMesh(gear=3), rpm=RpmProfile((0.0, 1.0), (3000.0, 3300.0)), broadband=None)
    )
    n = 20000
    volts = PrimaryVolts(plant, exc, n).next(n)
    x = DisplacementSynthesis(model, plant.primary_response, exc, FS, n).next(n)
    in_time = signal.sosfilt(chain.sos(FS), x * chain.volts_per_m, axis=0)
    settled = slice(4000, n)
    # A sweep takes the filters' steady response at its instantaneous frequency, as it
    # takes the structure's: at 10 % a second that is 1.2e-3 of its level off.
    tolerance = 2e-6 if case == "tones" else 2e-3
    assert np.abs(volts[settled] - in_time[settled]).max() < tolerance * np.abs(in_time[settled]).max()


def test_a_failing_piece_stops_the_run_with_its_error_and_leaves_no_worker(model, monkeypatch) -> None:
    made = {"pieces": 0}
    original = PrimaryVolts.next

    def failing(self, count):
        made["pieces"] += 1
        if made["pieces"] == 3:
            raise FloatingPointError("piece 3 failed")
        return original(self, count)

    monkeypatch.setattr(runner.PrimaryVolts, "next", failing)
    with pytest.raises(FloatingPointError, match="piece 3 failed"):
        run(Scenario(model=model, duration_s=3.0), chunk_s=0.5)
    assert made["pieces"] == 3  # the pieces after the failed one were not made
    assert not workers()


def workers() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name.startswith("avc-primary")]


def test_an_error_in_the_loop_cancels_the_pieces_not_started_and_joins_the_worker(model, monkeypatch) -> None:
    made = {"pieces": 0}
    slow_piece = PrimaryVolts.next

    def slow(self, count):
        made["pieces"] += 1
        time.sleep(0.05)  # the worker is busy with a piece when the loop fails
        return slow_piece(self, count)

    ran = {"pieces": 0}
    kernel_run = KernelSession.run

    def failing_kernel(self, *args, **kwargs):
        ran["pieces"] += 1
        if ran["pieces"] == 2:
            raise RuntimeError("the kernel failed")
        return kernel_run(self, *args, **kwargs)

    monkeypatch.setattr(runner.PrimaryVolts, "next", slow)
    monkeypatch.setattr(KernelSession, "run", failing_kernel)
    with pytest.raises(RuntimeError, match="the kernel failed"):
        run(Scenario(model=model, duration_s=3.0), chunk_s=0.1)
    assert not workers()  # joined: no piece still being made
    assert made["pieces"] < 10  # of 30: the rest never started


def test_a_restart_at_the_last_sample_leaves_no_empty_piece(model) -> None:
    n = int(FS)
    result = run(Scenario(model=model, duration_s=1.0, restart_s=(0.99999,)), drive=np.zeros((n, 1), np.float32))
    assert result.sensor_volts.shape == result.primary_volts.shape == (n, len(MOUNTING_POINTS))


def test_the_kernel_storage_is_at_its_alignment(plant) -> None:
    from avc.native import ffi
    from avc_sim.kernel import sim_lib

    session = KernelSession(plant.kernel)
    assert int(ffi.cast("uintptr_t", session._ptr)) % int(sim_lib.avc_sim_align()) == 0


def test_making_the_disturbance_beside_the_loop_or_before_it_gives_one_result(model) -> None:
    scenario = Scenario(model=model, duration_s=1.5, control_on_s=0.2)
    beside = run(scenario, chunk_s=0.1)
    before = run(scenario, chunk_s=0.1, disturbance_beside_loop=False)
    assert np.abs(beside.sensor_volts).max() > 0
    np.testing.assert_array_equal(beside.sensor_volts, before.sensor_volts)
    np.testing.assert_array_equal(beside.coefficients, before.coefficients)


def test_ctrl_c_while_the_pieces_are_made_before_the_loop_joins_the_worker(model, monkeypatch) -> None:
    slow_piece = PrimaryVolts.next

    def slow(self, count):
        time.sleep(0.05)
        return slow_piece(self, count)

    monkeypatch.setattr(runner.PrimaryVolts, "next", slow)
    timer = threading.Timer(0.3, os.kill, (os.getpid(), signal_module.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            run(Scenario(model=model, duration_s=3.0), chunk_s=0.1, disturbance_beside_loop=False)
    finally:
        timer.cancel()
    assert not workers()


def load_text(tmp_path, text: str):
    from avc.scenario import load

    path = tmp_path / "scenario.toml"
    path.write_text(text)
    return load(str(path)).scenario


RUNUP_STEP = """
[run]
duration_s = 1.5
control_on_s = 0.2
[excitation]
gear = 3
rpm_profile = [[0, 1000], [0.5, 4000], [0.5, 2000], [1.5, 3000]]
broadband_n_rms = 0.0
[controller]
algorithm = "simo"
orders = [1, 2]
tau_s = 0.05
"""


def test_a_changing_speed_gives_one_result_whatever_the_pieces(tmp_path) -> None:
    """The host's rpm reaches the controller every 20 samples of the run, not of a piece."""
    scenario = load_text(tmp_path, RUNUP_STEP)
    whole = run(scenario)
    for chunk_s in (0.0123, 0.001):
        cut = run(scenario, chunk_s=chunk_s)
        np.testing.assert_array_equal(cut.sensor_volts, whole.sensor_volts)
        np.testing.assert_array_equal(cut.actuator_volts, whole.actuator_volts)


TACH_60 = """
[run]
duration_s = 1.0
control_on_s = 0.1
[excitation]
rpm = 17000
[speed]
source = "tach"
tach_pulses_per_rev = 60
[controller]
algorithm = "simo"
orders = [1]
mesh = "final"
"""


def test_a_fast_tachometer_fits_its_schedule_and_a_scenario_run_twice_gives_one_result(tmp_path) -> None:
    # 17 000 edges per second: more than the virtual schedule's 8192 in a 0.5 s piece.
    scenario = load_text(tmp_path, TACH_60)
    first = run(scenario)
    status = first.speed_status
    assert status["events"] > 16000 and status["dropped"] == 0 and status["lost"] == 0
    assert status["rpm"] == pytest.approx(17000.0, rel=0.01)
    second = run(scenario)  # the bench's jittered edges again from their seed
    np.testing.assert_array_equal(first.sensor_volts, second.sensor_volts)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"duration_s": 0.0}, "duration_s"),
        ({"duration_s": float("nan")}, "duration_s"),
        ({"coefficient_decimation": 0}, "coefficient_decimation"),
        ({"sensors": MOUNTING_POINTS + ("EOL", "P1")}, "sensors"),
    ],
)
def test_what_a_run_cannot_work_with_is_refused_in_one_line(model, change, field) -> None:
    with pytest.raises(ValueError, match=f"^{field}: expected"):
        run(replace(Scenario(model=model, duration_s=0.1), **change))


def test_a_drive_of_the_wrong_length_is_refused(model) -> None:
    with pytest.raises(ValueError, match=r"^drive: expected 2000 samples x 1 actuators, got \(10, 1\)"):
        run(Scenario(model=model, duration_s=0.1), drive=np.zeros((10, 1), np.float32))
    with pytest.raises(ValueError, match="^chunk_s: expected"):
        run(Scenario(model=model, duration_s=0.1), chunk_s=float("inf"))
