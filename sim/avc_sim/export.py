"""FRF export for the other tools (placement, controller tables, identification checks).

npz keys:
  freqs_hz        (F,)            frequency grid
  fs_hz           ()              loop rate the discrete paths belong to
  point_names     (P,)            sensor-capable points (mounting points and EOL)
  point_housing   (P,)            "clutch" | "transverse"
  candidate_names (C,)            actuator candidate positions
  candidate_housing (C,)
  secondary       (F, P, C)       sensor volts per actuator volt, candidate c alone mounted
  primary         (F, P)          sensor volts per newton of gear-mesh force of `gear`
                                  (its pattern at the model's excitation points, the
                                  bearings or the mesh points, unit amplitude), bare
                                  structure (no actuator mounted)
  gear            ()              gear of the primary path
  primary_candidates (F, C)       metres per newton of the same mesh force at each candidate
                                  point, bare structure
  receptance_points_candidates (F, P, C)  sensor volts per newton of force at a candidate
                                  point, bare structure
  receptance_candidates (F, C, C) metres per newton between candidate points, bare structure
  mount_stiffness (F, C)          N/m: the passive dynamic stiffness a candidate's actuator
                                  (voltage at zero) adds at its point (the joint force on
                                  the housing is T V - Z x); with these a set S mounted turns
                                  the primary into d_P - R_PS Z (I + G_SS Z)^-1 d_S
  modes_freqs_hz, modes_damping   the model's modes
  timing          ()              the timing convention below, as text

Timing convention of `secondary`: the discrete-time path the controller sees, from the
actuator voltage commanded at sample k (held by the DAC until k + 1) to the sensor
volts the ADC reads at sample k + 1 and later: zero-order hold, amplifier, actuator
coupled to the housing, sensor chain, one sample of loop latency (three with
bus_pipeline, which the file records). A tone
u[k] = Re(U e^{j w k T}) gives sensor[k] = Re(secondary(w) U e^{j w k T}).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .actuator import JOINTS, mount_stiffness
from .model import ModalModel
from .plant import continuous_modal, coupled_state_space
from .runner import build_plant
from .sensor import SensorChain

TIMING = (
    "secondary: actuator volts commanded at sample k (zero-order hold) to ADC sensor volts, "
    "u[k] = Re(U e^{jwkT}) -> y[k] = Re(H U e^{jwkT}); includes DAC hold, amplifier, coupled actuator, "
    "sensor chain and one sample of loop latency (three with the board's pipelined buses: key bus_pipeline)"
)


def sensor_points(model: ModalModel) -> list[str]:
    return [p.name for p in model.points if p.kind in ("sensor", "reference")]


def export_frf(
    model: ModalModel,
    path: str | Path,
    fs_hz: float = 20000.0,
    freqs_hz: np.ndarray | None = None,
    gear: int = 3,
    chain: SensorChain | None = None,
    progress: bool = False,
    bus_pipeline: bool = False,
) -> dict[str, np.ndarray]:
    """progress: a tqdm bar over the candidates (each a coupled plant of its own), on stderr.
    bus_pipeline: the path as a board with pipelined buses sees it (two samples more)."""
    from tqdm import tqdm

    chain = chain or SensorChain()
    freqs = np.linspace(100.0, 0.45 * fs_hz, 2048) if freqs_hz is None else np.asarray(freqs_hz, dtype=float)
    model.need("sensor", "an FRF export")
    model.need(model.excitation_kind, "the primary path of an FRF export")
    points = sensor_points(model)
    candidates = model.need("candidate", "an FRF export")
    secondary = np.empty((freqs.size, len(points), len(candidates)), dtype=complex)
    for c, name in enumerate(tqdm(candidates, desc="plant export", unit="candidate", disable=not progress)):
        plant = build_plant(model, fs_hz, tuple(points), (name,), chain)
        secondary[:, :, c] = plant.secondary(freqs, bus_pipeline=bus_pipeline)[:, :, 0]
    bare = coupled_state_space(model, [])
    response = continuous_modal(bare, model.indices(points), model.indices(model.excitation_points))
    pattern = model.gears.bearing_load[gear - 1]
    volts_per_m = chain.volts_per_m * chain.response(freqs, fs_hz)
    primary = (response.frf(freqs) @ pattern) * volts_per_m[:, None]
    # What mounting a candidate set does to the primary (FRF-based coupling on the host).
    primary_candidates = model.receptance(freqs, candidates, model.excitation_points) @ pattern
    receptance_points = model.receptance(freqs, points, candidates) * volts_per_m[:, None, None]
    receptance_candidates = model.receptance(freqs, candidates, candidates)
    stiffness = np.stack([mount_stiffness(freqs, joint=JOINTS[model.housing(c)]) for c in candidates], axis=1)
    data = {
        "freqs_hz": freqs,
        "fs_hz": np.float64(fs_hz),
        "bus_pipeline": np.bool_(bus_pipeline),
        "point_names": np.array(points),
        "point_housing": np.array([model.housing(p) for p in points]),
        "candidate_names": np.array(candidates),
        "candidate_housing": np.array([model.housing(c) for c in candidates]),
        "secondary": secondary,
        "primary": primary,
        "gear": np.int64(gear),
        "primary_candidates": primary_candidates,
        "receptance_points_candidates": receptance_points,
        "receptance_candidates": receptance_candidates,
        "mount_stiffness": stiffness,
        "modes_freqs_hz": model.freqs_hz,
        "modes_damping": model.damping,
        "timing": np.array(TIMING),
    }
    np.savez_compressed(path, **data)
    return data
