"""`avc plant show`: what a plant model holds, in numbers and two plots."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from avc_sim.export import sensor_points  # noqa: E402
from avc_sim.model import load_model  # noqa: E402
from avc_sim.runner import build_plant  # noqa: E402


def show(plant_file: str | None, out: Path, fs_hz: float = 20000.0) -> str:
    model = load_model(plant_file)
    out.mkdir(parents=True, exist_ok=True)
    f, z = model.freqs_hz, model.damping
    lines = [f"{model.name}: {f.size} modes, {f.min():.0f}-{f.max():.0f} Hz, {len(model.points)} points"]
    for lo, hi in ((0, 2000), (2000, 3000), (3000, 1e9)):
        band = (f >= lo) & (f < hi)
        if band.any():
            lines.append(
                f"  {lo:>5.0f}-{min(hi, f.max()):>5.0f} Hz: {band.sum():>3} modes, damping "
                f"{100 * z[band].min():.2f}-{100 * z[band].max():.2f} %"
            )
    for kind in ("sensor", "reference", "candidate", "bearing", "mesh"):
        names = [f"{p.name}({p.housing[0]})" for p in model.points if p.kind == kind]
        optional = kind == "mesh" or (kind == "bearing" and model.mesh_excited)
        if names or not optional:
            lines.append(f"  {'mesh point' if kind == 'mesh' else kind}s: {' '.join(names)}")
    if model.mesh_excited:
        lines.append("  the mesh force acts at the mesh points (a housing coupled to its gear train)")
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(f, 100 * z, "o", ms=3)
    ax.set_xlabel("natural frequency (Hz)")
    ax.set_ylabel("damping (%)")
    ax.set_title(f"{model.name}: modes")
    fig.tight_layout()
    fig.savefig(out / "modes.png", dpi=110)
    plt.close(fig)
    grid = np.linspace(200.0, 0.45 * fs_hz, 1500)
    points = sensor_points(model)
    fig, axes = plt.subplots(3, 4, figsize=(13, 8), sharex=True, sharey=True)
    from tqdm import tqdm

    for ax, cand in zip(axes.flat, tqdm(model.candidates, desc="plant show", unit="candidate"), strict=False):
        h = build_plant(model, fs_hz, tuple(points), (cand,)).secondary(grid)[:, :, 0]
        for s, name in enumerate(points):
            ax.semilogy(grid, np.abs(h[:, s]), lw=0.6, label=name)
        ax.set_title(f"{cand} ({model.housing(cand)})", fontsize=9)
    axes.flat[-1].axis("off")
    axes.flat[0].legend(fontsize=6, ncol=2)
    fig.supxlabel("frequency (Hz)")
    fig.supylabel("|secondary path| (sensor V per actuator V)")
    fig.tight_layout()
    fig.savefig(out / "secondary_paths.png", dpi=100)
    plt.close(fig)
    lines.append(f"plots: {out}/modes.png, {out}/secondary_paths.png")
    return "\n".join(lines)
