"""Value types for the command line's flags: a bad value is refused by argparse with one line that
names the flag and the range expected (exit code 2), before any work starts."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def number(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, hi_open: bool = False,
           what: str = "") -> Callable[[str], float]:
    """A finite float in [lo, hi] (open at an end where told); nan and inf are always refused."""
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, found {text!r}") from None
        low_ok = value > lo if lo_open else value >= lo
        high_ok = value < hi if hi_open else value <= hi
        if not math.isfinite(value) or not low_ok or not high_ok:
            raise argparse.ArgumentTypeError(f"expected {what or _range(lo, hi, lo_open, hi_open)}, found {text}")
        return value

    parse.__name__ = "number"  # argparse names the type in its messages
    return parse


def integer(lo: int | None = None, hi: int | None = None, what: str = "") -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, found {text!r}") from None
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            bounds = (f"at least {lo}" if hi is None else f"from {lo} to {hi}") if lo is not None else f"at most {hi}"
            raise argparse.ArgumentTypeError(f"expected {what or 'a whole number ' + bounds}, found {text}")
        return value

    parse.__name__ = "integer"
    return parse


def _range(lo: float, hi: float, lo_open: bool, hi_open: bool) -> str:
    if hi == math.inf:
        return f"a finite number {'above' if lo_open else 'of at least'} {lo:g}"
    return f"a number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}"


POSITIVE = number(0.0, lo_open=True)  # metres, seconds: above zero
NON_NEGATIVE = number(0.0)
PROBABILITY = number(0.0, 1.0, what="a probability in [0, 1]")
SYSTEMATIC_ERROR = number(-0.5, 0.5, what="a fraction in [-0.5, 0.5] (e.g. 0.03 for 3 %)")
COUNT = integer(1)  # frames, trajectories, epochs
ZERO_OR_MORE = integer(0)
PORT = integer(0, 65535, what="a port from 0 to 65535")
