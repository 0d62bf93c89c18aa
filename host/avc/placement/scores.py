"""Energy-based controllability scores (docs/TOOLS.md section 6).

f_n(P_i) = sum_k |G[k, i, n]|^2 over the mounting points k; for a set C the energies
add: f_n(C) = sum_{i in C} f_n(P_i). Modal controllability M_n = f_n / max over the
candidates (or sets) of f_n; modal score = (weighted) count of frequencies with
M_n >= beta_m. Spatial score S = sqrt(sum_n w_n f_n^2), normalised by the largest S.
Pairs take one candidate from each housing half; their direct energy counts only the
sensors on each actuator's own half, the cross energy only the other half.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from .frfset import FrfSet


def energies(chunks: Iterable[np.ndarray], rows: np.ndarray | None = None) -> np.ndarray:
    """f[i, n] from frequency chunks of G shaped (n_chunk, K, I), one chunk at a time."""
    parts = []
    for g in chunks:
        g = g if rows is None else g[:, rows, :]
        parts.append((np.abs(g) ** 2).sum(axis=1).T)
    return np.concatenate(parts, axis=1)


def chunked(g: np.ndarray, size: int) -> Iterator[np.ndarray]:
    for start in range(0, g.shape[0], size):
        yield g[start : start + size]


@dataclass
class DirectCross:
    """Per candidate: energy into its own housing half (direct) and the other (cross)."""

    direct: np.ndarray  # (I, N)
    cross: np.ndarray  # (I, N)


def direct_cross(frf: FrfSet, chunk: int = 4096) -> DirectCross:
    housing = np.array(frf.point_housing)
    direct = np.empty((len(frf.candidate_names), frf.freqs_hz.size))
    cross = np.empty_like(direct)
    for i, h in enumerate(frf.candidate_housing):
        own = np.nonzero(housing == h)[0]
        other = np.nonzero(housing != h)[0]
        g = frf.secondary[:, :, i : i + 1]
        direct[i] = energies(chunked(g, chunk), own)[0] if own.size else 0.0
        cross[i] = energies(chunked(g, chunk), other)[0] if other.size else 0.0
    return DirectCross(direct, cross)


def modal_spatial(f: np.ndarray, beta: float = 0.8, weights: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """(M, modal score, S, S_hat) for the rows of f (candidates or sets) against each other."""
    w = np.ones(f.shape[1]) if weights is None else np.asarray(weights, dtype=float)
    peak = f.max(axis=0)
    m = np.divide(f, peak, out=np.zeros_like(f), where=peak > 0)
    modal = ((m >= beta) * w).sum(axis=1)
    s = np.sqrt((w * f**2).sum(axis=1))
    return m, modal, s, s / s.max()


def rank_singles(names: tuple[str, ...], modal: np.ndarray, s_hat: np.ndarray) -> list[int]:
    """By modal score, then by normalised spatial score (the study's rule)."""
    return sorted(range(len(names)), key=lambda i: (-modal[i], -s_hat[i], names[i]))


def single_scores(frf: FrfSet, beta: float = 0.8, weights: np.ndarray | None = None) -> dict[str, Any]:
    f = energies(chunked(frf.secondary, 4096))
    m, modal, s, s_hat = modal_spatial(f, beta, weights)
    order = rank_singles(frf.candidate_names, modal, s_hat)
    best = order[0]
    by_spatial = int(np.argmax(s_hat))
    reason = (
        f"{frf.candidate_names[best]} has the highest modal score ({modal[best]:.0f} of {f.shape[1]} "
        f"frequencies with M >= {beta})"
    )
    if by_spatial != best:
        reason += (
            f"; {frf.candidate_names[by_spatial]} has the highest spatial score but a modal score of "
            f"{modal[by_spatial]:.0f}"
        )
    return {
        "candidates": [
            {
                "name": frf.candidate_names[i],
                "housing": frf.candidate_housing[i],
                "modal_score": float(modal[i]),
                "spatial_score": float(s[i]),
                "spatial_hat": float(s_hat[i]),
            }
            for i in order
        ],
        "choice": frf.candidate_names[best],
        "reason": reason,
        "n_freqs": int(f.shape[1]),
        "beta": beta,
        "modal_map": m,  # (I, N), for the colour map; not in JSON
    }


# -- pairs ------------------------------------------------------------------------------------


def pair_block(
    direct_a: np.ndarray,
    cross_a: np.ndarray,
    direct_b: np.ndarray,
    cross_b: np.ndarray,
    peak_direct: np.ndarray,
    peak_cross: np.ndarray,
    beta: float,
    w: np.ndarray,
    freq_chunk: int = 256,
) -> dict[str, np.ndarray]:
    """Scores of every pair (a in block A, b in B): modal counts by streaming over
    frequencies, spatial sums through the additivity S^2(a+b) = S_a^2 + S_b^2 + 2 <f_a, f_b>_w."""
    # Fresh float64 copies: arrays unpickled on a worker can sit at any alignment, and
    # numpy's vectorised sums split their work by alignment, which changes the last bit.
    direct_a, cross_a, direct_b, cross_b, peak_direct, peak_cross, w = (
        np.array(x, dtype=np.float64, copy=True)
        for x in (direct_a, cross_a, direct_b, cross_b, peak_direct, peak_cross, w)
    )
    na, nb = direct_a.shape[0], direct_b.shape[0]
    modal_d = np.zeros((na, nb))
    modal_c = np.zeros((na, nb))
    for start in range(0, direct_a.shape[1], freq_chunk):
        sl = slice(start, start + freq_chunk)
        thr_d = beta * peak_direct[sl]
        thr_c = beta * peak_cross[sl]
        modal_d += ((direct_a[:, None, sl] + direct_b[None, :, sl]) >= thr_d) @ w[sl]
        modal_c += ((cross_a[:, None, sl] + cross_b[None, :, sl]) >= thr_c) @ w[sl]
    from threadpoolctl import threadpool_limits

    da, db_, ca, cb = direct_a, direct_b, cross_a, cross_b
    # One BLAS thread: a threaded product rounds differently, and a block must give the
    # same bits in this process as on a Dask worker (parallelism comes from the blocks).
    with threadpool_limits(limits=1, user_api="blas"):
        sd = (w * da**2).sum(1)[:, None] + (w * db_**2).sum(1)[None, :] + 2 * (da * w) @ db_.T
        sc = (w * ca**2).sum(1)[:, None] + (w * cb**2).sum(1)[None, :] + 2 * (ca * w) @ cb.T
    return {"modal_direct": modal_d, "modal_cross": modal_c, "s_direct": np.sqrt(sd), "s_cross": np.sqrt(sc)}


def _pair_task(block: tuple[np.ndarray, np.ndarray], *args: Any) -> dict[str, np.ndarray]:
    return pair_block(block[0], block[1], *args)


def pair_scores(
    dc: DirectCross,
    housing: tuple[str, ...],
    beta: float = 0.8,
    weights: np.ndarray | None = None,
    block: int = 64,
    executor: Any = None,
    progress: bool = False,
) -> dict[str, np.ndarray]:
    """All clutch x transverse pairs. executor: None (this process) or a Dask client."""
    from tqdm import tqdm

    h = np.array(housing)
    a_idx = np.nonzero(h == "clutch")[0]
    b_idx = np.nonzero(h == "transverse")[0]
    if a_idx.size == 0 or b_idx.size == 0:
        raise ValueError("pairs need candidates on both housing halves")
    w = np.ones(dc.direct.shape[1]) if weights is None else np.asarray(weights, dtype=float)
    # The best pair at each frequency is the best of each half: additivity.
    peak_d = dc.direct[a_idx].max(0) + dc.direct[b_idx].max(0)
    peak_c = dc.cross[a_idx].max(0) + dc.cross[b_idx].max(0)
    # Float64 once here, so the blocks only convert their own rows.
    db = np.asarray(dc.direct[b_idx], dtype=np.float64)
    cb = np.asarray(dc.cross[b_idx], dtype=np.float64)
    starts = list(range(0, a_idx.size, block))
    out: dict[str, np.ndarray] = {
        k: np.empty((a_idx.size, b_idx.size)) for k in ("modal_direct", "modal_cross", "s_direct", "s_cross")
    }
    if executor is None:
        results = (
            pair_block(dc.direct[a_idx[s : s + block]], dc.cross[a_idx[s : s + block]], db, cb, peak_d, peak_c, beta, w)
            for s in starts
        )
        for s, r in zip(starts, tqdm(results, total=len(starts), disable=not progress, desc="pairs"), strict=True):
            for k in out:
                out[k][s : s + block] = r[k]
    else:
        shared = executor.scatter([db, cb, peak_d, peak_c, w], broadcast=True)
        # Each block's rows go to the cluster as data, not inside the task graph.
        blocks = executor.scatter([(dc.direct[a_idx[s : s + block]], dc.cross[a_idx[s : s + block]]) for s in starts])
        futures = [executor.submit(_pair_task, blk, *shared[:4], beta, shared[4], pure=False) for blk in blocks]
        from distributed import as_completed

        index = {f.key: s for f, s in zip(futures, starts, strict=True)}
        for fut in tqdm(as_completed(futures), total=len(futures), disable=not progress, desc="pairs"):
            s = index[fut.key]
            r = fut.result()
            for k in out:
                out[k][s : s + block] = r[k]
    out["a_index"] = a_idx
    out["b_index"] = b_idx
    return out


def decide_pairs(names: tuple[str, ...], ps: dict[str, np.ndarray], n_freqs: int) -> dict[str, Any]:
    """The study's rules: direct modal score first, then the largest gap S_hat_direct -
    S_hat_cross; a pair with both the highest direct and the highest cross spatial score
    is rejected (it excites every point and separates nothing)."""
    sd_hat = ps["s_direct"] / ps["s_direct"].max()
    sc_hat = ps["s_cross"] / ps["s_cross"].max()
    a_idx, b_idx = ps["a_index"], ps["b_index"]
    flat = []
    for i in range(a_idx.size):
        for j in range(b_idx.size):
            flat.append((i, j))
    top_direct = np.unravel_index(np.argmax(ps["s_direct"]), ps["s_direct"].shape)
    top_cross = np.unravel_index(np.argmax(ps["s_cross"]), ps["s_cross"].shape)
    rejected = tuple(top_direct) if tuple(top_direct) == tuple(top_cross) else None
    order = sorted(
        flat,
        key=lambda ij: (-ps["modal_direct"][ij], -(sd_hat[ij] - sc_hat[ij]), names[a_idx[ij[0]]], names[b_idx[ij[1]]]),
    )
    rows = []
    for i, j in order:
        rows.append(
            {
                "pair": [names[a_idx[i]], names[b_idx[j]]],
                "modal_direct": float(ps["modal_direct"][i, j]),
                "modal_cross": float(ps["modal_cross"][i, j]),
                "spatial_hat_direct": float(sd_hat[i, j]),
                "spatial_hat_cross": float(sc_hat[i, j]),
                "rejected": (i, j) == rejected,
            }
        )
    choice: dict[str, Any] = next(r for r in rows if not r["rejected"])
    reason = (
        f"({', '.join(choice['pair'])}) has the highest direct modal score ({choice['modal_direct']:.0f} of "
        f"{n_freqs}) and a spatial gap direct - cross of "
        f"{choice['spatial_hat_direct'] - choice['spatial_hat_cross']:.3f}"
    )
    if rejected is not None:
        reason += (
            f"; ({names[a_idx[rejected[0]]]}, {names[b_idx[rejected[1]]]}) was rejected: it has both the "
            f"highest direct and the highest cross spatial score"
        )
    return {"pairs": rows, "choice": choice["pair"], "reason": reason}


def set_scores(frf: FrfSet, size: int, beta: float = 0.8, weights: np.ndarray | None = None) -> dict[str, Any]:
    """Sets of `size` candidates with at least one on each housing half (small sets only:
    every combination is enumerated)."""
    dc = direct_cross(frf)
    names = frf.candidate_names
    combos = [
        c for c in itertools.combinations(range(len(names)), size) if len({frf.candidate_housing[i] for i in c}) > 1
    ]
    fd = np.array([dc.direct[list(c)].sum(0) for c in combos])
    fc = np.array([dc.cross[list(c)].sum(0) for c in combos])
    _, md, sd, sd_hat = modal_spatial(fd, beta, weights)
    _, mc, sc, sc_hat = modal_spatial(fc, beta, weights)
    order = sorted(range(len(combos)), key=lambda k: (-md[k], -(sd_hat[k] - sc_hat[k])))
    rows = [
        {
            "set": [names[i] for i in combos[k]],
            "modal_direct": float(md[k]),
            "modal_cross": float(mc[k]),
            "spatial_hat_direct": float(sd_hat[k]),
            "spatial_hat_cross": float(sc_hat[k]),
        }
        for k in order
    ]
    return {"sets": rows, "choice": rows[0]["set"], "size": size}
