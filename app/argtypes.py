"""Value types for the command line's flags: a bad value is refused by argparse with one line that
names the flag and the range expected (exit code 2), before any work starts. A flag that sets a run
setting takes its range from slam.limits (`setting`), the table sessions and run folders are checked
against too."""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from slam.core.checks import Range
from slam.limits import LIMITS, Maybe


def checked(rule: Range) -> Callable[[str], float | int]:
    """A parser of `rule`'s values: a whole number or a float (nan and inf always refused)."""
    def parse(text: str) -> float | int:
        try:
            value: float | int = int(text) if rule.whole else float(text)
        except ValueError:
            kind = "a whole number" if rule.whole else "a number"
            raise argparse.ArgumentTypeError(f"expected {kind}, found {text!r}") from None
        if not rule.holds(value):
            raise argparse.ArgumentTypeError(f"expected {rule.expected}, found {text}")
        return value

    parse.__name__ = "integer" if rule.whole else "number"  # argparse names the type in its messages
    return parse


def number(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, hi_open: bool = False,
           what: str = "") -> Callable[[str], float]:
    """A finite float in [lo, hi] (open at an end where told); nan and inf are always refused."""
    return checked(Range(lo, hi, lo_open, hi_open, what=what))  # type: ignore[return-value]


def integer(lo: int | None = None, hi: int | None = None, what: str = "") -> Callable[[str], int]:
    low, high = -math.inf if lo is None else lo, math.inf if hi is None else hi
    if lo is None and not what:
        what = f"a whole number at most {hi}"
    return checked(Range(low, high, whole=True, what=what))  # type: ignore[return-value]


def setting(path: str) -> Callable[[str], float | int]:
    """The flag of a run setting (e.g. "association.threshold"): its range from slam.limits."""
    rule = LIMITS[path]
    rule = rule.rule if isinstance(rule, Maybe) else rule
    assert isinstance(rule, Range), path
    return checked(rule)


POSITIVE = number(0.0, lo_open=True)  # metres, seconds: above zero
NON_NEGATIVE = number(0.0)
PROBABILITY = number(0.0, 1.0, what="a probability in [0, 1]")
SYSTEMATIC_ERROR = number(-0.5, 0.5, what="a fraction in [-0.5, 0.5] (e.g. 0.03 for 3 %)")
COUNT = integer(1)  # frames, trajectories, epochs
ZERO_OR_MORE = integer(0)
PORT = integer(0, 65535, what="a port from 0 to 65535")


def file_path(text: str) -> Path:
    """An output file's path: one ending in a slash names a folder, which a file output never is (it was
    written as a plain file of that name)."""
    if text.endswith(("/", os.sep)):
        raise argparse.ArgumentTypeError(f"expected a file path, found {text!r} (a folder: it ends with '/')")
    return Path(text)
