"""argparse value types with physical ranges: a number outside its range (or NaN, or a
word) is refused by argparse itself with one line naming the option and the range."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def number(lo: float, hi: float, unit: str = "", integer: bool = False) -> Callable[[str], float]:
    """A float (or int) in [lo, hi]."""
    suffix = f" {unit}" if unit else ""

    def parse(text: str) -> float:
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            kind = "a whole number" if integer else "a number"
            raise argparse.ArgumentTypeError(f"{text!r} is not {kind}") from None
        if not math.isfinite(value) or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{text} is outside {lo:g} .. {hi:g}{suffix}")
        return value

    parse.__name__ = "integer" if integer else "number"  # argparse names the type in errors
    return parse


def integer(lo: int, hi: int, unit: str = "") -> Callable[[str], int]:
    return number(lo, hi, unit, integer=True)  # type: ignore[return-value]
