"""Benchmark: frames per second of reading a ROS1 bag (rgb + depth, decoded) against the TUM
folder it was written from, and of a .tgz read in place.

    .venv/bin/python bench/bench_readers.py [--frames 300]
"""

from __future__ import annotations

import argparse
import shutil
import tarfile
import tempfile
import time
from pathlib import Path

from slam.io.bag_writer import write_bag
from slam.io.cache import default_cache_dir
from slam.io.sources import open_sequence
from slam.sim.simulate import SimulationSettings, simulate


def read_all(path: Path) -> tuple[int, float]:
    t = time.perf_counter()
    seq = open_sequence(path)
    for i in range(len(seq)):
        frame = seq.frame(i)
        frame.rgb()
        frame.depth()
    return len(seq), time.perf_counter() - t


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=300)
    args = parser.parse_args()
    folder = default_cache_dir() / "bench" / f"paper-room-loop-seed3-{args.frames}"
    if not (folder / "simulation.json").exists():
        simulate(SimulationSettings(frames=args.frames, seed=3), folder)
    with tempfile.TemporaryDirectory() as tmp:
        bag = write_bag(folder, Path(tmp) / "seq.bag", simulated_extras=False)
        archive = Path(tmp) / "seq.tgz"
        staged = Path(tmp) / "rgbd_dataset_freiburg2_bench"
        staged.mkdir()
        for name in ("rgb", "depth"):
            shutil.copytree(folder / name, staged / name)
        for name in ("rgb.txt", "depth.txt", "groundtruth.txt"):
            shutil.copy(folder / name, staged / name)
        with tarfile.open(archive, "w:gz") as tar:
            tar.add(staged, arcname=staged.name)
        size = bag.stat().st_size / 2**20
        for label, path in (("TUM folder", folder), ("ROS1 bag", bag), (".tgz in place", archive)):
            n, dt = read_all(path)
            extra = f" ({size:.0f} MiB)" if label == "ROS1 bag" else ""
            print(f"{label:>14}: {n} frames in {dt:.2f} s, {n / dt:.0f} frames/s{extra}")


if __name__ == "__main__":
    main()
