"""The built-in demo: a simulated paper-room sequence, made on first use and cached; while it is made, a
process of its own simulates (a core of its own) and tells each frame as it is on disk, so the app
steps the frames made so far (app.starting)."""

from __future__ import annotations

import multiprocessing
import queue
import signal
import sys
from collections import deque
from collections.abc import Iterator
from pathlib import Path

from slam.core.progress import SILENT, TERMINAL, Progress
from slam.core.sequence import Frame, Sequence
from slam.io.cache import default_cache_dir


def demo_settings(frames: int = 900, seed: int = 7, trajectory: str = "loop", world: str = "paper-room",
                  preset: str | None = None, turn_skid: float = 0.0):
    """The demo's simulation settings (`preset`, slam.presets: its error sources; `turn_skid`, the
    odometry's turns over-counted with their rate, slam.sim.odometry)."""
    from slam.sim.simulate import SimulationSettings, apply_simulation_preset

    settings = SimulationSettings(world=world, trajectory=trajectory, frames=int(frames), seed=int(seed))
    if preset:
        apply_simulation_preset(settings, preset)
    settings.odometry_noise.turn_skid = float(turn_skid)
    return settings


def demo_path(frames: int = 900, seed: int = 7, trajectory: str = "loop", world: str = "paper-room",
              preset: str | None = None, turn_skid: float = 0.0) -> Path:
    """Where the demo of these settings is cached (made there or not)."""
    return default_cache_dir() / "demo" / (f"{world}-{trajectory}-seed{seed}-{frames}" + (f"-{preset}" if preset else "")
                                           + (f"-skid{float(turn_skid):g}" if turn_skid else ""))


def demo_sequence(frames: int = 900, seed: int = 7, trajectory: str = "loop", world: str = "paper-room",
                  preset: str | None = None, turn_skid: float = 0.0, progress: Progress = TERMINAL) -> Path:
    """The cached demo sequence of these settings; `preset` (slam.presets) and `turn_skid` its
    simulation's error sources; `progress` hears the simulation's (slam.sim.simulate)."""
    from slam.sim.simulate import simulate

    sequence = demo_path(frames, seed, trajectory, world, preset, turn_skid)
    if not (sequence / "simulation.json").exists():
        print(f"simulating the demo sequence into {sequence} (once; later runs reuse it)")
        simulate(demo_settings(frames, seed, trajectory, world, preset, turn_skid), sequence, progress)
    return sequence


class DemoSimulation:
    """The demo simulated into its cache folder by a process of its own, frame by frame: `sequence()` is
    the folder being written (its first frame on disk), `frames()` each frame as it is on disk,
    `final()` the folder moved into place once all is written. `progress` hears the simulation's."""

    def __init__(self, settings, out: Path, progress: Progress = SILENT) -> None:
        context = multiprocessing.get_context("spawn")  # not forked: the app has threads of its own
        self.out, self.progress = out, progress
        self._messages = context.Queue()
        # Set when every frame has been read here: only then does the folder move into place (reading
        # it meanwhile would find its frames gone).
        self._read = context.Event()
        self._process = context.Process(target=_simulate, args=(settings, out, self._messages, self._read),
                                        daemon=True, name="demo-simulation")
        self._process.start()
        self._folder: Sequence | None = None
        self._ready: deque[int] = deque()  # frames on disk, told before `frames` asked

    def sequence(self) -> Sequence:
        """The folder being written, read as a sequence once its first frame is on disk (waits for it)."""
        while self._folder is None:
            index = self._next()
            if index is None:
                raise RuntimeError("the demo's simulation wrote no frame")
            self._ready.append(index)
        return self._folder

    def frames(self) -> Iterator[Frame]:
        """Each frame as it is on disk, frame 0 first; ends when every frame is written and read (the
        caller done with the last one), and the folder has moved into place."""
        folder = self.sequence()
        for _ in range(len(folder)):
            index = self._ready.popleft() if self._ready else self._next()
            if index is None:
                raise RuntimeError("the demo's simulation ended before its last frame")
            yield folder.frame(index)
        self._read.set()
        if self._next() is not None:
            raise RuntimeError("the demo's simulation told a frame after its last")

    def final(self) -> Sequence:
        """The demo's folder in its place (the simulation's process done)."""
        from slam.io.sources import open_sequence

        self._process.join(60)
        return open_sequence(self.out)

    def stop(self) -> None:
        """The simulation's process stopped where it still runs (its half-written folder goes with it)."""
        if self._process.is_alive():
            self._process.terminate()
        self._process.join(10)

    def _next(self) -> int | None:
        """The next frame on disk (None: all written), telling the progress on the way."""
        while True:
            try:
                kind, value = self._messages.get(timeout=1.0)
            except queue.Empty:
                if not self._process.is_alive():
                    raise RuntimeError(f"the demo's simulation stopped (exit code {self._process.exitcode})") from None
                continue
            if kind == "progress":
                self.progress.report("simulating", value)
            elif kind == "frame":
                folder, index = value
                if self._folder is None:
                    from slam.io.sources import open_sequence

                    self._folder = open_sequence(folder)
                return index
            elif kind == "done":
                return None
            else:
                raise RuntimeError(f"the demo's simulation failed: {value}")


def _simulate(settings, out: Path, messages, read) -> None:
    """The simulation process: simulate, telling each frame written; before the folder moves into place,
    wait until every frame was `read`; then "done" (or what failed)."""
    from slam.sim.simulate import simulate

    # Stopped (the app going away): out by an exception, so the half-written folder is removed.
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))

    def written(folder: Path, i: int) -> None:
        messages.put(("frame", (str(folder), i)))
        if i == settings.frames - 1 and not read.wait(3600):
            raise TimeoutError("the app read no more frames for an hour")

    try:
        simulate(settings, out, Progress(lambda _, share: messages.put(("progress", share))), on_frame=written)
        messages.put(("done", str(out)))
    except Exception as e:
        messages.put(("error", f"{type(e).__name__}: {e}"))
