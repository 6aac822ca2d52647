"""Benchmark: what self-calibration costs in the whole `slamscope run` command (issue 19 §2): plain SLAM,
`--self-calibrate --no-surface-offsets` (the wheels' scales alone) and `--self-calibrate` (with each object
class's surface offset: one more variable per class, and every landmark factor a Python callback), on a
900-frame paper-preset loop whose wheels are +5 %/+2 % off, the front-end from a warm cache.

    .venv/bin/python bench/bench_self_calibration.py [--frames 900] [--repeat 3]

Rows are measured in turn, `--repeat` times each, and the median is shown, with user + sys CPU seconds
(getrusage of the children), which the machine's load changes less; the ratios are to plain SLAM's, of one
benchmark run. The sequence is simulated once into ~/.cache/slamscope/bench (its front-end cached there too).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dataset import machine, timed_command  # noqa: E402

ROWS = {"plain SLAM": [], "--self-calibrate --no-surface-offsets": ["--self-calibrate", "--no-surface-offsets"],
        "--self-calibrate (surface offsets)": ["--self-calibrate"]}


def sequence(frames: int) -> Path:
    """The benchmark's drive: paper-room, --preset paper, wheels +5 %/+2 % off, seed 7 (simulated once)."""
    from slam.core.progress import SILENT
    from slam.io.cache import default_cache_dir
    from slam.sim.simulate import SimulationSettings, apply_simulation_preset, simulate

    path = default_cache_dir() / "bench" / f"paper-room-loop-seed7-{frames}-paper-wheels-5-2"
    if not (path / "simulation.json").exists():
        print(f"simulating {frames} frames into {path} (once)")
        settings = SimulationSettings(world="paper-room", trajectory="loop", frames=frames, seed=7)
        apply_simulation_preset(settings, "paper")
        settings.odometry_noise.wheelbase_error, settings.odometry_noise.wheel_radius_error = 0.05, 0.02
        simulate(settings, path, progress=SILENT)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    seq = sequence(args.frames)
    cache = seq.parent / "frontend-cache"
    base = [sys.executable, "-m", "app.cli", "run", str(seq), "--out", "{tmp}/run", "--quiet", "--preset", "paper",
            "--cache-dir", str(cache)]
    timed_command(base)  # warms the front-end cache: every row then only solves
    figures: dict[str, list[tuple[float, float, float]]] = {name: [] for name in ROWS}
    for _ in range(args.repeat):
        for name, flags in ROWS.items():
            figures[name].append(timed_command(base + flags))
    print(f"slamscope run, {args.frames} frames, --preset paper, wheels +5 %/+2 %, front-end cached; median of "
          f"{args.repeat} ({machine()}):")
    plain = statistics.median(w for w, _, _ in figures["plain SLAM"])
    for name, runs in figures.items():
        wall = statistics.median(w for w, _, _ in runs)
        cpu = statistics.median(u + s for _, u, s in runs)
        print(f"  {name:40s} {wall:6.2f} s wall ({wall / plain:4.2f} x plain), {cpu:6.2f} s CPU")


if __name__ == "__main__":
    main()
