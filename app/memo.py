"""`Kept`: what a frame's drawing asks of the current solution again and again (its errors, the odometry's
poses), made once while that solution (and the alignment) is the current one, and handed out read-only,
so that no caller can change what the next frame reads."""

from __future__ import annotations

from collections.abc import Callable, Hashable

import numpy as np


class Kept:
    def __init__(self) -> None:
        self._current: tuple = ()
        self._made: dict[Hashable, tuple[object, np.ndarray | None]] = {}

    def get(self, current: tuple, key: Hashable, of: object, make: Callable[[], np.ndarray | None]) -> np.ndarray | None:
        """`make()` for `key` while `current` holds (`same_objects`); `of`: the object that the key's id()
        stands for, kept with the answer so that the id cannot be another's."""
        if not same_objects(self._current, current):
            self._current, self._made = current, {}
        made = self._made.get(key)
        if made is None or made[0] is not of:
            value = make()
            if value is not None:
                value.setflags(write=False)
            made = self._made[key] = (of, value)
        return made[1]


def same_objects(a: tuple | None, b: tuple) -> bool:
    """Whether two keys hold the same objects item by item (numbers, strings and None by value): by identity,
    because a solution's == would compare every record and its arrays."""
    return a is not None and len(a) == len(b) and all(
        x is y or (isinstance(x, int | str | None) and isinstance(y, int | str | None) and x == y)
        for x, y in zip(a, b, strict=True))
