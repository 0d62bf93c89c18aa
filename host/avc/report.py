"""Report folder: results.json, per-case plots and data, summary.txt and summary.html."""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from avc_sim.excitation import gear_at
from avc_sim.runner import Scenario, SimResult

from . import order_tracks, plots
from .cases import accel_scale, plant_of, tone_levels_over_time

OPTIMUM_MEANING = (
    "optimum: the level at each point with the drive that minimises this case's own objective "
    "(for example the weighted sum of squares at the sensors, or the one SISO sensor) by least "
    "squares, from the plant's exact secondary paths and the measured disturbance at that "
    "frequency, without the drive limit. A case at its optimum does the best its objective can "
    "with these actuators; points outside the objective can rise."
)
LEVELS = "dB re 1 um/s^2 (RMS acceleration)"


def convergence_text(case: dict[str, Any]) -> str:
    if case.get("speed_changes"):
        return "follows the speed (see the order tracks)"
    if case.get("convergence_note"):
        return str(case["convergence_note"])
    if case["convergence_s"] is None:
        return "did not settle within the run"
    return f"converged {case['convergence_s']:.2f} s"


def case_table(case: dict[str, Any]) -> str:
    freqs = ", ".join(f"{f:.0f}" for f in case["frequencies_hz"])
    lines = [
        f"{case['name']}  [{case['algorithm']}, {freqs} Hz, actuators {', '.join(case['actuators'])}, "
        f"{case['multiplications_per_sample']} mult/sample, {convergence_text(case)}]",
        f"  {'point':<6}{'before':>9}{'after':>9}{'change':>9}{'optimum':>9}   {LEVELS}",
    ]
    for name, p in case["points"].items():
        mark = "  failed" if "failed" in p else ("  clipped" if p.get("clipped") else "")
        lines.append(
            f"  {name:<6}{p['before_db']:>9.1f}{p['after_db']:>9.1f}{p['change_db']:>+9.1f}{p['optimum_db']:>9.1f}"
            f"{mark}"
        )
    if "drive" in case:
        drive = ", ".join(f"{a} {d['peak_v']:.1f} V peak" for a, d in case["drive"].items())
        lines.append(
            f"  drive {drive} in the after window (limit {case['drive_limit_v']:.0f} V around the operating voltage)"
        )
        for a, d in case.get("drive_run", {}).items():
            if d["seconds_at_limit"] > 0:
                lines.append(f"  {a} sat at the limit for {d['seconds_at_limit']:.3f} s of the controlled run")
    lines += [f"  note: {note}" for note in case.get("notes", [])]
    return "\n".join(lines)


def slug(name: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in name.lower()).strip("-")


def write_case(
    out: Path, case: dict[str, Any], scenario: Scenario, result: SimResult, reference: SimResult | None = None
) -> None:
    """The case's figures into the report folder; reference: the open-loop twin of a case
    that follows the speed (its 'before')."""
    name = slug(case["name"])
    fs = result.fs_hz
    scale = accel_scale(plant_of(scenario, result), fs)
    sensors = list(scenario.sensors)
    b0, b1 = (int(round(t * fs)) for t in case["before_window_s"])
    a0, a1 = (int(round(t * fs)) for t in case["evaluation_window_s"])
    before_run = reference if reference is not None else result
    plots.spectra(
        out / f"{name}-spectra.png",
        case["name"],
        fs,
        sensors,
        scale,
        [
            (
                f"before ({case['before_window_s'][0]:g}-{case['before_window_s'][1]:g} s)",
                before_run.sensor_volts[b0:b1],
            ),
            (
                f"after ({case['evaluation_window_s'][0]:g}-{case['evaluation_window_s'][1]:g} s)",
                result.sensor_volts[a0:a1],
            ),
        ],
        case["frequencies_hz"],
    )
    case["plots"] = [f"{name}-spectra.png"]
    if not case.get("speed_changes"):
        times, levels = tone_levels_over_time(result.sensor_volts, case["frequencies_hz"], fs, scale)
        optimum = [p["optimum_db"] for p in case["points"].values()]
        plots.convergence(out / f"{name}-convergence.png", case["name"], times, levels, sensors, optimum,
                          scenario.control_on_s)  # fmt: skip
        case["plots"].append(f"{name}-convergence.png")
        return
    assert reference is not None, "a case whose speed changes is compared with its open-loop twin"
    rpm, freqs, labels = order_tracks.order_frequencies(scenario, result.sensor_volts.shape[0])
    controlled = order_tracks.track(result.sensor_volts, rpm, freqs, fs, scale, labels)
    uncontrolled = order_tracks.track(reference.sensor_volts, rpm, freqs, fs, scale, labels)
    plots.order_tracks(out / f"{name}-order-tracks.png", case["name"], sensors, controlled, uncontrolled)
    gear = gear_at(scenario.excitation, controlled.times_s)
    order_tracks.write_csv(out / f"{name}-order-tracks.csv", controlled, uncontrolled, sensors, gear)
    case["plots"].append(f"{name}-order-tracks.png")
    case["data"] = [f"{name}-order-tracks.csv"]
    sweep = sweep_span(scenario)
    if sweep is None:
        case["notes"] = case.get("notes", []) + ["no Campbell diagram: the speed never sweeps 10 % of its top"]
        return
    start_s, stop_s, rising = sweep
    end = min(int(stop_s * fs), rpm.size) - 1  # the sweep's last sample, before what follows it
    # Orders per revolution in the gear engaged at the sweep's end, where the labels go.
    per_rev = [
        (label, float(freqs[end, k] / rpm[end] * 60.0))
        for k, label in enumerate(labels)
        if rpm[end] > 0 and freqs[end, k] > 0
    ]
    if plots.campbell(
        out / f"{name}-campbell.png",
        case["name"],
        sensors,
        fs,
        scale,
        scenario.excitation.rpm.at,
        result.sensor_volts,
        reference.sensor_volts,
        per_rev,
        (start_s, stop_s),
        "run-up" if rising else "coast-down",
    ):
        case["plots"].append(f"{name}-campbell.png")
    else:
        case["notes"] = case.get("notes", []) + ["no Campbell diagram: the sweep is shorter than 0.4 s"]


def write_open_loop(out: Path, scenario: Scenario, result: SimResult) -> list[str]:
    """A run without a controller: its spectra over the whole run (after the first 0.1 s)."""
    scale = accel_scale(plant_of(scenario, result), result.fs_hz)
    start = min(int(0.1 * result.fs_hz), result.sensor_volts.shape[0] // 2)
    plots.spectra(out / "spectra.png", "open loop", result.fs_hz, list(scenario.sensors), scale,
                  [(f"{start / result.fs_hz:g} s to the end", result.sensor_volts[start:])], [])  # fmt: skip
    return ["spectra.png"]


REPORT_FILES = (
    "change.png", "spectra.png", "summary.txt", "summary.html", "results.json", "*-spectra.png",
    "*-convergence.png", "*-order-tracks.png", "*-order-tracks.csv", "*-campbell.png", "timeseries.npz",
)  # fmt: skip


def clear_previous(out: Path) -> None:
    """Remove an earlier report's files from a folder that is used again, so that no figure
    of another run is left beside the new ones."""
    for pattern in REPORT_FILES:
        for old in out.glob(pattern):
            old.unlink(missing_ok=True)


def _sentence(text: str) -> str:
    return text[:1].upper() + text[1:]


def _span(window: list[float]) -> str:
    return f"{window[0]:g}-{window[1]:g} s"


def sweep_span(scenario: Scenario) -> tuple[float, float, bool] | None:
    """(start, stop, rising) in s of the profile's longest stretch of one direction (merged
    over its points), if it spans 10 % of the top speed within the run."""
    profile = scenario.excitation.rpm
    times = np.clip(np.asarray(profile.times_s, dtype=float), 0.0, scenario.duration_s)
    times = np.unique(np.concatenate([[0.0], times, [scenario.duration_s]]))
    rpm = profile.at(times)
    best: tuple[float, float, float, bool] | None = None
    i = 0
    while i < times.size - 1:
        direction = np.sign(rpm[i + 1] - rpm[i])
        j = i + 1
        while j < times.size - 1 and np.sign(rpm[j + 1] - rpm[j]) == direction and direction != 0:
            j += 1
        change = abs(float(rpm[j] - rpm[i]))
        if direction != 0 and (best is None or change > best[0]):
            best = (change, float(times[i]), float(times[j]), bool(direction > 0))
        i = j
    if best is None or best[0] < 0.1 * max(float(rpm.max()), 1.0):
        return None
    return best[1], best[2], best[3]


def _configuration_html(case: dict[str, Any]) -> str:
    config = case.get("configuration")
    if not config:
        return ""
    return f"<details><summary>configuration</summary><pre>{html.escape(config)}</pre></details>"


def _case_html(c: dict[str, Any]) -> str:
    head = html.escape(f"{c['name']} ({c['algorithm']}, {', '.join(f'{f:.0f}' for f in c['frequencies_hz'])} Hz)")
    cells = "".join(
        f"<tr><td>{html.escape(p)}{' (failed)' if 'failed' in v else (' (clipped)' if v.get('clipped') else '')}"
        f"</td><td>{v['before_db']:.1f}</td><td>{v['after_db']:.1f}</td>"
        f"<td>{v['change_db']:+.1f}</td><td>{v['optimum_db']:.1f}</td></tr>"
        for p, v in c["points"].items()
    )
    whole = c.get("drive_run", {})
    drive = "".join(
        f"<li>{html.escape(a)}: {d['peak_v']:.1f} V peak, {d['rms_v']:.1f} V RMS, "
        f"{c['drive_limit_v'] - d['peak_v']:.1f} V below the {c['drive_limit_v']:.0f} V limit; over the "
        f"controlled run (to a fault) {whole.get(a, {}).get('peak_v', 0.0):.1f} V peak, "
        f"{whole.get(a, {}).get('seconds_at_limit', 0.0):.3f} s at the limit</li>"
        for a, d in c.get("drive", {}).items()
    )
    swept = c.get("window_rpm")
    speed = ""
    if swept:
        speed = f" The speed in the after window: {swept[0]:g}-{swept[1]:g} rpm"
        if swept[1] - swept[0] > 0.01 * max(swept[1], 1.0):
            speed += " (it changes: the levels follow each order's phase; the optimum uses the paths at the mean)"
        speed += "."
    windows = (
        f"<p>Before: {_span(c['before_window_s'])} of {html.escape(c['before_source'])}; "
        f"after: {_span(c['evaluation_window_s'])} of the controlled run.{speed} "
        f"{_sentence(html.escape(convergence_text(c)))}; "
        f"{c['multiplications_per_sample']} multiplications per sample.</p>"
    )
    imgs = "".join(f'<img src="{p}" width="640">' for p in c.get("plots", []))
    imgs += "".join(f"<p>{html.escape(n)}</p>" for n in c.get("notes", []))
    data = "".join(f'<a href="{p}">{html.escape(p)}</a> ' for p in c.get("data", []))
    return (
        f"<h2>{head}</h2>{windows}<table border=1 cellpadding=3><tr><th>point</th><th>before</th><th>after</th>"
        f"<th>change</th><th>optimum</th></tr>{cells}</table><p>Drive in the after window:</p><ul>{drive}</ul>"
        f"{_configuration_html(c)}<p>{imgs}</p><p>{data}</p>"
    )


def write_report(
    out: Path, fs_hz: float, cases: list[dict[str, Any]], title: str, extra: dict[str, Any], figures: Sequence[str] = ()
) -> None:
    """results.json, summary.txt and summary.html; the change bars when there are cases."""
    out.mkdir(parents=True, exist_ok=True)
    points = list(cases[0]["points"]) if cases else []
    figures = list(figures)
    if cases:
        plots.change_bars(out / "change.png", cases, points)
        figures.insert(0, "change.png")
    results = {"fs_hz": fs_hz, "cases": cases, **extra}
    (out / "results.json").write_text(json.dumps(results, indent=2, default=_json_default))
    text = "\n\n".join([title] + [case_table(c) for c in cases] + ([OPTIMUM_MEANING] if cases else []))
    (out / "summary.txt").write_text(text + "\n")
    methods = (
        f"<p>Levels in {LEVELS}, from the sensor volts through the sensor chain's gain at each frequency. "
        "Table levels: synchronous demodulation at each harmonic over the stated windows (rectangular); "
        "the change is after minus before, summed in power over the harmonics. "
        f"Spectra: Welch, {plots.SPECTRUM_WINDOW} window, {plots.SPECTRUM_NPERSEG} samples per segment, "
        "half overlap, RMS per line. Convergence and order tracks: Hann blocks along each harmonic's phase.</p>"
        f"<p>{html.escape(OPTIMUM_MEANING)}</p>"
        if cases
        else f"<p>Levels in {LEVELS}. No controller ran.</p>"
    )
    images = "".join(f'<img src="{f}" width="900">' for f in figures)
    (out / "summary.html").write_text(
        f"<html><head><meta charset='utf-8'><title>{html.escape(title)}</title></head>"
        f"<body><h1>{html.escape(title)}</h1>{methods}{images}{''.join(_case_html(c) for c in cases)}</body></html>"
    )


def _json_default(value: Any) -> Any:
    if isinstance(value, np.integer | np.floating):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
