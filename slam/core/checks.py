"""Checks of values read from users' files (JSON of worlds, sessions, checkpoints), how a bad value is
quoted in the one-line error that names it, and the ranges values are checked against (`Range`)."""

from __future__ import annotations

import math
from dataclasses import dataclass


def is_int(value: object) -> bool:
    """An integer, and not a bool (JSON's true is a Python int)."""
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: object) -> bool:
    """A finite int or float that converts to a float (not a bool, NaN, infinity or a 400-digit integer)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def quoted(value: object, limit: int = 80) -> str:
    """A bad value as an error message shows it: its repr, cut short (a damaged file may hold anything)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


@dataclass(frozen=True)
class Range:
    """A finite number (or, `whole`, an integer) in [lo, hi], open at an end where told; `what` is how a
    message names it ("a probability in [0, 1]"), else the range itself. The one description of a
    value's range that the command line's flags and the files' checks share (slam.limits)."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False
    whole: bool = False
    what: str = ""

    def holds(self, value: object) -> bool:
        if not (is_int(value) if self.whole else is_number(value)):
            return False
        low_ok = value > self.lo if self.lo_open else value >= self.lo  # type: ignore[operator]
        high_ok = value < self.hi if self.hi_open else value <= self.hi  # type: ignore[operator]
        return low_ok and high_ok

    @property
    def expected(self) -> str:
        if self.what:
            return self.what
        if self.whole:
            if self.hi == math.inf:
                return f"a whole number at least {self.lo:g}"
            return f"a whole number from {self.lo:g} to {self.hi:g}"
        if self.hi == math.inf:
            return f"a finite number {'above' if self.lo_open else 'of at least'} {self.lo:g}"
        return f"a number in {'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"
