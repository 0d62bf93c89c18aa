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
                                  (its bearing pattern, unit amplitude), bare housing
  gear            ()              gear of the primary path
  modes_freqs_hz, modes_damping   the model's modes
  timing          ()              the timing convention below, as text

Timing convention of `secondary`: the discrete-time path the controller sees, from the
actuator voltage commanded at sample k (held by the DAC until k + 1) to the sensor
volts the ADC reads at sample k + 1 and later: zero-order hold, amplifier, actuator
coupled to the housing, sensor chain, one sample of loop latency. A tone
u[k] = Re(U e^{j w k T}) gives sensor[k] = Re(secondary(w) U e^{j w k T}).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .model import ModalModel
from .plant import continuous_modal, coupled_state_space
from .runner import build_plant
from .sensor import SensorChain

TIMING = (
    "secondary: actuator volts commanded at sample k (zero-order hold) to ADC sensor volts, "
    "u[k] = Re(U e^{jwkT}) -> y[k] = Re(H U e^{jwkT}); includes DAC hold, amplifier, coupled actuator, "
    "sensor chain and one sample of loop latency"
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
) -> dict[str, np.ndarray]:
    """progress: a tqdm bar over the candidates (each a coupled plant of its own), on stderr."""
    from tqdm import tqdm

    chain = chain or SensorChain()
    freqs = np.linspace(100.0, 0.45 * fs_hz, 2048) if freqs_hz is None else np.asarray(freqs_hz, dtype=float)
    model.need("sensor", "an FRF export")
    model.need("bearing", "the primary path of an FRF export")
    points = sensor_points(model)
    candidates = model.need("candidate", "an FRF export")
    secondary = np.empty((freqs.size, len(points), len(candidates)), dtype=complex)
    for c, name in enumerate(tqdm(candidates, desc="plant export", unit="candidate", disable=not progress)):
        plant = build_plant(model, fs_hz, tuple(points), (name,), chain)
        secondary[:, :, c] = plant.secondary(freqs)[:, :, 0]
    bare = coupled_state_space(model, [])
    response = continuous_modal(bare, model.indices(points), model.indices(model.bearings))
    pattern = model.gears.bearing_load[gear - 1]
    primary = (response.frf(freqs) @ pattern) * (chain.volts_per_m * chain.response(freqs, fs_hz))[:, None]
    data = {
        "freqs_hz": freqs,
        "fs_hz": np.float64(fs_hz),
        "point_names": np.array(points),
        "point_housing": np.array([model.housing(p) for p in points]),
        "candidate_names": np.array(candidates),
        "candidate_housing": np.array([model.housing(c) for c in candidates]),
        "secondary": secondary,
        "primary": primary,
        "gear": np.int64(gear),
        "modes_freqs_hz": model.freqs_hz,
        "modes_damping": model.damping,
        "timing": np.array(TIMING),
    }
    np.savez_compressed(path, **data)
    return data
