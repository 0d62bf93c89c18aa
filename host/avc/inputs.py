"""Reading what users hand the tools: one clear error per bad input, never a traceback.

`InputError` says which file, which key and what was expected. `open_npz` opens an npz
file (a missing file, a directory, a truncated or non-zip file, pickled objects: each an
InputError) and checks arrays by key: present, numeric or text as required, the right
number of dimensions, finite.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np


class InputError(ValueError):
    """A user's file or value that cannot be used; the message names it and says why."""


class NpzInput:
    """An open npz file whose arrays are read by key, with checks."""

    def __init__(self, path: Path, data: Any, what: str) -> None:
        self.path = path
        self._data = data
        self.what = what
        self.keys = set(data.files)

    def __contains__(self, key: str) -> bool:
        return key in self.keys

    def fail(self, key: str | None, problem: str) -> InputError:
        where = f"{self.path}" + (f": key {key!r}" if key else "")
        return InputError(f"{where}: {problem}")

    def _get(self, key: str) -> np.ndarray:
        if key not in self.keys:
            have = ", ".join(sorted(self.keys)) or "none"
            raise self.fail(None, f"no key {key!r} ({self.what}); keys in the file: {have}")
        try:
            return np.asarray(self._data[key])
        except (ValueError, OSError, zipfile.BadZipFile, EOFError) as exc:
            raise self.fail(key, f"cannot be read ({exc})") from None

    def array(
        self, key: str, ndim: int | tuple[int, ...] | None = None, complex_ok: bool = False, finite: bool = True
    ) -> np.ndarray:
        """A numeric array (real, or complex if complex_ok)."""
        a = self._get(key)
        if a.dtype.kind not in ("b", "i", "u", "f", "c"):
            raise self.fail(key, f"expected numbers, found {a.dtype} data")
        if a.dtype.kind == "c" and not complex_ok:
            raise self.fail(key, "expected real numbers, found complex ones")
        dims = (ndim,) if isinstance(ndim, int) else ndim
        if dims is not None and a.ndim not in dims:
            want = " or ".join(str(d) for d in dims)
            raise self.fail(key, f"expected {want} dimensions, found shape {a.shape}")
        if finite and a.size and not np.all(np.isfinite(a)):
            bad = int(np.size(a) - np.count_nonzero(np.isfinite(a)))
            raise self.fail(key, f"{bad} of {a.size} values are NaN or infinite")
        return a

    def scalar(self, key: str, lo: float | None = None, hi: float | None = None, unit: str = "") -> float:
        a = self.array(key)
        if a.size != 1:
            raise self.fail(key, f"expected one number, found shape {a.shape}")
        value = float(a.reshape(-1)[0])
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            raise self.fail(key, f"{value:g} {unit} is outside {lo:g} .. {hi:g} {unit}".replace("  ", " "))
        return value

    def names(self, key: str, count: int | None = None, unique: bool = True) -> list[str]:
        """A 1-d array of names (text)."""
        a = self._get(key)
        if a.dtype.kind not in ("U", "S") or a.ndim != 1:
            raise self.fail(key, f"expected a list of names, found {a.dtype} of shape {a.shape}")
        out = [str(x) for x in a]
        if count is not None and len(out) != count:
            raise self.fail(key, f"{len(out)} names for {count} entries")
        if unique and len(set(out)) != len(out):
            raise self.fail(key, "names repeat")
        return out

    def text(self, key: str) -> str:
        a = self._get(key)
        if a.dtype.kind not in ("U", "S") or a.size != 1:
            raise self.fail(key, f"expected text, found {a.dtype} of shape {a.shape}")
        return str(a.reshape(-1)[0])


@contextmanager
def open_npz(path: str | Path, what: str) -> Iterator[NpzInput]:
    """An npz file, or an InputError naming the file; `what` says what it should be
    (for example "an FRF file from avc plant export or avc frf")."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file ({what})")
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not {what}")
    try:
        data = np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as exc:
        raise InputError(f"{path}: not a readable npz file ({what}): {exc}") from None
    if not hasattr(data, "files"):
        raise InputError(f"{path}: holds a single array, not an npz archive ({what})")
    with data:
        yield NpzInput(path, data, what)


def read_json(path: str | Path, what: str) -> Any:
    """A JSON file, or an InputError naming it."""
    import json

    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file ({what})")
    try:
        return json.loads(path.read_text(encoding="utf-8-sig"))  # -sig: editors that write a BOM
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder, not {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{path}: cannot be read as text ({what}): {exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not JSON ({what}): {exc}") from None
    except RecursionError:
        raise InputError(f"{path}: nested too deeply ({what})") from None


def json_number(obj: Any, key: str, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    """obj[key] as a finite number in [lo, hi]."""
    if not isinstance(obj, dict) or key not in obj:
        raise InputError(f"{where}: missing key {key!r}")
    value = obj[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise InputError(f"{where}: {key!r} must be a finite number, got {value!r}")
    if not lo <= value <= hi:
        raise InputError(f"{where}: {key!r} = {value:g} is outside {lo:g} .. {hi:g}")
    return float(value)


def csv_list(text: str, option: str, kind: type = str, lo: float | None = None, hi: float | None = None) -> list[Any]:
    """A comma-separated option value as a list of kind, each in [lo, hi]."""
    items = [t.strip() for t in text.split(",")]
    if not text.strip() or any(not t for t in items):
        raise InputError(f"{option} {text!r}: expected a comma-separated list without empty items")
    out: list[Any] = []
    for t in items:
        try:
            value = kind(t)
        except ValueError:
            raise InputError(f"{option} {text!r}: {t!r} is not a {kind.__name__}") from None
        if kind is not str and (
            not math.isfinite(value) or (lo is not None and value < lo) or (hi is not None and value > hi)
        ):
            raise InputError(f"{option} {text!r}: {t} is outside {lo:g} .. {hi:g}")
        out.append(value)
    if len(set(out)) != len(out):
        raise InputError(f"{option} {text!r}: items repeat")
    return out


def gear_of(model: Any, gear: int, option: str = "--gear") -> int:
    """A gear the model has (1-based)."""
    n = len(model.gears.pinion_teeth)
    if not 1 <= gear <= n:
        raise InputError(f"{option} {gear}: the model {model.name!r} has gears 1 .. {n}")
    return gear


def points_of(model: Any, names: list[str], option: str, kinds: tuple[str, ...] | None = None) -> list[str]:
    """Names of the model's points (of the given kinds)."""
    allowed = [p.name for p in model.points if kinds is None or p.kind in kinds]
    bad = [n for n in names if n not in allowed]
    if bad:
        raise InputError(f"{option}: {', '.join(bad)} not in the model (allowed: {', '.join(allowed)})")
    return names


def npz_path(path: str | Path) -> Path:
    """Where numpy writes an npz named path: it adds .npz unless the name ends so."""
    text = str(path)
    return Path(text if text.endswith(".npz") else text + ".npz")
