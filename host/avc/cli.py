"""The `avc` command: one subcommand per job; `avc SUBCOMMAND --help` explains each."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence

from .cli_types import integer, number


def _cmd_version(args: argparse.Namespace) -> int:
    from . import __version__
    from .native import ffi, lib

    print(f"avc {__version__}, control core {ffi.string(lib.avc_version()).decode()}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from pathlib import Path

    from . import demo

    results = demo.run_demo(Path(args.out), seconds=args.seconds, progress=not args.json, bench=args.bench)
    if args.json:
        print(json.dumps(results, indent=2, default=str))
    else:
        print("The study's controller case on the simulated demonstration gearbox: 3rd gear rig tones")
        print("1958/2500/2936/4056 Hz, control at 2500 Hz, actuator at P4, firmware in the loop.")
        if args.bench:
            print("As a bench sees it: the table from a simulated stepped-sine identification, more sensor and")
            print("broadband noise, the modes 0.3 % lower and the actuator 10 % weaker than at identification.")
        print()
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


def _cmd_bench_spi(args: argparse.Namespace) -> int:
    from . import bench_spi

    report = bench_spi.run()
    print(json.dumps(report, indent=2) if args.json else bench_spi.format_table(report))
    return 0 if all(p["ok"] for b in report["buses"] for p in b["parameters"]) else 1


def _cmd_bench_sim(args: argparse.Namespace) -> int:
    from avc_sim import bench

    report = bench.measure(seconds=args.seconds, repeats=args.repeats)
    print(json.dumps(report, indent=2) if args.json else bench.format_report(report))
    return 0


def _cmd_bench_speed(args: argparse.Namespace) -> int:
    from avc_sim import bench_speed

    report = bench_speed.measure(progress=not args.json)
    print(json.dumps(report, indent=2) if args.json else bench_speed.format_report(report))
    return 0


def _cmd_bench_robustness(args: argparse.Namespace) -> int:
    from . import bench_robustness

    report = bench_robustness.measure(progress=not args.json)
    print(json.dumps(report, indent=2) if args.json else bench_robustness.format_report(report))
    return 0


def _cmd_bench_link(args: argparse.Namespace) -> int:
    from . import bench_link
    from .inputs import InputError, csv_list
    from .scenario import board_rate_problem, highest_board_rate_hz

    # The virtual board runs polled: the board's own limit and the rates its timer makes.
    rates = csv_list(args.rates, "--rates", float, 5000.0, float(highest_board_rate_hz(False)))
    for rate in rates:
        rate_problem = board_rate_problem(rate, False, "a pipelined board")
        if rate_problem is not None:
            raise InputError(f"--rates {rate_problem}")
    report = bench_link.measure(rates, args.seconds, progress=not args.json)
    print(json.dumps(report, indent=2) if args.json else bench_link.format_report(report))
    return 0


def _cmd_sim_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from avc_sim.runner import run

    from . import projected, report, scenario
    from .cases import evaluate, needs_twin, open_loop_twin
    from .inputs import InputError

    loaded = scenario.load(args.scenario)
    out = Path(args.out or f"reports/{loaded.path.stem}")
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file; give a folder for the report")
    twin = None
    ratio = None
    measured = None
    if projected.wanted(loaded.scenario):
        # As a bench does before it switches projected error on: record the running
        # condition open loop, and take the transmissibility from that recording.
        twin = open_loop_twin(loaded.scenario, progress=not args.json)
        try:
            measured = projected.transmissibility(loaded.scenario, twin)
        except projected.MeasurementError as exc:
            raise InputError(f"{loaded.path}: {exc}") from None
        ratio = projected.table(measured, loaded.scenario.fs_hz)
        if measured.warning() is not None:
            print(f"avc: warning: {loaded.path}: {measured.warning()}", file=sys.stderr)
    # Only now, with nothing left to refuse, does the folder lose an earlier report.
    out.mkdir(parents=True, exist_ok=True)
    report.clear_previous(out)
    result = run(loaded.scenario, progress=not args.json, drive=loaded.drive(), transmissibility=ratio)
    result.save_npz(out / "timeseries.npz")
    cases = []
    figures: list[str] = []
    if loaded.scenario.controller is not None:
        if needs_twin(loaded.scenario) and twin is None:
            twin = open_loop_twin(loaded.scenario, progress=not args.json)
        reference = twin if needs_twin(loaded.scenario) else None
        case = evaluate(loaded.path.stem, loaded.scenario, result, reference=reference)
        if measured is not None:
            case["notes"] = [projected.note(measured)] + case["notes"]
        report.write_case(out, case, loaded.scenario, result, reference)
        cases.append(case)
    else:
        figures = report.write_open_loop(out, loaded.scenario, result)
    extra = {
        "scenario": str(loaded.path),
        "duration_s": loaded.scenario.duration_s,
        "control_on_s": loaded.scenario.control_on_s,
        "bus_pipeline": loaded.scenario.bus_pipeline,
        "timing_s": result.timing_s,
    }
    if measured is not None:
        extra["transmissibility"] = projected.describe(measured)
    report.write_report(out, result.fs_hz, cases, f"avc sim run {loaded.path.name}", extra, figures)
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


def _cmd_plant_import(args: argparse.Namespace) -> int:
    from pathlib import Path

    from avc_sim.model import ModelError, load_model

    from .inputs import InputError
    from .plant_import import import_model

    model = import_model(
        args.source, args.points, args.gears, args.damping, args.units, args.name, args.input_matrix, args.output_matrix
    )
    # Read back with the simulator's own reader (what every tool will see) before the
    # output takes its name: a model that does not load never replaces a good file.
    out = Path(args.out)
    staged = out.with_name(out.name + ".partial")
    try:
        model.save(staged)
        check = load_model(staged)
    except ModelError as exc:
        staged.unlink(missing_ok=True)
        reason = str(exc).removeprefix(f"{staged}: ")
        raise InputError(f"{args.source}: the imported model is not usable: {reason}") from None
    except OSError as exc:
        raise InputError(f"--out {args.out}: cannot be written ({exc.strerror or exc})") from None
    staged.replace(out)
    kinds = ", ".join(
        f"{len(check.names(k))} {k}" for k in ("sensor", "reference", "candidate", "bearing", "mesh") if check.names(k)
    )
    print(
        f"wrote {args.out}: {check.freqs_hz.size} modes {check.freqs_hz[0]:.1f}-{check.freqs_hz[-1]:.1f} Hz at "
        f"{len(check.points)} points ({kinds})"
    )
    if check.description:
        print(f"  {check.description}")
    return 0


def _cmd_plant_couple(args: argparse.Namespace) -> int:
    from avc_sim.model import load_model

    from .plant_couple import couple_file

    model = couple_file(args.assembly)
    model.save(args.out)
    check = load_model(args.out)
    print(
        f"wrote {args.out}: {check.freqs_hz.size} modes {check.freqs_hz[0]:.1f}-{check.freqs_hz[-1]:.1f} Hz at "
        f"{len(check.points)} points; {check.description}"
    )
    return 0


def _cmd_plant_export(args: argparse.Namespace) -> int:
    from avc_sim.export import export_frf
    from avc_sim.model import load_model

    from .inputs import InputError, gear_of
    from .scenario import board_rate_problem

    rate_problem = board_rate_problem(args.fs, args.bus_pipeline, "--bus-pipeline (two samples more loop latency)")
    if rate_problem is not None:
        raise InputError(f"--fs {rate_problem}")
    model = load_model(args.plant)
    from .inputs import npz_path

    data = export_frf(
        model, args.out, fs_hz=args.fs, gear=gear_of(model, args.gear), progress=True, bus_pipeline=args.bus_pipeline
    )
    print(
        f"wrote {npz_path(args.out)}: secondary {data['secondary'].shape} (freqs, points, candidates), "
        f"primary {data['primary'].shape}, {data['freqs_hz'][0]:.0f}-{data['freqs_hz'][-1]:.0f} Hz"
    )
    return 0


def _placement_frf(args: argparse.Namespace):  # noqa: ANN202
    from .placement.frfset import FrfSet

    points = args.points.split(",") if args.points else None
    frf = FrfSet.load(args.frf, points)
    if points is None:  # the mounting points by default, not the EOL reference
        frf = frf.with_points([p for p in frf.point_names if p != "EOL"])
    from .inputs import InputError, csv_list

    for option, given, names, field in (
        ("--clutch-points", args.clutch_points, frf.point_names, "point_housing"),
        ("--clutch-candidates", args.clutch_candidates, frf.candidate_names, "candidate_housing"),
    ):
        if given:
            clutch = set(csv_list(given, option))
            unknown = sorted(clutch - set(names))
            if unknown:
                raise InputError(f"{option}: {', '.join(unknown)} not in {args.frf} (there: {', '.join(names)})")
            frf = _replace_housing(frf, field, names, clutch)
    return frf.band(*args.band)


def _replace_housing(frf, field: str, names, clutch):  # noqa: ANN001, ANN202
    from dataclasses import replace

    return replace(frf, **{field: tuple("clutch" if n in clutch else "transverse" for n in names)})


def _frequency_weights(args: argparse.Namespace, freqs):  # noqa: ANN001, ANN202
    if not args.weights:
        return None
    import numpy as np

    from .inputs import InputError

    try:
        table = np.loadtxt(args.weights, delimiter=",", ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(f"{args.weights}: expected CSV rows of frequency_hz,weight ({exc})") from None
    if table.shape[1] != 2 or table.shape[0] < 2 or not np.all(np.isfinite(table)) or np.any(np.diff(table[:, 0]) <= 0):
        raise InputError(f"{args.weights}: expected at least two rows of frequency_hz,weight, frequencies increasing")
    if np.any(table[:, 1] < 0):
        raise InputError(f"{args.weights}: weights must not be negative")
    return np.interp(freqs, table[:, 0], table[:, 1])


def _cmd_place_single(args: argparse.Namespace) -> int:
    from pathlib import Path

    from .placement import report
    from .placement.scores import single_scores

    frf = _placement_frf(args)
    result = single_scores(frf, args.beta, _frequency_weights(args, frf.freqs_hz))
    if args.plot:
        report.modal_map(Path(args.plot), frf.candidate_names, frf.freqs_hz, result["modal_map"], args.beta)
    result.pop("modal_map")
    print(json.dumps(result, indent=2) if args.json else report.singles_table(result))
    return 0


def _cmd_place_pairs(args: argparse.Namespace) -> int:
    from .placement import report
    from .placement.scores import decide_pairs, direct_cross, pair_scores, set_scores

    frf = _placement_frf(args)
    weights = _frequency_weights(args, frf.freqs_hz)
    if args.size != 2:
        result = set_scores(frf, args.size, args.beta, weights)
        print(
            json.dumps(result, indent=2)
            if args.json
            else "\n".join(
                f"{'+'.join(r['set']):<20}{r['modal_direct']:>8.0f}{r['spatial_hat_direct']:>8.3f}"
                f"{r['spatial_hat_cross']:>8.3f}"
                for r in result["sets"][:20]
            )
            + f"\nchoice: {result['choice']}"
        )
        return 0
    client = None
    if args.workers or args.scheduler:
        from distributed import Client, LocalCluster

        client = (
            Client(args.scheduler)
            if args.scheduler
            else Client(LocalCluster(n_workers=args.workers, threads_per_worker=1, dashboard_address=None))
        )
    try:
        scores = pair_scores(
            direct_cross(frf), frf.candidate_housing, args.beta, weights, executor=client, progress=not args.json
        )
    finally:
        if client is not None:
            client.close()
    result = decide_pairs(frf.candidate_names, scores, frf.freqs_hz.size)
    print(json.dumps(result, indent=2) if args.json else report.pairs_table(result))
    return 0


def _cmd_place_attenuation(args: argparse.Namespace) -> int:
    import numpy as np

    from .inputs import InputError, open_npz
    from .placement import report
    from .placement.attenuation import disagreements, singles_and_pairs
    from .placement.mounting import Mounting
    from .placement.scores import single_scores

    frf = _placement_frf(args)
    try:
        tones = [float(t) for t in args.tones.split(",")]
    except ValueError:
        raise InputError(f"--tones {args.tones!r}: expected comma-separated frequencies in Hz") from None
    if not tones or any(not np.isfinite(t) or not frf.freqs_hz[0] <= t <= frf.freqs_hz[-1] for t in tones):
        raise InputError(
            f"--tones {args.tones}: each tone must lie in the FRF band {frf.freqs_hz[0]:g}-{frf.freqs_hz[-1]:g} Hz"
        )
    if args.recording:
        from .design.frf import load_recording
        from .levels import tone_phasors

        rec = load_recording(args.recording)
        with open_npz(args.recording, "a simulator timeseries.npz") as z:
            control_on = z.scalar("control_on_s", 0.0, 1e6, "s") if "control_on_s" in z else 0.0
        missing = [p for p in frf.point_names if p not in rec.channels]
        if missing:
            raise InputError(
                f"{args.recording}: no channel for {', '.join(missing)} (channels: {', '.join(rec.channels)})"
            )
        fs = rec.fs_hz
        volts = np.stack([rec.get(p) for p in frf.point_names], axis=1)
        stop = int(control_on * fs) if control_on > 0 else volts.shape[0]
        if stop < int(0.1 * fs) or stop * min(tones) / fs < 20:
            raise InputError(
                f"{args.recording}: {stop / fs:.3g} s before control is too short to measure the disturbance "
                "(at least 0.1 s and 20 periods of the lowest tone)"
            )
        disturbance = np.array([tone_phasors(volts, f, fs, min(int(0.1 * fs), stop // 2), stop) for f in tones])
        mounting = None
        source = f"as recorded before control in {args.recording} (with the actuators mounted there)"
    else:
        with open_npz(args.frf, "an FRF export with a primary path (avc plant export)") as z:
            if "primary" not in z:
                raise z.fail(None, "no 'primary' array: give --recording with the disturbance before control")
            names = z.names("point_names")
            freqs = z.array("freqs_hz", ndim=1)
            prim_all = z.array("primary", ndim=2, complex_ok=True)
            if prim_all.shape != (freqs.size, len(names)):
                raise z.fail("primary", f"shape {prim_all.shape} does not match ({freqs.size}, {len(names)})")
            rows = [names.index(p) for p in frf.point_names]
            mounting = Mounting.from_npz(z, rows)
        source = (
            "each set mounted (its actuators' passive stiffness coupled to the exported bare structure)"
            if mounting is not None
            else f"bare structure: {args.frf} has no mounting data (export it again with avc plant export)"
        )
        prim = prim_all[:, rows]
        disturbance = np.array(
            [
                np.interp(f, freqs, prim[:, k].real) + 1j * np.interp(f, freqs, prim[:, k].imag)
                for f in tones
                for k in range(len(rows))
            ]
        ).reshape(len(tones), -1)
        disturbance *= args.force
    result = singles_and_pairs(frf, tones, disturbance, args.amplitude_limit, mounting, args.force)
    result["disturbance"] = source
    energy = [c["name"] for c in single_scores(frf, args.beta)["candidates"]]
    result["compare_with_energy"] = disagreements(energy, [r["set"][0] for r in result["singles"]])
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        print(f"disturbance: {source}")
        print("singles by achievable attenuation (dB re the structure without them, sum over the mounting points):")
        print(report.attenuation_table(result["singles"]))
        print("\npairs:")
        print(report.attenuation_table(result["pairs"], top=8))
        cmp = result["compare_with_energy"]
        print(
            f"\nenergy-based choice {cmp['energy_choice']}, attenuation-based choice {cmp['attenuation_choice']}"
            + ("" if cmp["same_choice"] else "  <- they disagree")
        )
        for m in cmp["moved_two_or_more"]:
            print(f"  {m['name']}: rank {m['energy_rank']} by energy, {m['attenuation_rank']} by attenuation")
    return 0


def _cmd_place_check(args: argparse.Namespace) -> int:
    import tempfile

    from avc_sim.model import load_model

    from .placement.check import consistency

    with tempfile.TemporaryDirectory() as tmp:
        result = consistency(
            load_model(args.plant), f"{tmp}/frf.npz", seconds=args.seconds, beta=args.beta, progress=not args.json
        )
    print(
        json.dumps(result, indent=2)
        if args.json
        else "\n".join(
            [
                f"exact FRFs:      single {result['exact']['single']}, pair {'+'.join(result['exact']['pair'])}",
                f"identified FRFs: single {result['identified']['single']}, "
                f"pair {'+'.join(result['identified']['pair'])}",
                f"median coherence {result['median_coherence']:.3f}",
                *result["notes"],
            ]
        )
    )
    return 0


def _cmd_bench_place(args: argparse.Namespace) -> int:
    from .placement import bench

    report = bench.measure(args.candidates, args.freqs, tuple(args.workers), progress=True)
    print(json.dumps(report, indent=2) if args.json else bench.format_report(report))
    return 0


def _add_placement_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("frf", help="FRF npz in the simulator's export layout (avc plant export)")
    p.add_argument(
        "--band",
        nargs=2,
        type=number(0.0, 1e6, "Hz"),
        default=(500.0, 5000.0),
        metavar=("LO", "HI"),
        help="frequency band in Hz (default 500 5000)",
    )
    p.add_argument(
        "--beta", type=number(0.01, 1.0), default=0.8, help="modal controllability threshold beta_m (default 0.8)"
    )
    p.add_argument("--points", help="comma-separated mounting points (default: all but EOL)")
    p.add_argument("--clutch-points", help="points on the clutch case (default: from the file)")
    p.add_argument("--clutch-candidates", help="candidates on the clutch case (default: from the file)")
    p.add_argument("--weights", help="CSV of frequency,weight pairs (interpolated) for the scores")
    p.add_argument("--json", action="store_true", help="print JSON")


def build_parser() -> argparse.ArgumentParser:
    from . import __version__
    from .cli_types import Parser

    parser = Parser(
        prog="avc",
        description="Active vibration control of gear whine: firmware core, simulator and bench tools.",
    )
    parser.add_argument("--version", action="version", version=f"avc {__version__}")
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
    demo.add_argument(
        "--seconds", type=number(0.5, 600.0, "s"), default=2.5, help="simulated time per case (default 2.5)"
    )
    demo.add_argument("--out", default="reports/demo", help="report folder (default reports/demo)")
    demo.add_argument("--json", action="store_true", help="print the results as JSON")
    demo.add_argument(
        "--bench",
        action="store_true",
        help="the bench-realistic set: each case's table from a simulated stepped-sine identification, more "
        "noise, a structure that changed since (adds about 2 minutes of identification)",
    )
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
    core.add_argument(
        "--samples", type=integer(1000, 10**8), default=200_000, help="samples per timed repeat (default 200000)"
    )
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
    spib = bench_sub.add_parser(
        "spi",
        help="the board's SPI timing per data-sheet parameter; highest 8-channel rate",
        description="The LPSPI settings the board layer computes from the AD7928's and MCP4922's data-sheet "
        "needs, each timing parameter they produce beside the data sheet's limit (derived here independently "
        "of the firmware's chip models), and the highest 8-channel sample rate the ADC bus allows. Exit 1 if a "
        "parameter is violated.",
    )
    spib.add_argument("--json", action="store_true", help="print the report as JSON")
    spib.set_defaults(func=_cmd_bench_spi)
    simb = bench_sub.add_parser(
        "sim",
        help="closed-loop simulator speed against real time",
        description="Run the default closed loop (demonstration gearbox, 8 sensors, 1 actuator, 4 harmonics, "
        "20 kHz, firmware in the loop) and print how many times faster than real time it runs.",
    )
    simb.add_argument(
        "--seconds", type=number(0.1, 3600.0, "s"), default=10.0, help="simulated time per repeat (default 10)"
    )
    simb.add_argument("--repeats", type=integer(1, 100), default=3, help="repeats, best reported (default 3)")
    simb.add_argument("--json", action="store_true", help="print the report as JSON")
    simb.set_defaults(func=_cmd_bench_sim)
    speedb = bench_sub.add_parser(
        "speed",
        help="attenuation through a run-up with the speed from CAN and from a tachometer, against the exact speed",
        description="The study's run-up (3rd gear, 1000 to 5000 1/min in 90 s, mesh orders 1 and 2, firmware in "
        "the loop) once per speed source: CAN frames (100 Hz, 0.25 1/min, 2 ms old) and a 1-pulse tachometer "
        "(1 us jitter) through the board's own trackers, the exact speed as the reference; then a 0.5 s "
        "silence (SPEED_LOST, restart) and a change to 4th gear. Prints each order's residual (controlled / "
        "uncontrolled level) beside the exact-speed one. Runs on the demonstration housing alone (housing-demo), "
        "where its targets were set.",
    )
    speedb.add_argument("--json", action="store_true", help="print the report as JSON")
    speedb.set_defaults(func=_cmd_bench_speed)
    robust = bench_sub.add_parser(
        "robustness",
        help="adaptation with a wrong or drifting path: final level against the optimum",
        description="SIMO, switched and mixed error at 2500 Hz on the demonstration housing alone (housing-demo, "
        "whose 2513 Hz mode the cases are built on), path tracking off and "
        "on, against a table 150 degrees off, 2 % modal drift over 60 s through the 2513 Hz mode, an actuator "
        "with 0.3 of its table's gain, and two actuators of unequal authority. Prints each run's objective in "
        "its last second and the least-squares optimum for the plant as it is then, in dB re the same window "
        "without control, and the faults that latched; the 150-degree table and the drift with tracking again for "
        "six excitation seeds (each another disturbance pattern and noise), and the two unequal actuators' "
        "convergence from rest. "
        "A few minutes.",
    )
    robust.add_argument("--json", action="store_true", help="print the report as JSON")
    robust.set_defaults(func=_cmd_bench_robustness)
    placeb = bench_sub.add_parser(
        "place",
        help="FE-size placement: singles, pairs, memory, 1 and 2 Dask workers",
        description="Build a synthetic FE-size case (2000 candidates, 7 sensors, 25000 frequencies) in frequency "
        "chunks and time singles and all pairs in this process and on local Dask clusters.",
    )
    placeb.add_argument("--candidates", type=integer(2, 100000), default=2000)
    placeb.add_argument("--freqs", type=integer(2, 10**6), default=25000)
    placeb.add_argument("--workers", type=integer(1, 256), nargs="+", default=[1, 2])
    placeb.add_argument("--json", action="store_true")
    placeb.set_defaults(func=_cmd_bench_place)
    linkb = bench_sub.add_parser(
        "link",
        help="highest lossless streaming rate of the virtual board; USB budget at 100 kHz",
        description="Stream all channels from virtual boards at increasing rates through their ptys and count "
        "lost samples; print the real board's USB budget at 100 kHz (arithmetic).",
    )
    linkb.add_argument(
        "--rates",
        default="20000,50000,80000",
        help="sample rates in Hz, 5000 .. 80000 (the polled board), each 24 MHz / n",
    )
    linkb.add_argument("--seconds", type=number(0.1, 3600.0, "s"), default=10.0)
    linkb.add_argument("--json", action="store_true")
    linkb.set_defaults(func=_cmd_bench_link)

    plant = sub.add_parser(
        "plant", help="plant models: FRF export", description="Work with modal plant models (the simulator's UUT)."
    )
    plant_sub = plant.add_subparsers(dest="plant_command", metavar="ACTION", required=True)
    export = plant_sub.add_parser(
        "export",
        help="write secondary and primary FRFs as npz",
        description="Export the discrete-time secondary paths (every candidate to every sensor point, sensor volts "
        "per actuator volt, coupled actuator) and the primary path of a gear as an npz file, with the "
        "receptances of the structure without actuators at the candidates and each actuator's passive "
        "stiffness, so that avc place "
        "attenuation can judge every set on the structure with it mounted.",
    )
    export.add_argument("out", help="output .npz")
    export.add_argument(
        "--plant",
        default=None,
        help="model file, or housing-demo (default: the demonstration gearbox, housing and gear train)",
    )
    export.add_argument(
        "--fs", type=number(5000.0, 200000.0, "Hz"), default=20000.0, help="loop rate in Hz (default 20000)"
    )
    export.add_argument("--gear", type=integer(1, 10), default=3, help="gear of the primary path (default 3)")
    export.add_argument(
        "--bus-pipeline",
        action="store_true",
        help="the secondary path as a board with bus_pipeline = true sees it (two samples more loop latency)",
    )
    export.set_defaults(func=_cmd_plant_export)
    imp = plant_sub.add_parser(
        "import",
        help="a modal model from a universal file (nodes, modes), a modal table or state-space matrices",
        description="Build a modal-model JSON from a universal file (dataset 15 nodes, dataset 55 real normal "
        "modes with frequencies, modal masses and damping; written by ANSYS, Nastran or modal-test software), a "
        "plain modal table (CSV: freq_hz, damping, one column per point, mass-normalised shapes), or a state-space "
        "model's matrices A, B, C in Matrix Market files (displacement outputs; what ANSYS's SPMWRITE computes), "
        "at the points a points table names (CSV: name, kind, housing, and for a universal file node and "
        "direction, for a state-space model input and output: B's column and C's row). "
        "docs/TOOLS.md section 2 says how to produce each.",
    )
    imp.add_argument(
        "source", help="universal file (.uff, .unv), modal table (.csv), or a state-space model's A matrix (.mtx)"
    )
    imp.add_argument(
        "--points", required=True, help="points table CSV: name,kind,housing[,node,direction][,input,output][,x,y,z]"
    )
    imp.add_argument("--b", dest="input_matrix", help="with A.mtx: the input matrix B (Matrix Market, states x inputs)")
    imp.add_argument(
        "--c", dest="output_matrix", help="with A.mtx: the output matrix C (Matrix Market, displacements x states)"
    )
    imp.add_argument("--out", required=True, help="model JSON to write")
    imp.add_argument("--gears", help="model JSON whose gears (teeth, bearing loads) to take (default: housing-demo's)")
    imp.add_argument(
        "--damping",
        type=number(1e-5, 0.5),
        default=0.01,
        help="damping ratio for modes the file gives none (default 0.01)",
    )
    imp.add_argument(
        "--units",
        choices=("m-kg-s", "mm-t-s", "mm-kg-s"),
        default="m-kg-s",
        help="the source's unit system (shapes and coordinates); FE models are often mm-t-s (default m-kg-s)",
    )
    imp.add_argument("--name", help="model name (default: the file's stem)")
    imp.set_defaults(func=_cmd_plant_import)
    couple = plant_sub.add_parser(
        "couple",
        help="join substructures (housing, gear train, frame) into one modal model",
        description="Couple modal models at named points by springs and dampers (bearings, mounts) or rigid "
        "ties (locked flanges), and to the ground, as an assembly TOML describes (docs/TOOLS.md section 2); "
        "write the assembly's modes as one modal model that every tool takes as --plant.",
    )
    couple.add_argument("assembly", help="assembly TOML: [substructures] and [[connection]] tables")
    couple.add_argument("--out", required=True, help="model JSON to write")
    couple.set_defaults(func=_cmd_plant_couple)
    show = plant_sub.add_parser(
        "show",
        help="summary and plots of a plant's modes and FRFs",
        description="Print a plant model's modes, damping and points, and plot its mode "
        "table and the secondary paths of every candidate.",
    )
    show.add_argument(
        "--plant",
        default=None,
        help="model file, or housing-demo (default: the demonstration gearbox, housing and gear train)",
    )
    show.add_argument("--out", default="reports/plant", help="folder for the plots (default reports/plant)")
    show.set_defaults(func=_cmd_plant_show)

    place = sub.add_parser(
        "place",
        help="actuator placement: scores, pairs, attenuation, checks",
        description="Actuator placement from secondary-path FRFs (docs/TOOLS.md section 6).",
    )
    place_sub = place.add_subparsers(dest="place_command", metavar="ACTION", required=True)
    single = place_sub.add_parser(
        "single",
        help="modal and spatial scores of single candidates",
        description="Rank single candidates by modal score, then spatial score.",
    )
    _add_placement_options(single)
    single.add_argument("--plot", help="write the modal controllability colour map (PNG)")
    single.set_defaults(func=_cmd_place_single)
    pairs = place_sub.add_parser(
        "pairs",
        help="clutch x transverse pairs (or --size 3 sets)",
        description="Direct and cross modal and spatial scores of every pair with one "
        "candidate per housing half, and the study's decision.",
    )
    _add_placement_options(pairs)
    pairs.add_argument("--size", type=integer(2, 4), default=2, help="set size (2: the study's pairs; 3: triples)")
    pairs.add_argument("--workers", type=integer(0, 256), default=0, help="local Dask worker processes (default: none)")
    pairs.add_argument("--scheduler", help="address of a running Dask scheduler (a cluster)")
    pairs.set_defaults(func=_cmd_place_pairs)
    att = place_sub.add_parser(
        "attenuation",
        help="rank by the least-squares optimum reduction",
        description="Rank candidates and pairs by the reduction the least-squares optimum "
        "achieves at given tones, with the actuator voltage it needs, each set judged on the structure "
        "with it mounted (its actuators' passive stiffness changes the disturbance) when the export "
        "carries the mounting data; the report's first line says which disturbance it used.",
    )
    _add_placement_options(att)
    att.add_argument("--tones", required=True, help="comma-separated tone frequencies in Hz")
    att.add_argument("--recording", help="timeseries.npz of a run: the disturbance before control")
    att.add_argument(
        "--force", type=number(0.0, 1e5, "N"), default=3.0, help="mesh force in N for the file's primary path"
    )
    att.add_argument(
        "--amplitude-limit",
        type=number(0.001, 1000.0, "V"),
        default=60.0,
        help="drive amplitude available around V_DC in volts (default 60: 60 V DC, 150 V limit)",
    )
    att.set_defaults(func=_cmd_place_attenuation)
    check = place_sub.add_parser(
        "check",
        help="exact against identified FRFs: do the choices agree?",
        description="Identify every candidate's paths on simulated noise runs and compare "
        "the placement decisions with those from the exact FRFs.",
    )
    check.add_argument(
        "--plant",
        default=None,
        help="model file, or housing-demo (default: the demonstration gearbox, housing and gear train)",
    )
    check.add_argument(
        "--seconds", type=number(0.5, 3600.0, "s"), default=6.0, help="noise run per candidate (default 6 s)"
    )
    check.add_argument("--beta", type=number(0.01, 1.0), default=0.8)
    check.add_argument("--json", action="store_true")
    check.set_defaults(func=_cmd_place_check)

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

    from . import board_cli, design_cli

    board_cli.register(sub)
    design_cli.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    try:
        return _main(argv)
    except KeyboardInterrupt:  # also while the modules load, before a command runs
        print("avc: interrupted", file=sys.stderr)
        return 130


def _main(argv: Sequence[str] | None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from avc_sim.model import ModelError

    from .binding import ConfigError
    from .board_config import BoardConfigError
    from .inputs import InputError
    from .link import BoardError
    from .logs import LogFormatError
    from .native import NativeBuildError
    from .scenario import ScenarioError

    try:
        return int(args.func(args))
    except (
        ConfigError,
        NativeBuildError,
        ModelError,
        ScenarioError,
        BoardError,
        BoardConfigError,
        LogFormatError,
        InputError,
        ValueError,
        OSError,
    ) as exc:
        print(f"avc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("avc: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - the last line of defence: one line, not a traceback
        if os.environ.get("AVC_TRACEBACK"):
            raise
        print(
            f"avc: internal error: {type(exc).__name__}: {exc} (a defect of avc, not of your input: please report it; "
            "AVC_TRACEBACK=1 shows where)",
            file=sys.stderr,
        )
        return 3


if __name__ == "__main__":
    sys.exit(main())
