"""Benchmark: the size of `slamscope export-rerun`'s recording a frame, and the whole command's time,
on a simulated paper-room run (simulated and run once into the cache).

    .venv/bin/python bench/bench_rerun.py [--frames 150] [--seed 7] [--every 1]

Prints the file's bytes a frame, its total, the command's wall time, and where the bytes go (each
entity's share of the chunks' decoded Arrow bytes: the file itself is LZ4-compressed on top).
"""

from __future__ import annotations

import argparse
import collections
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from slam.io.cache import default_cache_dir

SLAMSCOPE = Path(sys.executable).with_name("slamscope")


def slamscope(*args: str) -> None:
    r = subprocess.run([str(SLAMSCOPE), *args], capture_output=True, text=True)  # no progress bars
    if r.returncode:
        sys.exit(f"slamscope {' '.join(args)} failed:\n{r.stderr}")


def entity_bytes(path: Path) -> dict[str, int]:
    from rerun.chunk import RrdReader

    out: collections.Counter[str] = collections.Counter()
    for chunk in RrdReader(path).stream():
        out[chunk.entity_path] += chunk.to_record_batch().nbytes
    return dict(out.most_common())


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--every", type=int, default=1)
    args = parser.parse_args()
    where = default_cache_dir() / "bench" / f"rerun-paper-room-loop-seed{args.seed}-{args.frames}"
    seq, rundir = where / "seq", where / "run"
    if not (seq / "simulation.json").exists():
        slamscope("simulate", "--world", "paper-room", "--trajectory", "loop", "--seed", str(args.seed),
                  "--frames", str(args.frames), "--out", str(seq))
    if not (rundir / "estimate.txt").exists():
        slamscope("run", str(seq), "--out", str(rundir), "--quiet")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run.rrd"
        t = time.perf_counter()
        slamscope("export-rerun", str(rundir), "--out", str(out), "--every", str(args.every), "--quiet")
        seconds = time.perf_counter() - t
        size = out.stat().st_size
        logged = len(range(0, args.frames, args.every)) + (1 if (args.frames - 1) % args.every else 0)
        print(f"export-rerun, {args.frames} frames (--every {args.every}: {logged} logged): {size / 1e6:.2f} MB, "
              f"{size / logged / 1e3:.1f} KB a logged frame, {seconds:.1f} s the whole command")
        shares = entity_bytes(out)
        total = sum(shares.values())
        for entity, n in shares.items():
            if n / total >= 0.005:
                print(f"  {entity:<34} {100 * n / total:5.1f} % ({n / logged / 1e3:.1f} KB a frame decoded)")


if __name__ == "__main__":
    main()
