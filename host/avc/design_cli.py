"""`avc` subcommands of the design chain: design conditioning, frf, calibrate
(campaign, mfc, apply), model (measure, update), force-requirement."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np

from .cli_types import integer, number
from .native import constants


def _dump(data: Any) -> str:
    def default(o: Any) -> Any:
        if isinstance(o, np.ndarray):
            return o.tolist()
        if isinstance(o, (np.floating, np.integer)):
            return o.item()
        return str(o)

    return json.dumps(data, indent=2, default=default)


def _cmd_conditioning(args: argparse.Namespace) -> int:
    from .design import conditioning as cond

    values = {f.name: getattr(args, f.name) for f in fields(cond.ConditioningSpec) if getattr(args, f.name) is not None}
    result = cond.design(cond.ConditioningSpec(**values))
    # With --json (a script) nothing lands in the working folder unless asked for.
    plot = args.plot or (None if args.json else "conditioning.png")
    if plot:
        cond.plot(result, plot)
    print(_dump(result) if args.json else cond.format_report(result) + f"\nplot: {plot}")
    return 0


def _cmd_frf(args: argparse.Namespace) -> int:
    from .board_config import table_pipeline
    from .design import frf

    if args.stepped:
        est, fs, h = frf.from_stepped_sine(args.stepped)
        outputs = [f"sensor{s}" for s in range(est.h.shape[1])]
        path = frf.write_npz(
            args.out,
            est,
            fs,
            outputs,
            [f"actuator{a}" for a in range(h.shape[2])],
            h=h,
            coherence=np.full(h.shape, np.nan),
            bus_pipeline=table_pipeline(args.stepped),
        )
        title = f"stepped sine ({args.stepped})"
    else:
        if not args.recording or not (args.input or args.reference):
            raise ValueError("give a recording and --input CHANNEL (FRF) or --reference CHANNEL (transmissibility)")
        rec = frf.load_recording(args.recording)
        x_name = args.reference or args.input
        outputs = args.outputs.split(",") if args.outputs else [n for n in rec.sensors() if n != x_name]
        if not outputs:
            raise ValueError(f"no output channels; give --outputs from: {', '.join(rec.channels)}")
        ys = np.stack([rec.get(o) for o in outputs], axis=1)
        x = rec.get(x_name)
        if not np.any(x):
            raise ValueError(f"{args.recording}: channel {x_name} is zero throughout: no input to estimate from")
        est = frf.estimate(x, ys, rec.fs_hz, args.segments, args.estimator)
        extra = {"reference": args.reference, "transmissibility": est.h} if args.reference else {}
        path = frf.write_npz(
            args.out, est, rec.fs_hz, outputs, [x_name], housing=frf.model_housing(outputs + [x_name]), extra=extra,
            bus_pipeline=rec.bus_pipeline,
        )  # fmt: skip
        title = ("transmissibility to " if args.reference else "FRF from ") + x_name
    if Path(args.out).suffix.lower() in (".uff", ".unv"):
        # The universal file instead of the npz: the same FRFs (and coherence) as type 58.
        from .export import write_frf_uff

        with np.load(path) as z:
            h, coh, names_in = z["H"], z["coherence"], [str(n) for n in z["candidate_names"]]
        path.unlink()
        path = write_frf_uff(args.out, est.freqs_hz, h, outputs, names_in, unit="V/V", coherence=coh)
    plot = args.plot or str(Path(args.out).with_suffix(".png"))
    frf.plot(plot, est, outputs, title)
    good = est.coherence[np.isfinite(est.coherence)]
    summary = {
        "out": str(path),
        "plot": plot,
        "frequencies": int(est.freqs_hz.size),
        "outputs": outputs,
        "estimator": est.estimator,
        "segments": est.segments,
        "median_coherence": float(np.median(good)) if good.size else None,
    }
    print(
        _dump(summary)
        if args.json
        else f"wrote {path} ({len(outputs)} outputs, {est.freqs_hz.size} frequencies, "
        f"{est.estimator}, {est.segments} segments) and {plot}"
    )
    return 0


def _cmd_campaign(args: argparse.Namespace) -> int:
    from avc_sim.calibration import write_campaign
    from avc_sim.model import load_model

    from .inputs import csv_list, gear_of, points_of

    model = load_model(args.plant)
    points = points_of(model, csv_list(args.points, "--points"), "--points", ("sensor", "reference"))
    gears = [gear_of(model, g, "--gears") for g in csv_list(args.gears, "--gears", int, 1, 10)]
    torques = csv_list(args.torques, "--torques", float, 1.0, 5000.0)
    files = write_campaign(
        Path(args.out), args.plant, tuple(points), tuple(gears), tuple(torques), args.seconds,
        progress=not args.json, separate_fs_hz=args.separate,
    )  # fmt: skip
    print(_dump([str(f) for f in files]) if args.json else f"wrote {len(files)} runs to {args.out}")
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    from .design import calibration as cal_mod

    points = args.points.split(",")
    plot = args.plot or str(Path(args.out).with_suffix(".png"))
    if args.accel_runs:
        from avc_sim.model import load_model

        from .design import calibration_separate

        cal = calibration_separate.calibrate_separate(
            args.runs, args.accel_runs, points, load_model(args.plant), tuple(args.band),
            sensitivity_v_per_ms2=args.accel_sensitivity,
        )  # fmt: skip
        cal.save(args.out)
        calibration_separate.plot(cal, plot)
    else:
        cal = cal_mod.calibrate(
            args.runs, points, tuple(args.band), args.segments, sensitivity_v_per_ms2=args.accel_sensitivity
        )
        cal.save(args.out)
        cal_mod.plot(cal, args.runs, points, plot, args.segments)
    for warning in cal.warnings:
        print(f"avc: warning: {warning}", file=sys.stderr)
    if args.json:
        print(
            _dump(
                {
                    "params": cal.params,
                    "si_params": cal.si_params(),
                    "band_hz": cal.band_hz,
                    "requested_band_hz": cal.requested_band_hz,
                    "warnings": cal.warnings,
                    "phase": cal.phase,
                    "fit_error": cal.fit_error,
                    "plot": plot,
                }
            )
        )
    else:
        p = cal.params
        print("Vacc = Gs (s^3 + Lm s^2 + Mm s + Nm) / (s^2 + Pa s + Qa) Vmfc, s = j w / (2 pi 1 kHz):")
        print("  " + "  ".join(f"{k} {v:.5g}" for k, v in p.items()))
        basis = "the mesh orders clear in both runs" if args.accel_runs else "the frequencies coherent enough"
        print(f"fitted band {cal.band_hz[0]:.1f}-{cal.band_hz[1]:.1f} Hz ({basis})")
        worst = max(cal.fit_error, key=lambda e: e["rms_db"])
        print(
            f"fit error per run: {min(e['rms_db'] for e in cal.fit_error):.2f}-{worst['rms_db']:.2f} dB rms "
            f"(worst {worst['run']} {worst['point']}); wrote {args.out} and {plot}"
        )
    return 0


def _cmd_apply(args: argparse.Namespace) -> int:
    from .design import calibration as cal_mod
    from .design.frf import load_recording
    from .inputs import InputError

    cal = cal_mod.Calibration.load(args.calibration)
    band = tuple(args.band) if args.band else cal.band_hz
    if not band[0] < band[1]:
        raise InputError(f"--band {band[0]:g} {band[1]:g}: the lower edge must be below the upper one")
    slack = 1e-6 * cal.band_hz[1]  # the edges as printed to 0.1 Hz and typed back count as inside
    outside = band[0] < cal.band_hz[0] - max(slack, 0.05) or band[1] > cal.band_hz[1] + max(slack, 0.05)
    if outside and not args.extrapolate:
        raise InputError(
            f"--band {band[0]:g} {band[1]:g}: {args.calibration} was fitted in {cal.band_hz[0]:.1f}-"
            f"{cal.band_hz[1]:.1f} Hz only; give --extrapolate to apply its model outside that band anyway"
        )
    rec = load_recording(args.recording)
    names = args.channels.split(",") if args.channels else rec.sensors()
    volts = np.stack([rec.get(n) for n in names], axis=1)
    acc = cal_mod.apply(cal, volts, rec.fs_hz, band)
    from .inputs import npz_path

    out = str(npz_path(args.out or Path(args.recording).with_suffix(".accel.npz")))
    rms = np.sqrt(np.mean(acc**2, axis=0))
    np.savez_compressed(
        out,
        fs_hz=rec.fs_hz,
        channel_names=np.array(names),
        acceleration_m_s2=acc.astype(np.float32),
        units="m/s^2",
        band_hz=np.array(band),
        calibration=Path(args.calibration).read_text(),
    )
    levels = {n: float(20 * np.log10(r / 1e-6)) for n, r in zip(names, rms, strict=True)}
    print(
        _dump({"out": out, "band_hz": band, "rms_db_re_1um_s2": levels})
        if args.json
        else f"wrote {out} ({band[0]:.0f}-{band[1]:.0f} Hz, nothing outside): "
        + ", ".join(f"{n} {v:.1f} dB re 1 um/s^2" for n, v in levels.items())
    )
    return 0


def _cmd_model_measure(args: argparse.Namespace) -> int:
    from avc_sim.model import load_model

    from .design.model_update import measure, save_measurement
    from .inputs import InputError, csv_list, points_of

    model = load_model(args.plant)
    if not args.band[0] < args.band[1]:
        raise InputError(f"--band {args.band[0]:g} {args.band[1]:g}: the lower edge must be below the upper one")
    freqs = np.arange(args.band[0], args.band[1], args.resolution)
    if freqs.size < 2:
        raise InputError(f"--band with --resolution {args.resolution:g} Hz holds fewer than two frequencies")
    if freqs.size > 2_000_000:
        raise InputError(f"--band with --resolution {args.resolution:g} Hz is {freqs.size} frequencies: too many")
    outputs = (
        points_of(model, csv_list(args.outputs, "--outputs"), "--outputs")
        if args.outputs
        else [p for p in model.need("sensor", "a simulated test") if p != "EOL"]
    )
    points_of(model, csv_list(args.inputs, "--inputs"), "--inputs")
    meas = measure(model, freqs, outputs, args.inputs.split(","), args.reference, args.noise, args.seed)
    save_measurement(args.out, meas)
    from .inputs import npz_path

    print(
        f"wrote {npz_path(args.out)}: {meas.kind}, {len(outputs)} outputs x {len(meas.inputs)} inputs, "
        f"{freqs.size} frequencies"
    )
    return 0


def _cmd_model_correlate(args: argparse.Namespace) -> int:
    from avc_sim.model import load_model

    from .design import correlate
    from .design.model_update import load_measurement
    from .inputs import InputError

    model = load_model(args.plant)
    meas = load_measurement(args.measurement)
    if meas.kind != "receptance":
        raise InputError(f"{args.measurement}: a transmissibility; correlation needs receptances (force inputs)")
    missing = [p for p in meas.outputs if p not in model.point_names]
    if missing:
        raise InputError(f"{args.measurement}: points {', '.join(missing)} are not in the model {model.name!r}")
    result = correlate.correlate(model, meas, args.prominence, args.min_mac)
    correlate.plot_mac(result, args.plot)
    if args.json:
        print(_dump({k: v for k, v in result.items() if k != "mac"} | {"plot": args.plot}))
    else:
        print(correlate.format_report(result) + f"\nplot: {args.plot}")
    return 0


def _joint_update(args: argparse.Namespace, model: Any) -> int:
    from .design.joint_fit import fit_joint
    from .inputs import InputError, csv_list, open_npz
    from .placement.frfset import FrfSet

    frf = FrfSet.load(args.measurement)
    fs = args.fs
    if fs is None and Path(args.measurement).suffix.lower() == ".npz":
        with open_npz(args.measurement, "a secondary path (avc frf, avc plant export)") as z:
            fs = z.scalar("fs_hz", 1000.0, 1e6, "Hz") if "fs_hz" in z else None
    if fs is None:
        raise InputError(f"{args.measurement}: no fs_hz: give the loop rate the path was measured at with --fs")
    points = [p for p in frf.point_names if p in model.point_names]
    unknown = [p for p in frf.point_names if p not in model.point_names]
    if unknown:
        raise InputError(f"{args.measurement}: points {', '.join(unknown)} are not in the model {model.name!r}")
    candidates = csv_list(args.candidates, "--candidates") if args.candidates else list(frf.candidate_names)
    for c in candidates:
        if c not in frf.candidate_names or c not in model.candidates:
            raise InputError(f"--candidates: {c} is not both a candidate of the model and measured in the file")
    lo, hi = args.band or (300.0, 6000.0)
    band = (frf.freqs_hz >= lo) & (frf.freqs_hz <= hi) & (frf.freqs_hz < 0.45 * fs)
    if band.sum() < 4:
        raise InputError(f"--band {lo:g} {hi:g}: fewer than 4 measured frequencies inside (below 0.45 fs)")
    fits = []
    for c in candidates:
        measured = frf.secondary[np.ix_(band, list(range(len(points))), [frf.candidate_names.index(c)])][:, :, 0]
        fits.append(fit_joint(model, frf.freqs_hz[band], measured, points, c, fs, progress=True))
    out = args.out or "joints.json"
    Path(out).write_text(json.dumps({"joints": fits}, indent=2))
    if args.json:
        print(_dump({"joints": fits, "out": out}))
    else:
        for r in fits:
            i, f = r["initial"], r["fitted"]
            print(
                f"{r['candidate']} ({r['housing']}): "
                f"kj {i['stiffness_n_per_m']:.3g} -> {f['stiffness_n_per_m']:.3g} N/m, "
                f"cj {i['damping_ns_per_m']:.3g} -> {f['damping_ns_per_m']:.3g} N s/m; path error "
                f"{r['rms_db']['before']:.2f} -> {r['rms_db']['after']:.2f} dB, "
                f"{r['rms_deg']['before']:.1f} -> {r['rms_deg']['after']:.1f} deg rms"
            )
            for note in r["notes"]:
                print(f"  {note}")
        print(f"wrote {out}")
    return 0


def _cmd_model_update(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from avc_sim.model import load_model

    from .design.model_update import load_measurement, update_damping

    model = load_model(args.plant)
    if args.joints:
        return _joint_update(args, model)
    from .inputs import InputError

    for option, value in (("--band", args.band), ("--candidates", args.candidates), ("--fs", args.fs)):
        if value is not None:
            raise InputError(f"{option} is a --joints setting; the damping update does not take it")
    excitation = args.excitation.split(",") if args.excitation else model.excitation_points
    meas = load_measurement(args.measurement, excitation)
    result = update_damping(model, meas, args.min_sensitivity, progress=True)
    updated = replace(model, damping=result["damping"])
    out = args.out or "updated_plant.json"
    Path(out).write_text(json.dumps(updated.to_json(), indent=1))
    if args.plot:
        _plot_damping(result, args.plot)
    if args.json:
        print(_dump({k: v for k, v in result.items() if k != "damping"}))
    else:
        print(
            f"{len(result['identified'])} identifiable modes in {result['groups']} groups; "
            f"cost {result['cost_before']:.4g} -> {result['cost_after']:.4g}; wrote {out}"
        )
        for r in result["identified"][:12]:
            print(f"  mode {r['mode']:>3} {r['freq_hz']:8.1f} Hz: zeta {r['initial']:.5f} -> {r['updated']:.5f}")
        if len(result["identified"]) > 12:
            print(f"  ... {len(result['identified']) - 12} more (--json lists all)")
    return 0


def _plot_damping(result: dict[str, Any], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4))
    ident = result["identified"]
    ax.semilogy([r["freq_hz"] for r in ident], [r["initial"] for r in ident], "x", label="initial")
    ax.semilogy([r["freq_hz"] for r in ident], [r["updated"] for r in ident], "o", mfc="none", label="updated")
    ax.set_xlabel("mode frequency (Hz)")
    ax.set_ylabel("damping ratio")
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _cmd_force(args: argparse.Namespace) -> int:
    from avc_sim.model import load_model

    from .design import force
    from .inputs import InputError, csv_list, gear_of, points_of

    model = load_model(args.plant)
    gear_of(model, args.gear)
    if not args.rpm[0] < args.rpm[1]:
        raise InputError(f"--rpm {args.rpm[0]:g} {args.rpm[1]:g}: the lower speed must be below the upper one")
    if not args.band[0] < args.band[1]:
        raise InputError(f"--band {args.band[0]:g} {args.band[1]:g}: the lower edge must be below the upper one")
    points = (
        points_of(model, csv_list(args.points, "--points"), "--points", ("sensor", "reference"))
        if args.points
        else [p for p in model.sensors if p != "EOL"]
    )
    cands = (
        points_of(model, csv_list(args.candidates, "--candidates"), "--candidates", ("candidate",))
        if args.candidates
        else model.candidates
    )
    op = force.OperatingRange(args.gear, args.torque, args.rpm[0], args.rpm[1], args.rpm_step)
    result = force.requirement(model, op, points, cands, args.amplitude, tuple(args.band))
    force.plot(result, args.plot)
    if args.json:
        arrays = ("required_n", "required_active_n", "available_n", "freqs_hz")
        print(_dump({k: v for k, v in result.items() if k not in arrays}))
    else:
        print(force.format_report(result) + f"\nplot: {args.plot}")
    return 0


def register(sub: Any) -> None:
    from .design.conditioning import ConditioningSpec

    design = sub.add_parser("design", help="design tools: sensor conditioning")
    dsub = design.add_subparsers(dest="design_command", metavar="TOOL", required=True)
    cond = dsub.add_parser(
        "conditioning",
        help="MFC charge amplifier, gain and anti-alias parts (E-series)",
        description="Compute q, Vsens, Rp, Cf, Rf, gain resistors and the anti-alias R-C from the "
        "formulas, round to E-series parts and report the resulting corners and swing; says where "
        "the study's table disagrees with its formulas. Defaults: the study's MFC and ADC.",
    )
    for f in fields(ConditioningSpec):
        flag = "--" + f.name.replace("_", "-")
        cond.add_argument(
            flag, dest=f.name, type=str if f.name == "series" else float, default=None, help=f"default {f.default}"
        )
    cond.add_argument("--plot", help="plot file (default conditioning.png; none with --json unless given)")
    cond.add_argument("--json", action="store_true")
    cond.set_defaults(func=_cmd_conditioning)

    frf = sub.add_parser(
        "frf",
        help="H1/H2 FRF with coherence, or transmissibility, from a recording",
        description="Welch-averaged FRF from an input channel to output channels of a simulator run, "
        "a converted board log or an `avc record` file; --reference gives transmissibilities "
        "T = G_pi / G_pp; --stepped converts an `avc identify` table. The npz has the simulator "
        "export's layout.",
    )
    frf.add_argument("recording", nargs="?")
    frf.add_argument("--input", help="input channel (an actuator command or a reference sensor)")
    frf.add_argument("--reference", help="reference channel: transmissibilities instead of FRFs")
    frf.add_argument("--outputs", help="comma-separated output channels (default: every sensor)")
    frf.add_argument("--segments", type=integer(2, 4096), default=16, help="Welch segments, 50 % overlap (default 16)")
    frf.add_argument("--estimator", choices=["h1", "h2"], default="h1")
    frf.add_argument("--stepped", help="an `avc identify` npz to convert")
    frf.add_argument("--out", default="frf.npz")
    frf.add_argument("--plot", help="plot file (default: next to --out)")
    frf.add_argument("--json", action="store_true")
    frf.set_defaults(func=_cmd_frf)

    cal = sub.add_parser("calibrate", help="MFC calibration against an accelerometer")
    csub = cal.add_subparsers(dest="calibrate_command", metavar="STEP", required=True)
    camp = csub.add_parser("campaign", help="simulate a calibration campaign (run-ups with MFC and accelerometer)")
    camp.add_argument("--out", default="campaign")
    camp.add_argument(
        "--plant", help="modal model JSON, or housing-demo (default: the demonstration gearbox, housing and gear train)"
    )
    camp.add_argument("--points", default="MPB1,MPF2")
    camp.add_argument("--gears", default="1,2,3")
    camp.add_argument("--torques", default="50,100,150,200")
    camp.add_argument("--seconds", type=number(0.5, 3600.0, "s"), default=20.0, help="per run-up, 1000 to 5000 rpm")
    camp.add_argument(
        "--separate",
        type=number(1000.0, 1e6, "Hz"),
        metavar="ACC_FS",
        help="record the accelerometer apart at this rate (e.g. 25600): mfc_* and acc_* runs, each with its rpm",
    )
    camp.add_argument("--json", action="store_true")
    camp.set_defaults(func=_cmd_campaign)
    mfc = csub.add_parser(
        "mfc",
        help="fit the calibration model to paired runs",
        description="Linear least squares, Sanathanan-Koerner iterations and Levenberg-Marquardt "
        "refinement of Vacc = Gs (s^3 + Lm s^2 + Mm s + Nm) / (s^2 + Pa s + Qa) Vmfc.",
    )
    mfc.add_argument(
        "runs", nargs="+", help="recordings with MFC channels and acc:POINT accelerometer channels (or MFC only)"
    )
    mfc.add_argument(
        "--accel-runs",
        nargs="+",
        help="the accelerometer recorded apart (own files, own rate): matched to the MFC runs by gear and "
        "torque_nm, compared on the mesh orders along each file's rpm; magnitude only",
    )
    mfc.add_argument("--plant", help="--accel-runs: the model whose tooth counts give the orders (default: demo)")
    mfc.add_argument("--points", default="MPB1,MPF2")
    mfc.add_argument("--band", type=number(0.0, 1e6, "Hz"), nargs=2, default=(300.0, 5000.0), metavar=("LO", "HI"))
    mfc.add_argument("--segments", type=integer(2, 4096), default=32)
    mfc.add_argument(
        "--accel-sensitivity",
        type=number(1e-9, 1e6, "V/(m/s^2)"),
        help="the reference accelerometer's sensitivity, V per m/s^2 (default: from the runs)",
    )
    mfc.add_argument("--out", default="calibration.json")
    mfc.add_argument("--plot", help="plot file (default: next to --out)")
    mfc.add_argument("--json", action="store_true")
    mfc.set_defaults(func=_cmd_calibrate)
    app = csub.add_parser("apply", help="MFC volts to acceleration with a calibration")
    app.add_argument("calibration")
    app.add_argument("recording")
    app.add_argument("--channels", help="MFC channels (default: every sensor)")
    app.add_argument(
        "--band",
        type=number(0.0, 1e6, "Hz"),
        nargs=2,
        metavar=("LO", "HI"),
        help="band to convert in Hz (default: the calibration's fitted band; content outside is removed)",
    )
    app.add_argument(
        "--extrapolate", action="store_true", help="allow a --band beyond the fitted one (the model is unchecked there)"
    )
    app.add_argument("--out", help="npz of accelerations (default: RECORDING.accel.npz)")
    app.add_argument("--json", action="store_true")
    app.set_defaults(func=_cmd_apply)

    model = sub.add_parser("model", help="modal model: simulated tests and damping update")
    msub = model.add_subparsers(dest="model_command", metavar="STEP", required=True)
    meas = msub.add_parser("measure", help="simulate an impact test (receptance) or an operating test (--reference)")
    meas.add_argument(
        "--plant", help="modal model JSON, or housing-demo (default: the demonstration gearbox, housing and gear train)"
    )
    meas.add_argument("--inputs", default="P1,P9,P10", help="force points (or excitation points with --reference)")
    meas.add_argument("--outputs", help="response points (default: every sensor point but EOL)")
    meas.add_argument("--reference", help="reference point: transmissibilities")
    meas.add_argument("--band", type=number(0.0, 1e6, "Hz"), nargs=2, default=(300.0, 8000.0), metavar=("LO", "HI"))
    meas.add_argument("--resolution", type=number(0.001, 1000.0, "Hz"), default=0.25, help="Hz")
    meas.add_argument("--noise", type=number(0.0, 10.0), default=0.01, help="relative complex noise")
    meas.add_argument("--seed", type=integer(0, 2**31 - 1), default=1)
    meas.add_argument("--out", default="measurement.npz")
    meas.set_defaults(func=_cmd_model_measure)
    corr = msub.add_parser(
        "correlate",
        help="a model's modes against a test's: peak picking, MAC pairing, deviations",
        description="Pick the test's modes from its receptances (peaks of the summed power, half-power "
        "damping, quadrature shapes), pair them with the model's modes in the measured band by the modal "
        "assurance criterion, and report each pair's frequency and damping deviation and MAC, with a MAC "
        "matrix plot.",
    )
    corr.add_argument("measurement", help="receptances: `avc model measure` npz or a hammer test's UFF 58 file")
    corr.add_argument(
        "--plant", help="the model, or housing-demo (default: the demonstration gearbox, housing and gear train)"
    )
    corr.add_argument(
        "--prominence", type=number(0.1, 100.0, "dB"), default=6.0, help="peak prominence in dB (default 6)"
    )
    corr.add_argument("--min-mac", type=number(0.0, 1.0), default=0.6, help="MAC from which a pair counts (0.6)")
    corr.add_argument("--plot", default="mac.png", help="MAC matrix plot (default mac.png)")
    corr.add_argument("--json", action="store_true")
    corr.set_defaults(func=_cmd_model_correlate)
    upd = msub.add_parser(
        "update",
        help="identify modal damping by Levenberg-Marquardt and write an updated plant",
        description="Fit zeta = exp(theta) of the modes the data can see to measured receptances "
        "or transmissibilities (output only); write the plant with the new damping.",
    )
    upd.add_argument("measurement", help="`avc model measure` npz, or an `avc frf --reference` npz")
    upd.add_argument(
        "--plant",
        help="the model to update, or housing-demo (default: the demonstration gearbox, housing and gear train)",
    )
    upd.add_argument(
        "--excitation",
        help="transmissibility: uncorrelated force points (default: the model's excitation points: "
        "its bearings, or its mesh points)",
    )
    upd.add_argument("--min-sensitivity", type=number(0.0, 1e6), default=0.5)
    upd.add_argument(
        "--joints",
        action="store_true",
        help="fit the actuator joints' stiffness and damping to a measured secondary path instead (the "
        "measurement: avc frf or avc plant export npz, or UFF 58 of sensor volts per actuator volt)",
    )
    upd.add_argument("--candidates", help="--joints: the actuators to fit (default: every one in the file)")
    upd.add_argument(
        "--band",
        type=number(0.0, 1e6, "Hz"),
        nargs=2,
        metavar=("LO", "HI"),
        help="--joints: frequencies fitted in Hz (default 300 6000)",
    )
    upd.add_argument(
        "--fs", type=number(1000.0, 1e6, "Hz"), help="--joints: loop rate of the path (default: the file's fs_hz)"
    )
    upd.add_argument("--out", help="output (default updated_plant.json; with --joints joints.json)")
    upd.add_argument("--plot", help="plot of the damping before and after (default: none)")
    upd.add_argument("--json", action="store_true")
    upd.set_defaults(func=_cmd_model_update)

    fr = sub.add_parser(
        "force-requirement",
        help="actuator force needed to cancel the mesh vibration",
        description="Force spectrum to cancel the gear-mesh acceleration at each mounting point "
        "(required acceleration / transfer accelerance) over a speed range, worst case over points "
        "and candidates, against the coupled actuator's force at its voltage limit.",
    )
    fr.add_argument(
        "--plant", help="modal model JSON, or housing-demo (default: the demonstration gearbox, housing and gear train)"
    )
    fr.add_argument("--gear", type=integer(1, 10), default=3)
    fr.add_argument("--torque", type=number(1.0, 5000.0, "N m"), default=100.0)
    fr.add_argument(
        "--rpm",
        type=number(0.0, constants()["AVC_MAX_RPM"], "1/min"),
        nargs=2,
        default=(1000.0, 5000.0),
        metavar=("LO", "HI"),
    )
    fr.add_argument("--rpm-step", type=number(0.01, 10000.0, "1/min"), default=25.0)
    fr.add_argument("--points", help="points to cancel at (default: every sensor point but EOL)")
    fr.add_argument("--candidates", help="actuator positions (default: every candidate)")
    fr.add_argument(
        "--amplitude", type=number(0.001, 1000.0, "V"), default=60.0, help="actuator voltage amplitude (V_DC 60 V)"
    )
    fr.add_argument("--band", type=number(0.0, 1e6, "Hz"), nargs=2, default=(500.0, 5000.0), metavar=("LO", "HI"))
    fr.add_argument("--plot", default="force_requirement.png")
    fr.add_argument("--json", action="store_true")
    fr.set_defaults(func=_cmd_force)
