"""`avc identify`: the board's own stepped-sine identification of the secondary path
(docs/TOOLS.md section 1) — start it, follow it, read the table back, save and plot it."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from .binding import IdentifySettings
from .link import Board, BoardError
from .link.protocol import C

TIMING = (
    "H: board stepped-sine result, drive u[k] = A cos(theta_k) in amplifier volts around v_dc to the sensor "
    "volts the controller reads at the same sample (bias removed); the controller's own convention"
)


def run(board: Board, settings: IdentifySettings, progress: bool = True) -> tuple[np.ndarray, np.ndarray]:
    config = board.get_config()
    c = config.controller
    board.ident_start(
        actuator=settings.actuator,
        n_actuators=settings.n_actuators,
        log_spacing=1 if settings.log_spacing else 0,
        apply=1 if settings.apply else 0,
        n_points=settings.points,
        f_start_hz=settings.f_start_hz,
        f_stop_hz=settings.f_stop_hz,
        amplitude_v=settings.amplitude_v,
        settle_s=settings.settle_s,
        measure_s=settings.measure_s,
        v_dc=c.v_dc,
        amp_gain=c.amp_gain,
        dac_vref=c.dac_vref,
    )
    expected_s = settings.points * (settings.settle_s + settings.measure_s)
    bar = tqdm(total=settings.points, unit="point", disable=not progress, desc="identify")
    deadline = time.monotonic() + 3 * expected_s + 10
    try:
        while True:
            st = board.ident_status()
            bar.n = st.point
            bar.refresh()
            if st.state == C["AVC_IDENT_DONE"]:
                break
            if st.state != C["AVC_IDENT_RUNNING"]:
                raise BoardError("identify", "aborted", f"stopped after {st.point} of {st.n_points} points")
            if time.monotonic() > deadline:
                raise BoardError(
                    "identify", "timeout", f"{st.point} of {st.n_points} points after {3 * expected_s:.0f} s"
                )
            time.sleep(0.1)
    except BaseException:
        # Given up here (a timeout, Ctrl-C): stop the board's sweep too, so that it drives
        # the actuator no longer and takes the next identification.
        try:
            board.control("stop")
        except BoardError:
            pass
        raise
    finally:
        bar.close()
    if settings.apply:
        # The board hands the table to the controller at the next main-loop pass.
        for _ in range(50):
            result = board.ident_status().apply_result
            if result != 0:
                break
            time.sleep(0.05)
        if result == C["AVC_IDENT_APPLY_NO_CONTROLLER"]:
            raise BoardError("identify", "state", "--apply: no configured controller of this table's shape")
        if result < 0:
            from .native import ffi, lib

            raise BoardError("identify", "config", f"the controller refused the table: "
                             f"{ffi.string(lib.avc_error_name(-result)).decode()}")  # fmt: skip
        if result == 0:
            raise BoardError("identify", "timeout", "--apply: the controller did not take the table")
    return board.read_table(C["AVC_TABLE_SECONDARY"])


def save(
    path: str | Path,
    freqs_hz: np.ndarray,
    h: np.ndarray,
    fs_hz: float,
    sensor_channel: list[int],
    sensor_names: list[str] | None = None,
    actuator_names: list[str] | None = None,
    bus_pipeline: bool = False,
) -> None:
    arrays: dict[str, Any] = {
        "freqs_hz": freqs_hz,
        "H": h,
        "fs_hz": fs_hz,
        "bus_pipeline": np.bool_(bus_pipeline),  # its loop latency: 2 samples more when true
        "sensor_channel": np.array(sensor_channel),
        "timing": TIMING,
    }
    if sensor_names is not None:
        arrays["sensor_names"] = np.array(sensor_names)
    if actuator_names is not None:
        arrays["actuator_names"] = np.array(actuator_names)
    np.savez_compressed(path, **arrays)


def plot(
    path: str | Path,
    freqs_hz: np.ndarray,
    h: np.ndarray,
    sensor_names: list[str],
    actuator_names: list[str],
    title: str = "on-board identification",
) -> None:
    """Bode plot of every measured path, named sensor / actuator. A stepped sine has no
    coherence; `avc frf` on a noise recording gives one."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_mag, ax_ph) = plt.subplots(2, 1, sharex=True, figsize=(9, 6.5))
    measured = [a for a in range(h.shape[2]) if np.any(h[:, :, a])]
    for a in measured:
        for s in range(h.shape[1]):
            label = f"{sensor_names[s] if s < len(sensor_names) else f's{s}'} / "
            label += actuator_names[a] if a < len(actuator_names) else f"a{a}"
            ax_mag.semilogx(freqs_hz, 20 * np.log10(np.abs(h[:, s, a]) + 1e-30), lw=0.8, label=label)
            ax_ph.semilogx(freqs_hz, np.degrees(np.unwrap(np.angle(h[:, s, a]))), lw=0.8)
    ax_mag.set_ylabel("|H| (dB re 1 sensor V per amplifier V)")
    ax_ph.set_ylabel("phase (deg, unwrapped)")
    ax_ph.set_xlabel("frequency (Hz)")
    ax_mag.set_title(f"{title}: {freqs_hz.size} points, {freqs_hz[0]:.0f}-{freqs_hz[-1]:.0f} Hz (stepped sine)")
    ax_mag.legend(fontsize=7, ncol=3)
    for ax in (ax_mag, ax_ph):
        ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
