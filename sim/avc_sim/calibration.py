"""A simulated MFC calibration campaign: the reference accelerometer beside the MFC at
a mounting point, both recorded while the gearbox runs up (the study's campaign: 24 run-ups,
2 points x 3 gears x 4 torques).

The accelerometer is piezoelectric with its own resonance (17 kHz for the study's
sensor): volts = S (j w)^2 / (1 - (f/f_r)^2 + 2 j zeta f/f_r) x displacement. The MFC
goes through the conditioning chain (sensor.SensorChain). Both see the same vibration:
the same forces through the same plant, with independent electrical noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .excitation import Broadband, DisplacementSynthesis, Excitation, GearMesh, RpmProfile
from .model import ModalModel, load_model
from .runner import build_plant
from .sensor import SensorChain, conditioning_filter


@dataclass(frozen=True)
class Accelerometer:
    resonance_hz: float = 17e3
    damping: float = 0.02
    sensitivity_v_per_ms2: float = 1.02e-3  # 10 mV/g
    noise_v_rms: float = 20e-6

    def response(self, freqs_hz: np.ndarray) -> np.ndarray:
        """Volts per metre of displacement."""
        f = np.asarray(freqs_hz, dtype=float)
        r = f / self.resonance_hz
        return self.sensitivity_v_per_ms2 * (2j * np.pi * f) ** 2 / (1 - r**2 + 2j * self.damping * r)


def campaign_run(
    model: ModalModel,
    points: tuple[str, ...],
    gear: int,
    torque_nm: float,
    seconds: float,
    fs_hz: float = 20000.0,
    rpm: tuple[float, float] = (1000.0, 5000.0),
    chain: SensorChain | None = None,
    accel: Accelerometer | None = None,
    seed: int = 1,
) -> dict[str, np.ndarray]:
    """One run-up: MFC volts (as the ADC reads them, bias removed) and accelerometer volts."""
    chain = chain or SensorChain()
    accel = accel or Accelerometer()
    plant = build_plant(model, fs_hz, points, ("P10",), chain)
    n = int(seconds * fs_hz)
    exc = Excitation(
        mesh=GearMesh(gear=gear, torque_nm=torque_nm),
        rpm=RpmProfile((0.0, seconds), rpm),
        broadband=Broadband(0.05),
        seed=seed,
    )

    mfc = conditioning_filter(chain, fs_hz, len(points))

    def acc(f: np.ndarray) -> np.ndarray:
        return np.repeat(accel.response(f)[:, None], len(points), axis=1)

    rng = np.random.default_rng(seed + 100)
    v_mfc = DisplacementSynthesis(model, plant.primary_response, exc, fs_hz, n, output_filter=mfc).next(n)
    v_acc = DisplacementSynthesis(model, plant.primary_response, exc, fs_hz, n, output_filter=acc).next(n)
    v_mfc += chain.noise_v_rms * rng.standard_normal(v_mfc.shape)
    v_acc += accel.noise_v_rms * rng.standard_normal(v_acc.shape)
    return {"mfc": v_mfc.astype(np.float32), "acc": v_acc.astype(np.float32)}


def write_campaign(
    out: Path,
    model: str | Path | None = None,
    points: tuple[str, ...] = ("MPB1", "MPF2"),
    gears: tuple[int, ...] = (1, 2, 3),
    torques: tuple[float, ...] = (50.0, 100.0, 150.0, 200.0),
    seconds: float = 20.0,
    fs_hz: float = 20000.0,
    progress: bool = True,
    separate_fs_hz: float | None = None,
) -> list[Path]:
    """One npz per run (gear x torque), in the simulator's recording layout plus
    accel_volts: sensor_names, sensor_volts (MFC), accel_volts, fs_hz, gear, torque_nm.

    separate_fs_hz: the accelerometer recorded apart instead, on a second system at that
    rate (the same gearbox and run-up, its own electrical noise and samples): MFC runs
    mfc_g*_t*.npz at fs_hz and accelerometer runs acc_g*_t*.npz (an `avc record`-style
    channel layout), each with its own rpm channel."""
    m = load_model(model) if not isinstance(model, ModalModel) else model
    out.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    runs = [(g, t) for g in gears for t in torques]
    accel = Accelerometer()
    for k, (gear, torque) in enumerate(tqdm(runs, disable=not progress, desc="campaign")):
        if separate_fs_hz is not None:
            files += write_separate_run(out, m, points, gear, torque, seconds, fs_hz, separate_fs_hz, 10 + k, accel)
            continue
        data = campaign_run(m, points, gear, torque, seconds, fs_hz, seed=10 + k, accel=accel)
        path = out / f"run_g{gear}_t{int(torque)}.npz"
        np.savez_compressed(
            path,
            fs_hz=fs_hz,
            sensor_names=np.array(points),
            sensor_volts=data["mfc"],
            accel_volts=data["acc"],
            actuator_names=np.array([], dtype=str),
            actuator_volts=np.zeros((data["mfc"].shape[0], 0), np.float32),
            gear=gear,
            torque_nm=torque,
            accel_sensitivity_v_per_ms2=accel.sensitivity_v_per_ms2,
        )
        files.append(path)
    return files


def write_separate_run(
    out: Path,
    model: ModalModel,
    points: tuple[str, ...],
    gear: int,
    torque: float,
    seconds: float,
    mfc_fs_hz: float,
    acc_fs_hz: float,
    seed: int,
    accel: Accelerometer,
) -> list[Path]:
    """The same run-up recorded twice: the MFC at mfc_fs_hz, the accelerometer at acc_fs_hz."""
    rpm_range = (1000.0, 5000.0)
    mfc = campaign_run(model, points, gear, torque, seconds, mfc_fs_hz, rpm_range, seed=seed, accel=accel)["mfc"]
    acc = campaign_run(model, points, gear, torque, seconds, acc_fs_hz, rpm_range, seed=seed, accel=accel)["acc"]

    def rpm(n: int, fs: float) -> np.ndarray:
        return (rpm_range[0] + (rpm_range[1] - rpm_range[0]) * np.arange(n) / fs / seconds).astype(np.float32)

    mfc_path = out / f"mfc_g{gear}_t{int(torque)}.npz"
    np.savez_compressed(
        mfc_path, fs_hz=mfc_fs_hz, sensor_names=np.array(points), sensor_volts=mfc,
        rpm=rpm(mfc.shape[0], mfc_fs_hz), gear=gear, torque_nm=torque,
    )  # fmt: skip
    acc_path = out / f"acc_g{gear}_t{int(torque)}.npz"
    names = [f"acc:{p}" for p in points] + ["rpm"]
    np.savez_compressed(
        acc_path, fs_hz=acc_fs_hz, channel_names=np.array(names),
        volts=np.column_stack([acc, rpm(acc.shape[0], acc_fs_hz)]).astype(np.float32),
        units=np.array(["V (accelerometer)"] * len(points) + ["1/min"]), gear=gear, torque_nm=torque,
        accel_sensitivity_v_per_ms2=accel.sensitivity_v_per_ms2,
    )  # fmt: skip
    return [mfc_path, acc_path]
