"""Consistency check: placement decisions from the simulator's exact FRFs against those
from FRFs identified on simulated noise runs (H1 = G_uy / G_uu, Welch), candidate by
candidate, the way a bench measurement would get them."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from scipy import signal
from tqdm import tqdm

from avc_sim.excitation import Excitation
from avc_sim.export import export_frf, sensor_points
from avc_sim.model import ModalModel
from avc_sim.runner import Scenario, run

from ..design.frf import estimate
from .frfset import FrfSet
from .scores import decide_pairs, direct_cross, pair_scores, single_scores


def identified_frfs(
    model: ModalModel,
    points: list[str],
    freqs_hz: np.ndarray,
    fs_hz: float = 20000.0,
    seconds: float = 6.0,
    progress: bool = False,
) -> tuple[FrfSet, np.ndarray]:
    """Noise-driven identification of every candidate; returns the FRFs and the coherence."""
    n = int(seconds * fs_hz)
    rng = np.random.default_rng(5)
    b, a = signal.butter(4, [200.0, 0.45 * fs_hz], btype="band", fs=fs_hz)
    drive = (8.0 * signal.lfilter(b, a, rng.standard_normal(n))).astype(np.float32)[:, None]
    cands = model.candidates
    g = np.empty((freqs_hz.size, len(points), len(cands)), dtype=complex)
    coh = np.empty_like(g, dtype=float)
    base = Scenario(
        model=model, fs_hz=fs_hz, duration_s=seconds, sensors=tuple(points), excitation=Excitation(broadband=None)
    )
    for c, name in enumerate(tqdm(cands, disable=not progress, desc="identify")):
        result = run(replace(base, actuators=(name,)), drive=drive)
        u = result.actuator_volts[:, 0].astype(float)
        est = estimate(u, result.sensor_volts.astype(float), fs_hz, nperseg=4096)
        for k in range(len(points)):
            h1 = est.h[:, k]
            g[:, k, c] = np.interp(freqs_hz, est.freqs_hz, h1.real) + 1j * np.interp(freqs_hz, est.freqs_hz, h1.imag)
            coh[:, k, c] = np.interp(freqs_hz, est.freqs_hz, est.coherence[:, k])
    housing = tuple(model.housing(p) for p in points)
    cand_h = tuple(model.housing(c) for c in cands)
    return FrfSet(freqs_hz, tuple(points), housing, tuple(cands), cand_h, g), coh


def decisions(frf: FrfSet, beta: float) -> dict[str, Any]:
    singles = single_scores(frf, beta)
    pairs = decide_pairs(
        frf.candidate_names, pair_scores(direct_cross(frf), frf.candidate_housing, beta), frf.freqs_hz.size
    )
    return {
        "single": singles["choice"],
        "single_order": [c["name"] for c in singles["candidates"]],
        "pair": pairs["choice"],
    }


def consistency(
    model: ModalModel,
    tmp_npz: str,
    fs_hz: float = 20000.0,
    band: tuple[float, float] = (500.0, 5000.0),
    beta: float = 0.8,
    seconds: float = 6.0,
    progress: bool = False,
) -> dict[str, Any]:
    freqs = np.linspace(band[0], band[1], 2000)
    points = [p for p in sensor_points(model) if p != "EOL"]
    export_frf(model, tmp_npz, fs_hz=fs_hz, freqs_hz=freqs)
    exact = FrfSet.load(tmp_npz, points)
    identified, coh = identified_frfs(model, points, freqs, fs_hz, seconds, progress)
    a, b = decisions(exact, beta), decisions(identified, beta)
    agree_single = a["single"] == b["single"]
    agree_pair = a["pair"] == b["pair"]
    notes = []
    if not agree_single:
        notes.append(f"single: exact FRFs choose {a['single']}, identified ones {b['single']}")
    if not agree_pair:
        notes.append(f"pair: exact FRFs choose {a['pair']}, identified ones {b['pair']}")
    return {
        "exact": a,
        "identified": b,
        "single_agrees": agree_single,
        "pair_agrees": agree_pair,
        "median_coherence": float(np.median(coh)),
        "notes": notes or ["both FRF sets give the same choices"],
    }
