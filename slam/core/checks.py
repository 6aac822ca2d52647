"""Checks of values read from users' files (JSON of worlds, sessions, checkpoints), and how a bad
value is quoted in the one-line error that names it."""

from __future__ import annotations

import math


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
