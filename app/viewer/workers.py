"""The viewer's two threads: the live re-solve, which always takes the latest slider values (dragging a
slider queues one re-solve, not fifty), and the player, which steps at the chosen speed."""

from __future__ import annotations

import threading
import time
import traceback
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")


class Superseded(Exception):
    """Raised inside a job (from its progress listener) when a newer value waits: the job is given up."""


class LatestWorker(Generic[T]):
    """A daemon thread that runs `job(value)` on the latest value `submit`ted: values that arrive while a
    job runs replace one another, and one that `stale(value)` says is already in force is dropped. A job
    that raises goes to `failed(error)` (and its traceback to stderr), and the thread goes on."""

    def __init__(self, name: str, job: Callable[[T], None], failed: Callable[[Exception], None],
                 stale: Callable[[T], bool] = lambda _: False) -> None:
        self.job, self.failed, self.stale = job, failed, stale
        self._pending: T | None = None
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._idle = threading.Event()  # set while nothing is pending or running
        self._idle.set()
        self._thread = threading.Thread(target=self._run, daemon=True, name=name)

    def start(self) -> None:
        self._thread.start()

    def submit(self, value: T) -> None:
        self._idle.clear()
        self._pending = value
        self._wake.set()

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Wait until every value submitted so far has been dealt with; whether it was, within `timeout`."""
        return self._idle.wait(timeout)

    def superseded(self) -> bool:
        """Whether a newer value waits, asked on this worker's own thread (a long job may give up for it:
        raise Superseded); elsewhere (a listener another thread calls too) always False."""
        return self._pending is not None and threading.current_thread() is self._thread

    def stop(self) -> None:
        self._stop.set()
        self._wake.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(0.5)
            self._wake.clear()
            value, self._pending = self._pending, None
            if value is not None and not self.stale(value):
                try:
                    self.job(value)
                except Superseded:
                    pass
                except Exception as e:  # keep serving; say what failed
                    self.failed(e)
                    traceback.print_exc()
            if self._pending is None:
                self._idle.set()


class Player:
    """A daemon thread that, while `playing`, calls `step()` `fps()` times a second until it returns False."""

    def __init__(self, step: Callable[[], bool], fps: Callable[[], float]) -> None:
        self.step, self.fps = step, fps
        self.playing = False
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="player")

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.playing:
                t0 = time.perf_counter()
                if not self.step():
                    self.playing = False
                time.sleep(max(0.0, 1.0 / self.fps() - (time.perf_counter() - t0)))
            else:
                time.sleep(0.05)
