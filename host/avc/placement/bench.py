"""`avc bench place`: an FE-size placement case (2000 candidates, 7 sensors, 25000
frequencies) streamed in frequency chunks, singles and all clutch x transverse pairs,
in this process and on a local Dask cluster with one and two worker processes."""

from __future__ import annotations

import resource
import time
from typing import Any

import numpy as np

from .scores import DirectCross, modal_spatial, pair_scores


def synthetic_direct_cross(
    n_candidates: int = 2000,
    n_sensors: int = 7,
    n_freqs: int = 25000,
    n_modes: int = 60,
    chunk: int = 1000,
    seed: int = 3,
) -> tuple[DirectCross, tuple[str, ...]]:
    """A random modal model at FE size; G is built one frequency chunk at a time and only
    the per-candidate direct and cross energies are kept (the (F, K, I) array is never held)."""
    rng = np.random.default_rng(seed)
    fr = np.sort(rng.uniform(400.0, 6000.0, n_modes))
    zeta = rng.uniform(0.001, 0.01, n_modes)
    shapes_s = rng.standard_normal((n_modes, n_sensors))
    shapes_c = rng.standard_normal((n_modes, n_candidates))
    sensor_clutch = np.arange(n_sensors) < 3
    cand_clutch = np.arange(n_candidates) < n_candidates // 2
    freqs = np.linspace(500.0, 5000.0, n_freqs)
    direct = np.empty((n_candidates, n_freqs), dtype=np.float32)
    cross = np.empty_like(direct)
    wr = 2 * np.pi * fr
    for start in range(0, n_freqs, chunk):
        w = 2 * np.pi * freqs[start : start + chunk]
        g_modes = 1.0 / (wr[None] ** 2 - w[:, None] ** 2 + 2j * zeta * wr * w[:, None])  # (n, R)
        # G[n, k, i] = sum_r phi_rk phi_ri g_nr, without forming it: energy per half.
        for own_clutch in (True, False):
            rows = sensor_clutch == own_clutch
            a = (g_modes[:, None, :] * shapes_s[:, rows].T[None]).astype(np.complex64)  # (n, k, R)
            g = (a.reshape(-1, n_modes) @ shapes_c.astype(np.complex64)).reshape(a.shape[0], -1, n_candidates)
            energy = (np.abs(g) ** 2).sum(axis=1).T  # (I, n)
            mine = cand_clutch == own_clutch
            direct[mine, start : start + chunk] = energy[mine]
            cross[~mine, start : start + chunk] = energy[~mine]
    return DirectCross(direct, cross), tuple("clutch" if c else "transverse" for c in cand_clutch)


def peak_rss_mb() -> float:
    """Peak resident memory of the calling process (a worker's own when run on a worker)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _worker_rss_mb() -> float:
    """Resident memory of a worker now (its peak is not separable: a forked worker's
    high-water mark starts at the parent's size)."""
    import psutil

    return psutil.Process().memory_info().rss / 2**20


def measure(
    n_candidates: int = 2000, n_freqs: int = 25000, workers: tuple[int, ...] = (1, 2), progress: bool = False
) -> dict[str, Any]:
    """progress: a tqdm bar over the stages (on stderr)."""
    from tqdm import tqdm

    bar = tqdm(total=3 + len(workers), desc="bench place", unit="stage", disable=not progress)
    bar.set_postfix_str("energies")
    t0 = time.perf_counter()
    dc, housing = synthetic_direct_cross(n_candidates, n_freqs=n_freqs)
    build_s = time.perf_counter() - t0
    bar.update(1)
    bar.set_postfix_str("singles")
    t0 = time.perf_counter()
    modal_spatial(dc.direct + dc.cross)
    singles_s = time.perf_counter() - t0
    bar.update(1)
    bar.set_postfix_str("pairs in this process")
    runs = []
    before = peak_rss_mb()
    t0 = time.perf_counter()
    local = pair_scores(dc, housing)
    runs.append(
        {
            "executor": "this process",
            "pairs_s": time.perf_counter() - t0,
            "peak_rss_mb": peak_rss_mb(),
            "peak_rss_before_pairs_mb": before,
        }
    )
    bar.update(1)
    from distributed import Client, LocalCluster

    for n in workers:
        bar.set_postfix_str(f"pairs on {n} dask worker(s)")
        with (
            LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None) as cluster,
            Client(cluster) as client,
        ):
            client.run(lambda: None)  # workers up before the clock starts
            t0 = time.perf_counter()
            remote = pair_scores(dc, housing, executor=client)
            elapsed = time.perf_counter() - t0
            worker_rss = max(client.run(_worker_rss_mb).values())
        same = all(np.array_equal(local[k], remote[k]) for k in local)
        runs.append(
            {
                "executor": f"dask, {n} worker process(es)",
                "pairs_s": elapsed,
                "worker_rss_mb": worker_rss,
                "identical_to_single_process": same,
            }
        )
        bar.update(1)
    bar.close()
    n_pairs = int((np.array(housing) == "clutch").sum() * (np.array(housing) == "transverse").sum())
    return {
        "candidates": n_candidates,
        "sensors": 7,
        "freqs": n_freqs,
        "pairs": n_pairs,
        "build_energies_s": build_s,
        "singles_s": singles_s,
        "runs": runs,
        "main_peak_rss_mb": peak_rss_mb(),
    }


def format_report(r: dict[str, Any]) -> str:
    lines = [
        f"FE-size placement: {r['candidates']} candidates, {r['sensors']} sensors, {r['freqs']} frequencies, "
        f"{r['pairs']} pairs",
        f"  energies (streamed in frequency chunks): {r['build_energies_s']:.1f} s",
        f"  singles: {r['singles_s']:.2f} s",
    ]
    for run in r["runs"]:
        same = (
            ""
            if "identical_to_single_process" not in run
            else f", identical to single process: {run['identical_to_single_process']}"
        )
        memory = (
            f"peak memory {run['peak_rss_mb']:.0f} MB"
            if "peak_rss_mb" in run
            else f"worker memory after the run {run['worker_rss_mb']:.0f} MB"
        )
        lines.append(f"  pairs, {run['executor']}: {run['pairs_s']:.1f} s, {memory}{same}")
    lines.append(f"  main process peak memory: {r['main_peak_rss_mb']:.0f} MB")
    return "\n".join(lines)
