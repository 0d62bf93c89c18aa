"""`avc demo` (until the gearbox simulator lands): the firmware core in closed loop.

A seeded narrowband stand-in for the study's test case: seven mounting-point sensors,
one actuator, a 2500 Hz tone. Each path is a gain and a delay of a few samples, so
nearby sensors have similar phases and far ones differ by more than 90 degrees (the
situation that needs signed mixing). Each case runs the real C++ controller sample by
sample against it and is reported next to the least-squares optimum of its objective.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from tqdm import tqdm

from .controller import Controller, ControllerConfig

FS_HZ = 20000.0
TONE_HZ = 2500.0
SENSORS = ("MPF1", "MPF2", "MPF3", "MPB1", "MPB2", "MPB3", "MPB4")
CLUTCH = (0, 1, 2)
TRANSVERSE = (3, 4, 5, 6)


@dataclass
class NarrowbandPlant:
    """e_s[k] = d_s[k] + sum_a g_sa u_a[k - D_sa]: gain and whole-sample delay per path."""

    gain: np.ndarray  # (ns, na)
    delay: np.ndarray  # (ns, na), samples >= 1
    disturbance: np.ndarray  # (ns,) complex phasors at TONE_HZ

    def response(self, f_hz: float) -> np.ndarray:
        """Frequency response (ns, na) that the controller sees (the loop delay included)."""
        return self.gain * np.exp(-2j * np.pi * f_hz * self.delay / FS_HZ)

    def disturbance_samples(self, n: int) -> np.ndarray:
        k = np.arange(n)
        return np.real(self.disturbance[None, :] * np.exp(2j * np.pi * TONE_HZ * k / FS_HZ)[:, None])


def study_like_plant(seed: int = 2500) -> NarrowbandPlant:
    rng = np.random.default_rng(seed)
    ns = len(SENSORS)
    # Transverse case more compliant: larger gains; delays grow with distance from P10.
    gain = np.where(np.isin(np.arange(ns), TRANSVERSE), 1.0, 0.4)[:, None] * rng.uniform(0.1, 0.3, (ns, 1))
    delay = np.array([[5], [6], [7], [2], [3], [3], [2]], dtype=float)
    # Primary vibration: a common pattern plus a sensor-specific part.
    common = 0.05 * np.exp(1j * rng.uniform(0, 2 * np.pi))
    specific = 0.02 * (rng.standard_normal(ns) + 1j * rng.standard_normal(ns))
    return NarrowbandPlant(gain, delay, common * np.exp(-1j * 2 * np.pi * TONE_HZ * delay[:, 0] / FS_HZ) + specific)


def objective_optimum(h: np.ndarray, d: np.ndarray, c: np.ndarray) -> np.ndarray:
    """U* = argmin ||C (d + H U)||^2 by least squares (CONTROL.md section 7).

    C = diag(sqrt(b)) gives the weighted SIMO objective; a row sigma_s b_s over a group
    gives the mixed error, whose optimum zeroes e_mix."""
    u, *_ = np.linalg.lstsq(c @ h, -(c @ d), rcond=None)
    return u


@dataclass
class Case:
    name: str
    config: ControllerConfig
    objective: Callable[[np.ndarray], np.ndarray]  # H (ns, na) -> C (n_objective, ns)
    transmissibility: complex | None = None


@dataclass
class CaseResult:
    name: str
    algorithm: str
    before_db: list[float]
    after_db: list[float]
    optimum_db: list[float]
    convergence_s: float | None
    multiplications_per_sample: int
    faults: str
    extra: dict[str, Any] = field(default_factory=dict)


def _db(power: np.ndarray) -> np.ndarray:
    # Sensor volts here (no calibration in this stand-in): dB re 1 V^2 mean square,
    # floored at -160 dB (float32 samples cannot resolve less).
    return 10.0 * np.log10(np.maximum(power, 1e-16))


def run_case(plant: NarrowbandPlant, case: Case, seconds: float = 1.5) -> CaseResult:
    n = int(seconds * FS_HZ)
    ns, na = plant.gain.shape
    freqs = np.linspace(500.0, 5000.0, 451)
    table = np.stack([plant.response(f) for f in freqs])
    ratio = None
    if case.transmissibility is not None:
        ratio = (freqs, np.full(freqs.size, case.transmissibility))
    controller = Controller(case.config, (freqs, table), ratio)
    d = plant.disturbance_samples(n).astype(np.float32)
    max_delay = int(plant.delay.max())
    history = np.zeros((max_delay + 1, na))
    rows = (np.arange(n)[:, None, None] - plant.delay.astype(int)[None]) % (max_delay + 1)
    cols = np.broadcast_to(np.arange(na), (ns, na))
    e_log = np.empty((n, ns))
    for k in range(n):
        e = d[k] + (plant.gain * history[rows[k], cols]).sum(axis=1)
        e_log[k] = e
        history[k % (max_delay + 1)] = controller.step(e)
    window = int(0.2 * FS_HZ)
    before = 0.5 * np.abs(plant.disturbance) ** 2
    after = np.mean(e_log[-window:] ** 2, axis=0)
    h = plant.response(TONE_HZ)
    c = case.objective(h)
    u_opt = objective_optimum(h, plant.disturbance, c)
    optimum = 0.5 * np.abs(plant.disturbance + h @ u_opt) ** 2
    return CaseResult(
        name=case.name,
        algorithm=str(case.config.algorithm),
        before_db=_db(before).tolist(),
        after_db=_db(after).tolist(),
        optimum_db=_db(optimum).tolist(),
        convergence_s=convergence_time(e_log @ c.T, controller.config.level_average_s or 0.02),
        multiplications_per_sample=controller.multiplications_per_sample,
        faults=controller.faults.name or "none",
    )


def convergence_time(
    objective_signals: np.ndarray, start_s: float, settle_db: float = 1.0, depth_db: float = 40.0
) -> float | None:
    """Seconds after control starts until the objective level stays below its target:
    settle_db above its end value, or above (initial - depth_db) when the end value is
    deeper than that (full cancellation would otherwise be timed to the noise floor)."""
    block = int(0.005 * FS_HZ)
    blocks = objective_signals.shape[0] // block
    power = (np.abs(objective_signals[: blocks * block].reshape(blocks, block, -1)) ** 2).mean(axis=1).sum(axis=1)
    level = _db(power)
    first = int(np.ceil(start_s * FS_HZ / block))
    target = max(level[-10:].mean(), level[first] - depth_db) + settle_db
    above = np.nonzero(level[first:] > target)[0]
    if above.size == 0:
        return 0.0
    if above[-1] >= blocks - first - 10:
        return None  # still moving at the end of the run
    return (above[-1] + 1) * block / FS_HZ


def equal_weights(h: np.ndarray) -> np.ndarray:
    return np.eye(h.shape[0])


def path_weights(h: np.ndarray) -> np.ndarray:
    """Eq. 6.11: b_s = A_s / sum_k A_k^2."""
    a = np.sqrt((np.abs(h) ** 2).sum(axis=1))
    return np.diag(np.sqrt(a / (a**2).sum()))


def only(sensors: tuple[int, ...]) -> Callable[[np.ndarray], np.ndarray]:
    def objective(h: np.ndarray) -> np.ndarray:
        return np.eye(h.shape[0])[list(sensors)]

    return objective


def mixed(group: tuple[int, ...]) -> Callable[[np.ndarray], np.ndarray]:
    """e_mix = sum sigma_s e_s, sigma_s = -1 where the path is > 90 degrees from the first member."""

    def objective(h: np.ndarray) -> np.ndarray:
        row = np.zeros((1, h.shape[0]))
        reference = h[group[0]]
        for s in group:
            row[0, s] = -1.0 if np.real(np.vdot(reference, h[s])) < 0 else 1.0
        return row

    return objective


def demo_cases(plant: NarrowbandPlant) -> list[Case]:
    ns = len(SENSORS)
    # Transmissibility of the primary vibration from MPB4 (measured) to MPF1 (virtual).
    t_vp = complex(plant.disturbance[0] / plant.disturbance[6])
    base = ControllerConfig(n_sensors=ns, fixed_hz=(TONE_HZ,), tau_s=0.05)
    return [
        Case("SISO at MPB1", replace(base, algorithm="siso", siso_sensor=3), only((3,))),
        Case("SIMO equal weights", replace(base, algorithm="simo"), equal_weights),
        Case("SIMO path weights", replace(base, algorithm="simo", weights="path"), path_weights),
        Case("switched 1 ms", replace(base, algorithm="switched", switch_period_s=0.001, tau_s=0.2), equal_weights),
        Case("switched 0.1 s", replace(base, algorithm="switched", switch_period_s=0.1, tau_s=0.2), equal_weights),
        Case("mixed clutch case", replace(base, algorithm="mixed", mix_groups=[CLUTCH]), mixed(CLUTCH)),
        Case("mixed transverse case", replace(base, algorithm="mixed", mix_groups=[TRANSVERSE]), mixed(TRANSVERSE)),
        Case(
            "projected MPB4 -> MPF1",
            replace(base, algorithm="projected", projected_measured=6, projected_virtual=0),
            only((0,)),
            t_vp,
        ),
    ]


def run(seconds: float = 1.5, progress: bool = True) -> list[CaseResult]:
    plant = study_like_plant()
    cases = demo_cases(plant)
    return [run_case(plant, c, seconds) for c in tqdm(cases, desc="cases", disable=not progress)]


def format_results(results: list[CaseResult]) -> str:
    lines = []
    for r in results:
        conv = "n/a" if r.convergence_s is None else f"{r.convergence_s:.2f} s"
        lines.append(
            f"\n{r.name}  [{r.algorithm}, {r.multiplications_per_sample} mult/sample, "
            f"converged in {conv}, faults: {r.faults}]"
        )
        lines.append(f"  {'sensor':<7}{'before':>9}{'after':>9}{'change':>9}{'optimum':>9}   (dB re 1 V^2)")
        for s, name in enumerate(SENSORS):
            change = r.after_db[s] - r.before_db[s]
            lines.append(
                f"  {name:<7}{r.before_db[s]:>9.1f}{r.after_db[s]:>9.1f}{change:>+9.1f}{r.optimum_db[s]:>9.1f}"
            )
    return "\n".join(lines)
