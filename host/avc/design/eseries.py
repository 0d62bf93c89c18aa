"""IEC 60063 preferred numbers (E12, E24, E96) and rounding of part values to them."""

from __future__ import annotations

import math

E12 = (1.0, 1.2, 1.5, 1.8, 2.2, 2.7, 3.3, 3.9, 4.7, 5.6, 6.8, 8.2)
E24 = (
    1.0,
    1.1,
    1.2,
    1.3,
    1.5,
    1.6,
    1.8,
    2.0,
    2.2,
    2.4,
    2.7,
    3.0,
    3.3,
    3.6,
    3.9,
    4.3,
    4.7,
    5.1,
    5.6,
    6.2,
    6.8,
    7.5,
    8.2,
    9.1,
)
E96 = tuple(round(10 ** (i / 96), 2) for i in range(96))
# IEC 60063 lists a few E96 values that differ from the rounded formula.
E96 = tuple({2.62: 2.61, 2.87: 2.87, 3.17: 3.16, 3.48: 3.48, 9.20: 9.31}.get(v, v) for v in E96)
SERIES = {"E12": E12, "E24": E24, "E96": E96}


def candidates(value: float, series: str) -> list[float]:
    """Preferred values in the decades around value."""
    if value <= 0 or not math.isfinite(value):
        raise ValueError(f"cannot round {value!r} to a preferred value")
    try:
        mantissas = SERIES[series.upper()]
    except KeyError:
        raise ValueError(f"unknown series {series!r}; use E12, E24 or E96") from None
    decade = math.floor(math.log10(value))
    return [m * 10.0**d for d in (decade - 1, decade, decade + 1) for m in mantissas]


def nearest(value: float, series: str = "E12") -> float:
    """The preferred value nearest on a log scale."""
    return min(candidates(value, series), key=lambda c: abs(math.log(c / value)))


def at_least(value: float, series: str = "E12") -> float:
    """The smallest preferred value not below value."""
    return min(c for c in candidates(value, series) if c >= value * (1 - 1e-9))


def at_most(value: float, series: str = "E12") -> float:
    """The largest preferred value not above value."""
    return max(c for c in candidates(value, series) if c <= value * (1 + 1e-9))
