"""Benchmark: `slamscope sweep`, the whole command as a user runs it, on the demo's 900-frame sequence
(paper-room, seed 7): 30 association thresholds (0.1:3.0:0.1), the exact solve at each, on every core
(goal: at most 30 s here), and on one worker beside it for the ratio. The front-end is made (and cached)
first, untimed, as a user's earlier run or the app would have made it.

    .venv/bin/python bench/bench_sweep.py [--frames 900] [--values 0.1:3.0:0.1]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_dataset import machine, timed_command  # noqa: E402
from bench_pipeline import sequence  # noqa: E402

from slam.io.cache import default_cache_dir  # noqa: E402
from slam.pipeline import RunSettings, frontend_for  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=900)
    parser.add_argument("--values", default="0.1:3.0:0.1")
    args = parser.parse_args()
    seq = sequence(args.frames, 7)
    t0 = time.perf_counter()
    frontend_for(seq, RunSettings(), default_cache_dir())
    print(f"{machine()}\nfront-end of {args.frames} frames ready in {time.perf_counter() - t0:.1f} s (cached from now on)")
    slamscope = shutil.which("slamscope") or str(Path(sys.executable).with_name("slamscope"))
    for workers in ("2", "1"):
        wall, user, system = timed_command([slamscope, "sweep", str(seq.path), "--assoc-threshold", args.values, "--out",
                                            "{tmp}/sweep", "--quiet", "--workers", workers])
        print(f"sweep {args.values} on {args.frames} frames, {workers} worker(s): {wall:.1f} s wall, "
              f"{user + system:.1f} s CPU (goal <= 30 s with every core)")
    print(machine())


if __name__ == "__main__":
    main()
