"""The `avc` command: one subcommand per job; `avc SUBCOMMAND --help` explains each."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence


def _cmd_version(args: argparse.Namespace) -> int:
    from . import __version__
    from .native import ffi, lib

    print(f"avc {__version__}, control core {ffi.string(lib.avc_version()).decode()}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from . import demo

    results = demo.run_demo(Path(args.out), seconds=args.seconds, progress=not args.json)
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    else:
        print("The study's controller case on the simulated demonstration gearbox: 3rd gear rig tones")
        print("1958/2500/2936/4056 Hz, control at 2500 Hz, actuator at P10, firmware in the loop.\n")
        print(demo.format_results(results))
        print(f"\nreport: {args.out}/summary.html, results.json, plots")
    return 0


def _cmd_bench_core(args: argparse.Namespace) -> int:
    from . import bench_core

    report = bench_core.run(samples=args.samples)
    print(json.dumps(report, indent=2) if args.json else bench_core.format_table(report))
    return 0


def _cmd_bench_m7(args: argparse.Namespace) -> int:
    from . import bench_m7

    report = bench_m7.run()
    print(json.dumps(report, indent=2) if args.json else bench_m7.format_table(report))
    return 0 if all(c["ok"] for c in report["configs"]) else 1


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from avc_sim import bench

    report = bench.measure(seconds=args.seconds, repeats=args.repeats)
    print(json.dumps(report, indent=2) if args.json else bench.format_report(report))
    return 0


def _cmd_sim_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from avc_sim.runner import run

    from . import report, scenario
    from .cases import evaluate

    loaded = scenario.load(args.scenario)
    out = Path(args.out or f"reports/{loaded.path.stem}")
    out.mkdir(parents=True, exist_ok=True)
    result = run(loaded.scenario, progress=not args.json)
    result.save_npz(out / "timeseries.npz")
    cases = []
    if loaded.scenario.controller is not None:
        case = evaluate(loaded.path.stem, loaded.scenario, result)
        report.write_case(out, case, loaded.scenario, result)
        cases.append(case)
    extra = {
        "scenario": str(loaded.path),
        "duration_s": loaded.scenario.duration_s,
        "control_on_s": loaded.scenario.control_on_s,
        "timing_s": result.timing_s,
    }
    report.write_report(out, result.fs_hz, cases, f"avc sim run {loaded.path.name}", extra)
    if args.json:
        print((out / "results.json").read_text())
    else:
        for case in cases:
            print(report.case_table(case))
        print(f"\nreport: {out}/summary.html, results.json, timeseries.npz")
    return 0


def _cmd_sim_examples(args: argparse.Namespace) -> int:
    from .scenario import EXAMPLES

    for path in sorted(EXAMPLES.glob("*.toml")):
        first = path.read_text().splitlines()[0].lstrip("# ")
        print(f"{path.stem:<22}{first}")
    return 0


def _cmd_plant_show(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .plant_show import show

    print(show(args.plant, Path(args.out)))
    return 0


def _cmd_plant_export(args: argparse.Namespace) -> int:
    from avc_sim.export import export_frf
    from avc_sim.model import load_model

    model = load_model(args.plant)
    data = export_frf(model, args.out, fs_hz=args.fs, gear=args.gear)
    print(
        f"wrote {args.out}: secondary {data['secondary'].shape} (freqs, points, candidates), "
        f"primary {data['primary'].shape}, {data['freqs_hz'][0]:.0f}-{data['freqs_hz'][-1]:.0f} Hz"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="avc",
        description="Active vibration control of gear whine: firmware core, simulator and bench tools.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    version = sub.add_parser(
        "version",
        help="print the package and native core versions",
        description="Print the package version and the build of the native control core.",
    )
    version.set_defaults(func=_cmd_version)

    demo = sub.add_parser(
        "demo",
        help="run the controller demonstration (the README's main job)",
        description="Run every FxLMS variant of the firmware core in closed loop on the study's 2500 Hz case "
        "and print levels before and after control next to the least-squares optimum.",
    )
    demo.add_argument("--seconds", type=float, default=2.5, help="simulated time per case (default 2.5)")
    demo.add_argument("--out", default="reports/demo", help="report folder (default reports/demo)")
    demo.add_argument("--json", action="store_true", help="print the results as JSON")
    demo.set_defaults(func=_cmd_demo)

    bench = sub.add_parser(
        "bench",
        help="benchmarks that print figures",
        description="Benchmarks: they print measured figures, they do not pass or fail.",
    )
    bench_sub = bench.add_subparsers(dest="bench", metavar="BENCH", required=True)
    core = bench_sub.add_parser(
        "core",
        help="multiplications and native time per controller step",
        description="Per configuration (SISO, SIMO 7x1, SIMO 7x4x2, switched, mixed, projected): the core's "
        "multiplication count per sample and the native time per step.",
    )
    core.add_argument("--samples", type=int, default=200_000, help="samples per timed repeat (default 200000)")
    core.add_argument("--json", action="store_true", help="print the report as JSON")
    core.set_defaults(func=_cmd_bench_core)
    m7 = bench_sub.add_parser(
        "m7",
        help="instructions per sample on an emulated Cortex-M7 (QEMU)",
        description="Build the bare-metal image of the controller, drivers and sample loop, run it in QEMU's "
        "mps2-an500 with -icount and print instructions per sample of the controller and of the full "
        "interrupt path, with their share of a 600 MHz budget at 20, 50 and 100 kHz.",
    )
    m7.add_argument("--json", action="store_true", help="print the report as JSON")
    m7.set_defaults(func=_cmd_bench_m7)
    simb = bench_sub.add_parser(
        "sim",
        help="closed-loop simulator speed against real time",
        description="Run the default closed loop (demonstration gearbox, 8 sensors, 1 actuator, 4 harmonics, "
        "20 kHz, firmware in the loop) and print how many times faster than real time it runs.",
    )
    simb.add_argument("--seconds", type=float, default=10.0, help="simulated time per repeat (default 10)")
    simb.add_argument("--repeats", type=int, default=3, help="repeats, best reported (default 3)")
    simb.add_argument("--json", action="store_true", help="print the report as JSON")
    simb.set_defaults(func=_cmd_bench_sim)

    plant = sub.add_parser(
        "plant", help="plant models: FRF export", description="Work with modal plant models (the simulator's UUT)."
    )
    plant_sub = plant.add_subparsers(dest="plant_command", metavar="ACTION", required=True)
    export = plant_sub.add_parser(
        "export",
        help="write secondary and primary FRFs as npz",
        description="Export the discrete-time secondary paths (every candidate to every sensor point, sensor volts "
        "per actuator volt, coupled actuator) and the primary path of a gear as an npz file.",
    )
    export.add_argument("out", help="output .npz")
    export.add_argument("--plant", default=None, help="model file (default: the demonstration gearbox)")
    export.add_argument("--fs", type=float, default=20000.0, help="loop rate in Hz (default 20000)")
    export.add_argument("--gear", type=int, default=3, help="gear of the primary path (default 3)")
    export.set_defaults(func=_cmd_plant_export)
    show = plant_sub.add_parser(
        "show",
        help="summary and plots of a plant's modes and FRFs",
        description="Print a plant model's modes, damping and points, and plot its mode "
        "table and the secondary paths of every candidate.",
    )
    show.add_argument("--plant", default=None, help="model file (default: the demonstration gearbox)")
    show.add_argument("--out", default="reports/plant", help="folder for the plots (default reports/plant)")
    show.set_defaults(func=_cmd_plant_show)

    sim = sub.add_parser(
        "sim",
        help="run simulated scenarios",
        description="Closed-loop runs of the simulated gearbox with the firmware in the loop.",
    )
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="ACTION", required=True)
    sim_run = sim_sub.add_parser(
        "run",
        help="run a scenario file (or a shipped example by name)",
        description="Run a scenario TOML file (keys: see `avc sim examples` and host/avc/scenario.py) and write "
        "results.json, timeseries.npz, plots and a summary.",
    )
    sim_run.add_argument("scenario", help="scenario .toml, or the name of a shipped example")
    sim_run.add_argument("--out", default=None, help="report folder (default reports/<scenario name>)")
    sim_run.add_argument("--json", action="store_true", help="print results.json")
    sim_run.set_defaults(func=_cmd_sim_run)
    sim_examples = sim_sub.add_parser(
        "examples",
        help="list the shipped example scenarios",
        description="List the example scenarios that ship with the package.",
    )
    sim_examples.set_defaults(func=_cmd_sim_examples)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from avc_sim.model import ModelError

    from .controller import ConfigError
    from .native import NativeBuildError
    from .scenario import ScenarioError

    try:
        return int(args.func(args))
    except (ConfigError, NativeBuildError, ModelError, ScenarioError) as exc:
        print(f"avc: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
