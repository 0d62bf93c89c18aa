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
    parse.range_text = f"{lo:g} .. {hi:g}{suffix}"  # type: ignore[attr-defined]  # for --help
    return parse


NO_HELP = "\x00"  # help text of an option given none (argparse would hide a blank one)


class HelpFormatter(argparse.HelpFormatter):
    """--help with every option's default and, for numbers, its range and unit."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        if action.help == argparse.SUPPRESS:
            return action.help
        extra = []
        allowed = getattr(action.type, "range_text", None)
        if allowed and "%(" not in text:
            extra.append(allowed)
        default = action.default
        plain = default is None or default is False or default == argparse.SUPPRESS
        if not plain and action.option_strings and "default" not in text:
            extra.append(f"default {default}")
        text = text.replace(NO_HELP, "").strip()
        if extra:
            text = f"{text} ({'; '.join(extra)})" if text else "; ".join(extra)
        return text.replace("%", "%%") if "%(" not in text else text


class Parser(argparse.ArgumentParser):
    """The avc parser: its subcommands inherit the formatter."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]

    def add_argument(self, *args: object, **kwargs: object) -> argparse.Action:
        # An option without help text still shows its default and range.
        if kwargs.get("help") is None and kwargs.get("action") not in ("help", "version"):
            kwargs["help"] = "print JSON instead of text" if "--json" in args else NO_HELP
        return super().add_argument(*args, **kwargs)  # type: ignore[arg-type]


def integer(lo: int, hi: int, unit: str = "") -> Callable[[str], int]:
    return number(lo, hi, unit, integer=True)  # type: ignore[return-value]
