"""The viewer's threads: the live re-solve, which always takes the latest slider values (dragging a
slider queues one re-solve, not fifty); the player, which keeps real time at the chosen speed; and
the reader, which decodes the frames' images ahead of the drawing."""

from __future__ import annotations

import threading
import time
import traceback
from collections import OrderedDict, deque
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Generic, TypeVar

import numpy as np

if TYPE_CHECKING:
    from slam.core.sequence import Sequence

T = TypeVar("T")


class Superseded(Exception):
    """Raised inside a job (from its progress listener) when a newer value waits: the job is given up."""


class LatestWorker(Generic[T]):
    """A daemon thread that runs `job(value)` on the latest value `submit`ted: values that arrive while a
    job runs replace one another, and one that `stale(value)` says is already in force is dropped. A job
    that raises goes to `failed(error)` (and its traceback to stderr), and the thread goes on."""

    def __init__(
        self,
        name: str,
        job: Callable[[T], None],
        failed: Callable[[Exception], None],
        stale: Callable[[T], bool] = lambda _: False,
    ) -> None:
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


@dataclass(frozen=True)
class PlayRate:
    """What the player reached: frames shown and dropped a second (over the last `Player.WINDOW`
    seconds), at the speed it was set to."""

    speed: float
    shown: float
    dropped: float
    playing: bool


class Player:
    """A daemon thread that, while `playing`, shows the frame real time says at the speed `fps()`: the
    frame it started at plus the seconds since, times the speed. A frame whose time passed while an
    earlier one was being drawn is skipped (dropped), never shown late, so playback keeps the speed set
    and only the frames drawn a second fall. `show(i)` draws frame i (False: past the last, stop);
    `ahead(i)` hears the frame it expects to show next; `report(rate)` hears the rate reached about
    once a second and when playback stops."""

    WINDOW = 2.0  # seconds the rate is counted over
    GAP = 0.003  # seconds left free after a frame at least, for the server to send it (a frame is sent
    # between the viewer's atomic updates: drawn back to back, none would leave)

    def __init__(
        self,
        show: Callable[[int], bool],
        frame: Callable[[], int],
        fps: Callable[[], float],
        report: Callable[[PlayRate], None] = lambda _: None,
        ahead: Callable[[int], None] = lambda _: None,
    ) -> None:
        self.show, self.frame, self.fps, self.report, self.ahead = show, frame, fps, report, ahead
        self.playing = False
        self.rate = PlayRate(0.0, 0.0, 0.0, False)
        self._shown: deque[float] = deque()
        self._dropped: deque[float] = deque()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True, name="player")

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        anchor: tuple[float, int, float] | None = None  # (when, frame, speed) playback counts from
        last, reported, took = -1, 0.0, 0.0
        while not self._stop.is_set():
            if not self.playing:
                if anchor is not None:
                    anchor = None
                    self._report(False)
                time.sleep(0.02)
                continue
            now, speed = time.perf_counter(), max(float(self.fps()), 0.1)
            if anchor is None or anchor[2] != speed or self.frame() != last:  # started, re-set, or stepped by hand
                anchor = (now, self.frame(), speed)
                last = anchor[1]
            target = anchor[1] + int((now - anchor[0]) * speed)
            if target > last:
                t0 = time.perf_counter()
                if not self.show(target):
                    self.playing = False
                    continue
                took = time.perf_counter() - t0
                self._count(self._dropped, now, target - last - 1)
                self._count(self._shown, now, 1)
                last = self.frame()
            next_at = anchor[0] + (last - anchor[1] + 1) / speed
            self.ahead(anchor[1] + int((max(next_at, time.perf_counter() + took) - anchor[0]) * speed))
            if now - reported >= 1.0:
                reported = now
                self._report(True)
            time.sleep(max(self.GAP, next_at - time.perf_counter()))

    def _count(self, times: deque[float], now: float, n: int) -> None:
        times.extend([now] * n)
        while times and times[0] < now - self.WINDOW:
            times.popleft()

    def _report(self, playing: bool) -> None:
        now = time.perf_counter()
        for times in (self._shown, self._dropped):
            self._count(times, now, 0)
        self.rate = PlayRate(
            max(float(self.fps()), 0.1), len(self._shown) / self.WINDOW, len(self._dropped) / self.WINDOW, playing
        )
        self.report(self.rate)


class FrameReader:
    """A sequence's frames' decoded images (rgb, depth). Where its frames may be read beside one another
    (a folder of PNGs; PNG decoding lets go of the GIL, so it runs beside the drawing), `ahead(i)` begins
    decoding frame i on a thread of its own and `read(i)` takes it when it is there; elsewhere (an
    archive's or a bag's one reader) `read(i)` decodes it then, on the caller's thread. Keeps the last few."""

    KEEP = 4

    def __init__(self, sequence: Sequence) -> None:
        self.sequence = sequence
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="frame-reader") if sequence.concurrent_reads else None
        self._pending: OrderedDict[int, Future] = OrderedDict()
        self._lock = threading.Lock()
        self._closed = False  # the player may ask for a frame while the viewer closes

    def _decode(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        frame = self.sequence.frame(i)
        return frame.rgb(), frame.depth()

    def ahead(self, i: int) -> None:
        if self._pool is None or not 0 <= i < len(self.sequence):
            return
        with self._lock:
            if i not in self._pending and not self._closed:
                self._pending[i] = self._pool.submit(self._decode, i)
                while len(self._pending) > self.KEEP:
                    self._pending.popitem(last=False)[1].cancel()

    def read(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            future = self._pending.get(i)
        if future is None or future.cancelled():
            return self._decode(i)
        return future.result()

    def close(self) -> None:
        with self._lock:
            self._closed = True
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


class Cancelled(Exception):
    """Raised from a progress listener to stop the work it listens to (an export the user cancelled)."""
