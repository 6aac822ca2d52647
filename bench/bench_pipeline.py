"""Benchmark: frames per second of `run` (front-end + iSAM2 back-end, rendering excluded) on a
900-frame paper-room sequence, and the time to re-solve a 4,600-frame sequence from its cached
front-end (the length of TUM pioneer_slam).

    .venv/bin/python bench/bench_pipeline.py [--frames 900] [--long-frames 4600]

Sequences are simulated once into ~/.cache/slamscope/bench and reused.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from slam.backend.associate import AssociationSettings
from slam.backend.solve import resolve, solve
from slam.core.progress import SILENT, TERMINAL
from slam.eval.report import trajectory_errors
from slam.io.cache import default_cache_dir
from slam.io.sources import open_sequence
from slam.pipeline import RunSettings, frontend_for
from slam.sim.simulate import SimulationSettings, simulate


def sequence(frames: int, seed: int):
    path = default_cache_dir() / "bench" / f"paper-room-loop-seed{seed}-{frames}"
    if not (path / "simulation.json").exists():
        print(f"simulating {frames} frames into {path} (once)")
        simulate(SimulationSettings(world="paper-room", trajectory="loop", frames=frames, seed=seed), path)
    return open_sequence(path)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--long-frames", type=int, default=4600)
    args = parser.parse_args()

    seq = sequence(args.frames, seed=7)
    t0 = time.perf_counter()
    frontend = frontend_for(seq, RunSettings(), cache_dir=None, progress=SILENT)
    t1 = time.perf_counter()
    solution = solve(frontend)
    t2 = time.perf_counter()
    n = len(seq)
    print(f"run on {n} frames: front-end {t1 - t0:.2f} s ({n / (t1 - t0):.0f} fps), back-end {t2 - t1:.2f} s "
          f"({n / (t2 - t1):.0f} fps), together {n / (t2 - t0):.0f} fps (goal >= 60)")
    err = trajectory_errors(solution, "none")
    print(f"  ATE mean: odometry {err['odometry'].stats.mean:.3f} m, SLAM {err['slam'].stats.mean:.3f} m")

    long_seq = sequence(args.long_frames, seed=1)
    long_frontend = frontend_for(long_seq, RunSettings(), cache_dir=default_cache_dir(), progress=TERMINAL)
    t3 = time.perf_counter()
    exact = solve(long_frontend)
    t4 = time.perf_counter()
    online = np.array([r.estimate for r in exact.records])
    print(f"{len(long_seq)} frames: incremental iSAM2 solve {t4 - t3:.2f} s")
    for threshold in (0.5, 1.5):
        t5 = time.perf_counter()
        fast = resolve(long_frontend, online, AssociationSettings(threshold=threshold))
        t6 = time.perf_counter()
        ref = solve(long_frontend, AssociationSettings(threshold=threshold))
        a, b = (trajectory_errors(s, "none")["slam"].stats.mean for s in (fast, ref))
        print(f"  re-solve at threshold {threshold} m: {t6 - t5:.3f} s (goal < 1 s); ATE mean {a:.3f} m "
              f"(incremental solve: {b:.3f} m, {len(fast.landmarks)} vs {len(ref.landmarks)} landmarks)")


if __name__ == "__main__":
    main()
