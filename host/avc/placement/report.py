"""Placement tables, the modal controllability colour map (as the study draws it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def modal_map(path: Path, names: tuple[str, ...], freqs_hz: np.ndarray, m: np.ndarray, beta: float) -> None:
    fig, ax = plt.subplots(figsize=(10, 0.35 * len(names) + 1.5))
    image = ax.imshow(
        m,
        aspect="auto",
        cmap="viridis",
        vmin=0,
        vmax=1,
        interpolation="nearest",
        extent=(freqs_hz[0], freqs_hz[-1], len(names) - 0.5, -0.5),
    )
    ax.set_yticks(range(len(names)), names)
    ax.set_xlabel("frequency (Hz)")
    ax.set_title(f"modal controllability M_n (score counts M_n >= {beta})")
    fig.colorbar(image, ax=ax)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def singles_table(r: dict[str, Any]) -> str:
    lines = [f"{'candidate':<12}{'housing':<12}{'modal':>8}{'S_hat':>8}"]
    for c in r["candidates"]:
        lines.append(f"{c['name']:<12}{c['housing']:<12}{c['modal_score']:>8.0f}{c['spatial_hat']:>8.3f}")
    lines.append(f"choice: {r['choice']} ({r['reason']})")
    return "\n".join(lines)


def pairs_table(r: dict[str, Any], top: int = 24) -> str:
    lines = [f"{'pair':<14}{'modal dir':>10}{'modal cross':>12}{'S_hat dir':>10}{'S_hat cross':>12}"]
    for p in r["pairs"][:top]:
        mark = "  rejected" if p["rejected"] else ""
        lines.append(
            f"{'+'.join(p['pair']):<14}{p['modal_direct']:>10.0f}{p['modal_cross']:>12.0f}"
            f"{p['spatial_hat_direct']:>10.3f}{p['spatial_hat_cross']:>12.3f}{mark}"
        )
    lines.append(f"choice: {' + '.join(r['choice'])} ({r['reason']})")
    return "\n".join(lines)


def attenuation_table(rows: list[dict[str, Any]], top: int = 12) -> str:
    lines = [f"{'set':<14}{'reduction':>10}{'at limit':>10}{'mounting':>10}{'peak V':>12}  feasible"]
    for r in rows[:top]:
        volts = "/".join(f"{v:.0f}" for v in r["peak_volts"])
        lines.append(
            f"{'+'.join(r['set']):<14}{r['reduction_db']:>10.1f}{r['reduction_at_limit_db']:>10.1f}"
            f"{r['mounting_db']:>10.1f}{volts:>12}  {'yes' if r['feasible'] else 'no'}"
        )
    return "\n".join(lines)
