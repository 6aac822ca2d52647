"""Benchmark: the simulator's full render (`Renderer.render`, a ray per pixel, what `slamscope
simulate` writes) of a 640 x 480 frame: frames per second and CPU milliseconds a frame
(time.process_time, every thread of this process counted), then, in the same run, where a frame's
CPU goes: ray generation, ray casting (open3d), depth noise, shading, and the PNG encoding that
`simulate` does beside it (on threads of its own), each frame's three images written as it writes them.

    .venv/bin/python bench/bench_render.py [--frames 90] [--threads 1] [--simulate 900]
    PYTHONPATH=/tmp/old /work/main/.venv/bin/python bench/bench_render.py   # an older checkout's render

The frames are spread evenly over the demo's sequence (paper-room, loop, 900 frames, seed 7), each
drawn from the generator `simulate` gives it. `--threads`: open3d's ray-casting threads (1: the one
core the goal is set for; `simulate` uses 0, all cores). `--simulate N` also times the whole
`slamscope simulate --frames N` command as a user runs it (a subprocess: start-up, rendering, PNG
threads, writing), wall clock and CPU.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dataset import machine, timed_command  # noqa: E402

from slam.core.camera import SIMULATED  # noqa: E402
from slam.sim.render import Renderer  # noqa: E402
from slam.sim.simulate import PNG_PARAMETERS, SimulationSettings, _images, _write_png, make_trajectory  # noqa: E402
from slam.sim.world import load_world  # noqa: E402

GOAL_FPS = 30.0


class _TimedScene:
    """The renderer's RaycastingScene with its cast_rays timed (the rest passes through)."""

    def __init__(self, scene: Any, spent: dict[str, float]) -> None:
        self._scene, self._spent = scene, spent

    def cast_rays(self, *args: Any, **kwargs: Any) -> Any:
        start = time.process_time()
        try:
            return self._scene.cast_rays(*args, **kwargs)
        finally:
            self._spent["ray casting"] += time.process_time() - start

    def __getattr__(self, name: str) -> Any:
        return getattr(self._scene, name)


def _timed(f: Callable, name: str, spent: dict[str, float]) -> Callable:
    def call(*args: Any, **kwargs: Any) -> Any:
        start = time.process_time()
        try:
            return f(*args, **kwargs)
        finally:
            spent[name] += time.process_time() - start
    return call


def frames(count: int, seed: int) -> tuple[list[np.ndarray], list[int]]:
    """`count` poses of the demo's trajectory, evenly spread, and their frame indices."""
    settings = SimulationSettings(world="paper-room", trajectory="loop", frames=900, seed=seed)
    _, poses = make_trajectory(settings, load_world(settings.world))
    index = np.linspace(0, len(poses) - 1, count).round().astype(int)
    return [poses[i] for i in index], [int(i) for i in index]


def render_speed(renderer: Renderer, poses: list[np.ndarray], index: list[int], seed: int) -> tuple[float, float]:
    """(wall seconds, CPU seconds) of rendering every pose once."""
    wall, cpu = time.perf_counter(), time.process_time()
    for pose, i in zip(poses, index, strict=True):
        renderer.render(pose, np.random.default_rng([seed, 1, i]))
    return time.perf_counter() - wall, time.process_time() - cpu


def breakdown(renderer: Renderer, poses: list[np.ndarray], index: list[int], seed: int) -> tuple[dict[str, float], float]:
    """CPU seconds per part over all poses (the render's own methods timed where it calls them), and
    the render's total."""
    spent: dict[str, float] = defaultdict(float)
    renderer.scene = _TimedScene(renderer.scene, spent)  # type: ignore[assignment]
    # _grid_rays makes a whole image's rays where a render has it (older ones call _rays).
    for method, name in (("_rays", "ray generation"), ("_grid_rays", "ray generation"), ("_noisy", "depth noise"),
                         ("_shade", "shading")):
        if hasattr(renderer, method):
            setattr(renderer, method, _timed(getattr(renderer, method), name, spent))
    total = 0.0
    with tempfile.TemporaryDirectory(prefix="bench-render-") as tmp:
        for pose, i in zip(poses, index, strict=True):
            start = time.process_time()
            rgb, depth, instances = renderer.render(pose, np.random.default_rng([seed, 1, i]))
            total += time.process_time() - start
            # The three images as slam.sim.simulate writes them (its conversions, its encoder settings).
            for name, image in _images(rgb, depth, instances):
                start = time.process_time()
                _write_png(Path(tmp) / f"{name}.png", image, PNG_PARAMETERS[name])
                spent[f"PNG {name}"] += time.process_time() - start
    return spent, total


def simulate_command(frames: int, seed: int) -> tuple[float, float, float]:
    """(wall seconds, user CPU seconds, system CPU seconds) of `slamscope simulate --frames N`."""
    slamscope = shutil.which("slamscope") or str(Path(sys.executable).with_name("slamscope"))
    return timed_command([slamscope, "simulate", "--world", "paper-room", "--trajectory", "loop", "--seed", str(seed),
                          "--frames", str(frames), "--out", "{tmp}/seq"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=90)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--threads", type=int, default=1, help="open3d's ray-casting threads (0: all cores)")
    parser.add_argument("--simulate", type=int, default=0, metavar="N", help="also time `slamscope simulate --frames N`")
    args = parser.parse_args()

    print(machine())
    print(f"render: {sys.modules[Renderer.__module__].__file__}")  # which checkout's (PYTHONPATH picks it)
    poses, index = frames(args.frames, args.seed)
    world = load_world("paper-room")
    renderer = Renderer(world, SIMULATED, threads=args.threads)
    renderer.render(poses[0], np.random.default_rng(0))  # the scene's BVH is built on the first cast
    n = len(poses)
    print(f"full render of {SIMULATED.width} x {SIMULATED.height}, paper-room loop seed {args.seed}, {n} frames spread "
          f"over the demo's 900, ray-casting threads {args.threads}:")
    wall, cpu = render_speed(renderer, poses, index, args.seed)
    print(f"  {n / wall:.1f} frames/s, {1000 * cpu / n:.1f} ms CPU a frame (goal {GOAL_FPS:.0f} frames/s, "
          f"{1000 / GOAL_FPS:.0f} ms)")

    spent, total = breakdown(Renderer(world, SIMULATED, threads=args.threads), poses, index, args.seed)
    parts = ("ray generation", "ray casting", "depth noise", "shading")
    rest = total - sum(spent[p] for p in parts)
    print("  where it goes, CPU ms a frame: " + ", ".join(f"{p} {1000 * spent[p] / n:.1f}" for p in parts)
          + f", the rest {1000 * rest / n:.1f} (render {1000 * total / n:.1f})")
    png = [f"PNG {p}" for p in ("rgb", "depth", "instances")]
    print(f"  and beside it in simulate, PNG encoding and writing {1000 * sum(spent[p] for p in png) / n:.1f} ms CPU a frame ("
          + ", ".join(f"{p[4:]} {1000 * spent[p] / n:.1f}" for p in png) + ")")

    if args.simulate:
        wall, user, system = simulate_command(args.simulate, args.seed)
        print(f"slamscope simulate --world paper-room --trajectory loop --seed {args.seed} --frames {args.simulate}: "
              f"{wall:.1f} s ({args.simulate / wall:.1f} frames/s), user CPU {user:.1f} s, system {system:.1f} s")
    print(machine())


if __name__ == "__main__":
    main()
