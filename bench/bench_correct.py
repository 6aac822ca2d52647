"""Benchmark: what `slamscope correct` adds beyond its start-up on a 4,600-pose trajectory (goal: at
most 1 s in float32), for the shipped model (the stream form) and, given `--windowed CKPT`, for the
paper's windowed form; and the training work of one pass over the same poses in each form.

    .venv/bin/python bench/bench_correct.py [--windowed CKPT (e.g. an experiment's stacked.pt)]

The whole command is timed (a fresh process each time: Python, torch, the checkpoint), on a long
and on a 60-pose trajectory; the difference is what the 4,600 poses cost. Ratios come from one run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from slam.core.geometry import wrap_angle, yaw_quat
from slam.core.trajectory import TumTrajectory
from slam.io.formats import format_tum_trajectory

POSES = 4600


def drive(n: int) -> np.ndarray:
    t = np.linspace(0, 12 * np.pi * n / POSES, n)
    return np.column_stack([4 * np.cos(t), 3 * np.sin(t), wrap_angle(t + np.pi / 2)])


def write_tum(path: Path, poses: np.ndarray) -> None:
    xyz = np.column_stack([poses[:, :2], np.zeros(len(poses))])
    path.write_text(format_tum_trajectory(TumTrajectory(np.arange(len(poses)) / 30.0, xyz, yaw_quat(poses[:, 2])), ""))


def timed(argv: list[str], repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        best = min(best, time.perf_counter() - start)
    return best


def command_cost(model: str, folder: Path) -> tuple[float, float]:
    long_, short = folder / "long.txt", folder / "short.txt"
    write_tum(long_, drive(POSES))
    write_tum(short, drive(60))
    exe = [sys.executable, "-m", "app.cli", "correct", "--model", model]
    # The wheel odometry beside the estimate (the same poses), which a model with context inputs reads
    # (the shipped paper-room model does); the others ignore it.
    runs = {"long": [*exe, str(long_), "--odometry", str(long_), "--out", str(folder / "long-out.txt")],
            "short": [*exe, str(short), "--odometry", str(short), "--out", str(folder / "short-out.txt")]}
    # Interleaved, best of 5 each: the start-up (2-3 s, mostly imports) swings by more than the work.
    best = {k: timed(argv, repeats=1) for k, argv in runs.items()}
    for _ in range(4):
        for k, argv in runs.items():
            best[k] = min(best[k], timed(argv, repeats=1))
    return best["long"], best["short"]


def training_pass(model_name: str) -> None:
    """One pass of training over the same 4,600 poses: the windowed form (every window, batch 100) and
    the stream form (one sequence, chunks of TrainSettings.chunk): poses trained on per second."""
    import torch

    from model.dataset import TrajectoryPair
    from model.networks import build
    from model.settings import TrainSettings
    from model.stream import stream_arrays
    from model.windowed import windows_of
    from model.windows import Normaliser

    slam = drive(POSES)
    pair = TrajectoryPair("bench", np.arange(POSES) / 30.0, slam, slam + 0.01, {})
    settings = TrainSettings(encoding="increments")
    x, y = windows_of([pair], settings)
    norm = Normaliser.fit(x, y, "increments")
    torch.manual_seed(0)
    model = build("stacked", 30)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    xt, yt = torch.as_tensor(norm.forward(x), dtype=torch.float32), torch.as_tensor(norm.forward_target(y), dtype=torch.float32)
    start = time.perf_counter()
    for k in range(0, len(xt), 100):
        opt.zero_grad()
        torch.nn.functional.l1_loss(model(xt[k:k + 100]), yt[k:k + 100]).backward()
        opt.step()
    windowed = time.perf_counter() - start
    inputs, targets = stream_arrays(pair, settings)
    xs = torch.as_tensor(norm.forward(inputs)[None], dtype=torch.float32)
    ys = torch.as_tensor(norm.forward_target(targets)[None], dtype=torch.float32)
    start = time.perf_counter()
    state = None
    for c in range(0, POSES, settings.chunk):
        opt.zero_grad()
        out, state = model.stream(xs[:, c:c + settings.chunk], state)
        state = [(h.detach(), s.detach()) for h, s in state]
        torch.nn.functional.l1_loss(out, ys[:, c:c + settings.chunk]).backward()
        opt.step()
    stream = time.perf_counter() - start
    print(f"training, one pass over {POSES:,} poses ({torch.get_num_threads()} threads): windowed {windowed:.2f} s "
          f"({len(xt):,} windows of 30, batch 100), stream {stream:.2f} s (chunks of {settings.chunk}): "
          f"{windowed / stream:.1f} x less "
          "time per pass in the stream form")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", default="paper-room", help="shipped name or checkpoint (default paper-room)")
    parser.add_argument("--windowed", help="a windowed checkpoint to time the same way, for comparison")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        for name in [args.model, *([args.windowed] if args.windowed else [])]:
            t_long, t_short = command_cost(name, Path(tmp))
            print(f"slamscope correct --model {name}: {POSES:,} poses {t_long:.2f} s, 60 poses {t_short:.2f} s: "
                  f"{t_long - t_short:.2f} s beyond start-up (goal <= 1 s, float32); best of 5, interleaved")
    training_pass(args.model)


if __name__ == "__main__":
    main()
