"""Value checks for TOML files (scenarios, bench configurations): every key has a kind
and, when numeric, a physical range. `check` walks a value against its spec and returns
the first problem as text ("expected a number in 0 .. 5000 N m, got nan"), or None.
Lists are checked element by element, so a nested list or a string where numbers belong
is named, never handed on."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Num:
    lo: float
    hi: float
    unit: str = ""
    integer: bool = False  # a TOML integer
    whole: bool = False  # a whole value, written 23 or 23.0 (tooth and pulse counts)

    def describe(self) -> str:
        kind = "a whole number" if self.integer or self.whole else "a number"
        unit = f" {self.unit}" if self.unit else ""
        return f"{kind} in {self.lo:g} .. {self.hi:g}{unit}"


@dataclass(frozen=True)
class Text:
    choices: tuple[str, ...] | None = None

    def describe(self) -> str:
        return "one of " + ", ".join(repr(c) for c in self.choices) if self.choices else "a string"


@dataclass(frozen=True)
class Flag:
    """true or false (TOML booleans only: 1 and "yes" are refused)."""

    def describe(self) -> str:
        return "true or false"


@dataclass(frozen=True)
class ListOf:
    item: Spec
    min_len: int = 0
    max_len: int = 10_000

    def describe(self) -> str:
        if self.min_len == self.max_len:
            size = f"{self.min_len} of"
        else:
            size = f"{self.min_len} to {self.max_len} of" if self.max_len < 10_000 else f"at least {self.min_len} of"
        return f"a list of {size} {self.item.describe()}"


@dataclass(frozen=True)
class Table:
    """An inline table (TOML { ... }) with known keys."""

    keys: dict[str, Spec]
    required: tuple[str, ...] = ()

    def describe(self) -> str:
        return "a table {" + ", ".join(f"{k} = ..." for k in self.keys) + "}"


@dataclass(frozen=True)
class OneOf:
    options: tuple[Spec, ...]

    def describe(self) -> str:
        return " or ".join(o.describe() for o in self.options)


Spec = Num | Text | Flag | ListOf | Table | OneOf


def check(value: Any, spec: Spec) -> str | None:
    """None if value fits spec, else what was expected and what came."""
    if isinstance(spec, OneOf):
        for option in spec.options:
            if check(value, option) is None:
                return None
        return f"expected {spec.describe()}, got {value!r}"
    if isinstance(spec, Num):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected {spec.describe()}, got {type(value).__name__} {value!r}"
        if spec.integer and not isinstance(value, int):
            return f"expected {spec.describe()}, got {value!r}"
        if not math.isfinite(value) or not spec.lo <= value <= spec.hi:
            return f"expected {spec.describe()}, got {value!r}"
        if spec.whole and value != round(value):
            return f"expected {spec.describe()}, got {value!r}"
        return None
    if isinstance(spec, Flag):
        return None if isinstance(value, bool) else f"expected {spec.describe()}, got {value!r}"
    if isinstance(spec, Text):
        if not isinstance(value, str):
            return f"expected {spec.describe()}, got {type(value).__name__} {value!r}"
        if spec.choices and value not in spec.choices:
            return f"expected {spec.describe()}, got {value!r}"
        return None
    if isinstance(spec, ListOf):
        if not isinstance(value, list):
            return f"expected {spec.describe()}, got {type(value).__name__} {value!r}"
        if not spec.min_len <= len(value) <= spec.max_len:
            return f"expected {spec.describe()}, got {len(value)} items"
        for i, item in enumerate(value):
            problem = check(item, spec.item)
            if problem is not None:
                return f"item {i}: {problem}"
        return None
    if isinstance(spec, Table):
        if not isinstance(value, dict):
            return f"expected {spec.describe()}, got {type(value).__name__} {value!r}"
        for key in value:
            if key not in spec.keys:
                return f"unknown key {key!r}; allowed: {', '.join(spec.keys)}"
        for key in spec.required:
            if key not in value:
                return f"missing key {key!r}"
        for key, item in value.items():
            problem = check(item, spec.keys[key])
            if problem is not None:
                return f"{key}: {problem}"
        return None
    raise TypeError(f"unknown spec {spec!r}")


def misplaced_key_problem(key: str, value: Any, keys_of: dict[str, Any], sections: Any) -> str:
    """What is wrong with a top-level TOML entry that is not a [section] table: a key
    written above every section header, or a section written as an array of tables."""
    if isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
        return f"[[{key}]] repeats a section: write [{key}] once"
    owner = next((section for section, keys in keys_of.items() if key in keys), None)
    if owner:
        where = f"it is a [{owner}] setting: put it under [{owner}]"
    elif key in sections:
        where = f"[{key}] is a section: its settings go under a [{key}] line"
    else:
        where = "settings go under a [section]"
    return f"{key} stands before any [section]; {where}"
