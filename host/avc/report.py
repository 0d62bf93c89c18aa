"""Report folder: results.json, per-case plots and data, summary.txt and summary.html."""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import numpy as np

from avc_sim.runner import Scenario, SimResult

from . import plots


def case_table(case: dict[str, Any]) -> str:
    conv = "n/a" if case["convergence_s"] is None else f"{case['convergence_s']:.2f} s"
    freqs = ", ".join(f"{f:.0f}" for f in case["frequencies_hz"])
    lines = [
        f"{case['name']}  [{case['algorithm']}, {freqs} Hz, actuators {', '.join(case['actuators'])}, "
        f"{case['multiplications_per_sample']} mult/sample, converged {conv}]",
        f"  {'point':<6}{'before':>9}{'after':>9}{'change':>9}{'optimum':>9}   dB re 1 um/s^2",
    ]
    for name, p in case["points"].items():
        lines.append(
            f"  {name:<6}{p['before_db']:>9.1f}{p['after_db']:>9.1f}{p['change_db']:>+9.1f}{p['optimum_db']:>9.1f}"
        )
    return "\n".join(lines)


def slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name.lower()).strip("-")


def write_case(out: Path, case: dict[str, Any], scenario: Scenario, result: SimResult) -> None:
    name = slug(case["name"])
    on = int(scenario.control_on_s * result.fs_hz)
    after = result.sensor_volts[-max(on, int(0.5 * result.fs_hz)) :]
    plots.spectra(
        out / f"{name}-spectra.png",
        case["name"],
        result.fs_hz,
        list(scenario.sensors),
        result.sensor_volts[:on],
        after,
        case["frequencies_hz"],
    )
    if result.coefficients.size:
        plots.convergence(
            out / f"{name}-convergence.png",
            case["name"],
            result.coefficient_times_s,
            result.coefficients,
            scenario.control_on_s,
        )
    case["plots"] = [f"{name}-spectra.png", f"{name}-convergence.png"]


def write_report(out: Path, fs_hz: float, cases: list[dict[str, Any]], title: str, extra: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    points = list(cases[0]["points"]) if cases else []
    plots.change_bars(out / "change.png", cases, points)
    results = {"fs_hz": fs_hz, "cases": cases, **extra}
    (out / "results.json").write_text(json.dumps(results, indent=2, default=_json_default))
    text = "\n\n".join([title] + [case_table(c) for c in cases])
    (out / "summary.txt").write_text(text + "\n")
    rows = []
    for c in cases:
        head = html.escape(f"{c['name']} ({c['algorithm']}, {', '.join(f'{f:.0f}' for f in c['frequencies_hz'])} Hz)")
        cells = "".join(
            f"<tr><td>{html.escape(p)}</td><td>{v['before_db']:.1f}</td><td>{v['after_db']:.1f}</td>"
            f"<td>{v['change_db']:+.1f}</td><td>{v['optimum_db']:.1f}</td></tr>"
            for p, v in c["points"].items()
        )
        imgs = "".join(f'<img src="{p}" width="640">' for p in c.get("plots", []))
        rows.append(
            f"<h2>{head}</h2><table border=1 cellpadding=3><tr><th>point</th><th>before</th><th>after</th>"
            f"<th>change</th><th>optimum</th></tr>{cells}</table><p>{imgs}</p>"
        )
    (out / "summary.html").write_text(
        f"<html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head>"
        f"<body><h1>{html.escape(title)}</h1><p>Levels in dB re 1 um/s^2.</p>"
        f'<img src="change.png" width="900">{"".join(rows)}</body></html>'
    )


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer | np.floating):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
