"""Time series and FRFs to the files NVH tools read, each through the library the field
uses: ASAM MDF4 (asammdf), universal file type 58 (pyuff), WAV (soundfile), MATLAB .mat
(scipy.io), npz and CSV. Channels carry their names and units; the speed is a channel
of its own. The format follows the file's extension.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .inputs import InputError

TIME_FORMATS = ("mf4", "uff", "wav", "mat", "npz", "csv")


class ExportError(InputError):
    """A file that cannot be written as asked (the message names the file)."""


@dataclass
class Channel:
    name: str
    unit: str
    values: np.ndarray  # one value per sample


@dataclass
class TimeSeries:
    fs_hz: float
    channels: list[Channel]
    start_s: float = 0.0
    comment: str = ""
    # Each sample's time when samples are missing (a gap is never interpolated: MDF4,
    # .mat, npz and CSV keep these times; UFF and WAV, evenly spaced, say so in the comment).
    times_s: np.ndarray | None = None

    @property
    def n_samples(self) -> int:
        return int(self.channels[0].values.size) if self.channels else 0

    def time_s(self) -> np.ndarray:
        if self.times_s is not None:
            return np.asarray(self.times_s, dtype=np.float64)
        return self.start_s + np.arange(self.n_samples) / self.fs_hz

    def even_time_s(self) -> np.ndarray:
        return self.start_s + np.arange(self.n_samples) / self.fs_hz


def format_of(path: str | Path, allowed: Sequence[str] = TIME_FORMATS) -> str:
    suffix = Path(path).suffix.lower().lstrip(".")
    kind = {"unv": "uff", "mdf": "mf4"}.get(suffix, suffix)
    if kind not in allowed:
        raise ExportError(f"{path}: unknown format .{suffix}; use one of {', '.join('.' + a for a in allowed)}")
    return kind


def check_target(path: str | Path) -> str:
    """The format of an output path, refused (one line) when the format is unknown or the
    folder it goes into does not exist; checked before any recording starts."""
    kind = format_of(path)
    folder = Path(path).parent
    if not folder.is_dir():
        raise ExportError(f"{path}: the folder {folder} does not exist")
    if Path(path).is_dir():
        raise ExportError(f"{path}: is a folder; give a file name ending in .{kind}")
    return kind


def write(series: TimeSeries, path: str | Path) -> Path:
    """Write by extension; returns the path written."""
    path = Path(path)
    kind = check_target(path)
    if not series.channels or series.n_samples == 0:
        raise ExportError(f"{path}: nothing to write (no samples)")
    writer = {"mf4": _mf4, "uff": _uff, "wav": _wav, "mat": _mat, "npz": _npz, "csv": _csv}[kind]
    writer(series, path)
    return path


def _mf4(series: TimeSeries, path: Path) -> None:
    from asammdf import MDF, Signal

    t = series.time_s()
    mdf = MDF(version="4.10")
    signals = [
        Signal(samples=np.asarray(c.values), timestamps=t, name=c.name, unit=c.unit, comment=f"{c.name} in {c.unit}")
        for c in series.channels
    ]
    mdf.append(signals, comment=series.comment or "avc recording")
    saved = Path(mdf.save(path, overwrite=True))
    mdf.close()
    if saved.resolve() != path.resolve():  # asammdf writes .MF4 and .mdf as .mf4: keep the name asked for
        saved.replace(path)


# Universal file "specific data type" codes (dataset 58, record 8) by unit; 0 (unknown)
# for the rest, whose unit label says what they are.
UFF_DATA_TYPES = {"m/s^2": 12, "g": 12, "m/s": 11, "m": 8, "N": 13, "1/min": 19, "rpm": 19}


def uff_data_type(unit: str) -> int:
    return UFF_DATA_TYPES.get(unit, 0)


def _uff(series: TimeSeries, path: Path) -> None:
    """One type-58 record per channel: time response, evenly spaced in seconds."""
    import pyuff

    if path.exists():
        path.unlink()  # pyuff appends to an existing file
    sets = []
    for node, c in enumerate(series.channels, start=1):
        sets.append(
            pyuff.prepare_58(
                func_type=1,  # time response
                id1=c.name,
                id2=series.comment[:80] or "avc recording",
                rsp_ent_name=c.name[:10],
                rsp_node=node,
                rsp_dir=0,
                ref_ent_name="NONE",
                ref_node=0,
                ref_dir=0,
                abscissa_spacing=1,
                abscissa_spec_data_type=17,  # time
                abscissa_axis_units_lab="s",
                ordinate_spec_data_type=uff_data_type(c.unit),
                ordinate_axis_units_lab=c.unit,
                orddenom_spec_data_type=0,
                orddenom_axis_units_lab="",
                z_axis_spec_data_type=0,
                data=np.asarray(c.values, dtype=float),
                x=series.even_time_s(),
            )
        )
    pyuff.UFF(str(path)).write_sets(sets, mode="add")


def wav_scale(series: TimeSeries) -> float:
    """Units per full scale of the WAV: one factor for every channel, so levels compare."""
    peak = max(float(np.max(np.abs(c.values))) for c in series.channels)
    return peak if peak > 0 else 1.0


def _wav(series: TimeSeries, path: Path) -> None:
    import soundfile

    if series.fs_hz != int(series.fs_hz):
        raise ExportError(f"{path}: WAV needs a whole-number sample rate, not {series.fs_hz:g} Hz")
    scale = wav_scale(series)
    data = np.stack([np.asarray(c.values, dtype=np.float64) / scale for c in series.channels], axis=1)
    soundfile.write(str(path), data.astype(np.float32), int(series.fs_hz), subtype="FLOAT")


def _mat(series: TimeSeries, path: Path) -> None:
    from scipy.io import savemat

    savemat(
        str(path),
        {
            "fs_hz": series.fs_hz,
            "time_s": series.time_s(),
            "data": np.stack([np.asarray(c.values, dtype=float) for c in series.channels], axis=1),
            "channel_names": np.array([c.name for c in series.channels], dtype=object),
            "units": np.array([c.unit for c in series.channels], dtype=object),
            "comment": series.comment,
        },
        do_compression=True,
    )


def _npz(series: TimeSeries, path: Path) -> None:
    np.savez_compressed(
        path,
        fs_hz=series.fs_hz,
        time_s=series.time_s(),
        data=np.stack([np.asarray(c.values) for c in series.channels], axis=1),
        channel_names=np.array([c.name for c in series.channels]),
        units=np.array([c.unit for c in series.channels]),
        comment=series.comment,
    )


def _csv(series: TimeSeries, path: Path) -> None:
    t = series.time_s()
    with open(path, "w", newline="") as f:
        f.write(f"# {series.comment or 'avc recording'}; fs_hz {series.fs_hz:g}\n")
        w = csv.writer(f)
        w.writerow(["time_s"] + [f"{c.name}_{c.unit}" for c in series.channels])
        data = np.stack([np.asarray(c.values, dtype=float) for c in series.channels], axis=1)
        for i in range(t.size):
            w.writerow([f"{t[i]:.7f}", *(f"{v:.7g}" for v in data[i])])


# UFF 58 ordinate data types (response over reference) and the units they stand for.
UFF_TYPES = {8: "m", 11: "m/s", 12: "m/s^2", 13: "N", 0: ""}


def write_frf_uff(
    path: str | Path,
    freqs_hz: np.ndarray,
    frf: np.ndarray,
    response_names: Sequence[str],
    reference_names: Sequence[str],
    unit: str = "V/V",
    coherence: np.ndarray | None = None,
    response_type: int = 0,
    reference_type: int = 0,
) -> Path:
    """FRFs (F, responses, references) as type-58 records (func_type 4), coherence as
    func_type 6 records; nodes numbered by name order, names in the entity fields."""
    import pyuff

    path = Path(path)
    if path.exists():
        path.unlink()
    sets = []
    x = np.asarray(freqs_hz, dtype=float)
    # Even spacing keeps only the start and the step (in five digits); a log-spaced or
    # otherwise uneven axis is written point by point.
    even = x.size > 1 and bool(np.allclose(np.diff(x), x[1] - x[0], rtol=1e-9, atol=0.0))
    for r, rname in enumerate(response_names):
        for q, qname in enumerate(reference_names):
            common = dict(
                rsp_ent_name=rname[:10], rsp_node=r + 1, rsp_dir=0, ref_ent_name=qname[:10],
                ref_node=len(response_names) + q + 1, ref_dir=0, abscissa_spacing=1 if even else 0,
                abscissa_spec_data_type=18,
                abscissa_axis_units_lab="Hz", x=x, z_axis_spec_data_type=0,
            )  # fmt: skip
            sets.append(
                pyuff.prepare_58(
                    func_type=4,
                    id1=f"{rname}/{qname}",
                    id2="avc frf",
                    ordinate_spec_data_type=response_type,
                    ordinate_axis_units_lab=unit,
                    orddenom_spec_data_type=reference_type,
                    orddenom_axis_units_lab="",
                    data=np.asarray(frf[:, r, q], dtype=complex),
                    **common,
                )  # fmt: skip
            )
            if coherence is not None:
                sets.append(
                    pyuff.prepare_58(
                        func_type=6,
                        id1=f"{rname}/{qname} coherence",
                        id2="avc frf",
                        ordinate_spec_data_type=0,
                        ordinate_axis_units_lab="",
                        orddenom_spec_data_type=0,
                        orddenom_axis_units_lab="",
                        data=np.asarray(coherence[:, r, q], dtype=float),
                        **common,
                    )  # fmt: skip
                )
    pyuff.UFF(str(path)).write_sets(sets, mode="add")
    return path


@dataclass
class UffFrfs:
    freqs_hz: np.ndarray
    frf: np.ndarray  # (F, responses, references) complex
    responses: list[str]
    references: list[str]
    response_type: int  # UFF ordinate data type: 8 displacement, 11 velocity, 12 acceleration, 0 unknown
    reference_type: int  # 13 force, 0 unknown
    unit: str
    coherence: np.ndarray | None


def _name(entity: Any, node: Any, direction: Any) -> str:
    text = str(entity or "").strip()
    if text and text.upper() != "NONE":
        return text
    sign = {1: "+X", 2: "+Y", 3: "+Z", -1: "-X", -2: "-Y", -3: "-Z"}.get(int(direction or 0), "")
    return f"{int(node or 0)}{sign}"


def read_frf_uff(path: str | Path) -> UffFrfs:
    """The FRFs (type 58, function 4) of a universal file, on one frequency axis, named
    by their entity names (or node and direction), with coherence (function 6) if given."""
    import pyuff

    path = Path(path)
    try:
        sets = pyuff.UFF(str(path)).read_sets()
    except Exception as exc:  # noqa: BLE001 - pyuff raises bare Exceptions for damaged files
        raise ExportError(f"{path}: not a readable universal file ({exc})") from None
    sets = [sets] if isinstance(sets, dict) else list(sets)
    frfs = [d for d in sets if d.get("type") == 58 and int(d.get("func_type", -1)) == 4]
    if not frfs:
        kinds = sorted({f"{d.get('type')}/{d.get('func_type', '-')}" for d in sets})
        raise ExportError(f"{path}: no FRF records (type 58, function 4); it holds {', '.join(kinds) or 'nothing'}")
    freqs = np.asarray(frfs[0]["x"], dtype=float)
    responses: list[str] = []
    references: list[str] = []
    cells: dict[tuple[str, str], np.ndarray] = {}
    for i, d in enumerate(frfs):
        x = np.asarray(d["x"], dtype=float)
        if x.shape != freqs.shape or not np.allclose(x, freqs, rtol=1e-9, atol=1e-9):
            raise ExportError(f"{path}: FRF record {i + 1} ({d.get('id1', '')}) has another frequency axis")
        r = _name(d.get("rsp_ent_name"), d.get("rsp_node"), d.get("rsp_dir"))
        q = _name(d.get("ref_ent_name"), d.get("ref_node"), d.get("ref_dir"))
        responses += [r] if r not in responses else []
        references += [q] if q not in references else []
        cells[(r, q)] = np.asarray(d["data"], dtype=complex)
    missing = [f"{r}/{q}" for r in responses for q in references if (r, q) not in cells]
    if missing:
        raise ExportError(f"{path}: FRFs missing for {', '.join(missing[:5])}: every response needs every reference")
    frf = np.stack([np.stack([cells[(r, q)] for q in references], axis=1) for r in responses], axis=1)
    coh_sets = {
        (_name(d.get("rsp_ent_name"), d.get("rsp_node"), d.get("rsp_dir")),
         _name(d.get("ref_ent_name"), d.get("ref_node"), d.get("ref_dir"))): np.asarray(d["data"], dtype=float)
        for d in sets if d.get("type") == 58 and int(d.get("func_type", -1)) == 6
    }  # fmt: skip
    coherence = None
    if all((r, q) in coh_sets for r in responses for q in references):
        coherence = np.stack([np.stack([coh_sets[(r, q)] for q in references], axis=1) for r in responses], axis=1)
    if freqs.size < 2 or np.any(np.diff(freqs) <= 0) or freqs[0] < 0:
        raise ExportError(f"{path}: the FRFs' frequencies must increase from 0 Hz up")
    first = frfs[0]
    return UffFrfs(
        freqs, frf, responses, references, int(first.get("ordinate_spec_data_type", 0) or 0),
        int(first.get("orddenom_spec_data_type", 0) or 0), str(first.get("ordinate_axis_units_lab", "")).strip(),
        coherence,
    )  # fmt: skip


def to_receptance(frfs: UffFrfs) -> np.ndarray:
    """Displacement over force (m/N) from a receptance, mobility or accelerance file."""
    w = 2 * np.pi * frfs.freqs_hz
    with np.errstate(divide="ignore", invalid="ignore"):
        if frfs.response_type == 11:
            out = frfs.frf / (1j * w)[:, None, None]
        elif frfs.response_type == 12:
            out = frfs.frf / (-(w**2))[:, None, None]
        else:
            out = frfs.frf
    return np.where(np.isfinite(out), out, 0.0)
