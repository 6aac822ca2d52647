"""Benchmark: frames per second of the whole `slamscope dataset` command as a user runs it (a
subprocess: start-up, worker processes, simulation, front-end, iSAM2, writing), with the default
fast render and with --full-render, and the user CPU seconds per frame, which a busy machine
inflates less than the wall clock.

    .venv/bin/python bench/bench_dataset.py [--count 4] [--frames 600] [--modes fast,full]

Any further arguments go to `slamscope dataset` (e.g. --workers 1). To time another checkout's
code with the same command, put it first on PYTHONPATH: the subprocess inherits it.
"""

from __future__ import annotations

import argparse
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

MODES = {"fast": [], "full": ["--full-render"]}  # the flags each mode adds


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return f"{platform.node()}: {cpu}, {cores} cores; load average {load} (1, 5, 15 min)"


def timed_command(argv: list[str]) -> tuple[float, float, float]:
    """(wall seconds, user CPU seconds, system CPU seconds) of one command, its worker processes included
    (they are its children, reaped before it exits); `{tmp}` in `argv` is a fresh temporary folder."""
    with tempfile.TemporaryDirectory(prefix="bench-") as tmp:
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run([a.replace("{tmp}", tmp) for a in argv], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, after.ru_utime - before.ru_utime, after.ru_stime - before.ru_stime


def run(slamscope: str, count: int, frames: int, flags: list[str]) -> tuple[float, float, float]:
    """One `slamscope dataset` timed (timed_command)."""
    return timed_command([slamscope, "dataset", "--count", str(count), "--frames", str(frames), "--out", "{tmp}/ds", *flags])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--count", type=int, default=4)
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--modes", default="fast,full", help="some of " + ",".join(MODES))
    parser.add_argument("--slamscope", default=shutil.which("slamscope") or str(Path(sys.executable).with_name("slamscope")))
    args, extra = parser.parse_known_args()
    print(machine())
    frames = args.count * args.frames
    for mode in args.modes.split(","):
        flags = [*MODES[mode], *extra]
        wall, user, system = run(args.slamscope, args.count, args.frames, flags)
        print(f"{mode:5s} slamscope dataset --count {args.count} --frames {args.frames} {' '.join(flags)}".rstrip())
        print(f"      {frames} frames in {wall:.1f} s: {frames / wall:.0f} frames/s (goal >= 100); "
              f"user CPU {user:.1f} s = {1000 * user / frames:.1f} ms a frame, system {system:.1f} s")


if __name__ == "__main__":
    main()
