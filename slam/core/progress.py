"""The one progress type: how far a long step is, told to whoever listens (a terminal bar, the app's
page, both, or nobody). Every long-running function takes one `Progress`; `SILENT` tells nobody."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass

from tqdm import tqdm

Listener = Callable[[str, float], None]  # what is being done, and the share of it done (0 to 1)


@dataclass(frozen=True)
class Progress:
    """`listener` hears (step, share) as a step goes; `bar` draws a tqdm bar per step on stderr."""

    listener: Listener | None = None
    bar: bool = False
    unit: str = "frame"

    def report(self, step: str, share: float) -> None:
        """Tell the listener directly (a step whose share is not a count of items)."""
        if self.listener is not None:
            self.listener(step, share)

    @contextlib.contextmanager
    def step(self, name: str, total: int, unit: str | None = None) -> Iterator[Callable[[int], None]]:
        """A step of `total` items: the context gives `advance(n=1)`. The bar is closed on the way out,
        an error included, so that the error prints on a line of its own."""
        with tqdm(total=total, desc=name, unit=unit or self.unit, disable=not self.bar) as bar:
            done = 0

            def advance(n: int = 1) -> None:
                nonlocal done
                done += n
                bar.update(n)
                if self.listener is not None:
                    self.listener(name, done / total if total else 1.0)

            yield advance

    def quiet(self) -> Progress:
        """The same listener without the terminal bar."""
        return Progress(self.listener, False, self.unit)


SILENT = Progress()
TERMINAL = Progress(bar=True)
