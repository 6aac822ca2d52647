"""Benchmark: the paper's stacked LSTM on the CPU: poses corrected per second (batched windows;
goal: a 4,600-pose trajectory in under 1 s) and training throughput (windows per second, batch 100).

    .venv/bin/python bench/bench_model.py
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from model.correction import correct_poses
from model.dataset import TrajectoryPair
from model.networks import build
from model.settings import Trained, TrainSettings
from model.windowed import windows_of
from model.windows import Normaliser


def main() -> None:
    torch.manual_seed(0)
    t = np.linspace(0, 12 * np.pi, 4600)
    slam = np.column_stack([4 * np.cos(t), 3 * np.sin(t), np.angle(np.exp(1j * (t + np.pi / 2)))])
    settings = TrainSettings(encoding="absolute")  # the windowed form, as the paper
    x, y = windows_of([TrajectoryPair("bench", t, slam, slam, {})], settings)
    norm = Normaliser.fit(x, y, settings.encoding)
    model = build("stacked", settings.window)
    untrained = Trained(model, settings, norm, [], {})
    correct_poses(untrained, slam[:200])  # warm-up
    start = time.perf_counter()
    correct_poses(untrained, slam)
    dt = time.perf_counter() - start
    print(f"correct 4,600 poses: {dt:.2f} s ({4600 / dt:.0f} poses/s; goal < 1 s), threads {torch.get_num_threads()}")
    exact = correct_poses(untrained, slam)
    correct_poses(untrained, slam[:200], bf16=True)  # warm-up
    start = time.perf_counter()
    fast = correct_poses(untrained, slam, bf16=True)
    dt16 = time.perf_counter() - start
    diff = np.abs(fast[:, :2] - exact[:, :2]).max()
    print(f"  in bfloat16 (--bf16): {dt16:.2f} s ({4600 / dt16:.0f} poses/s), {dt / dt16:.2f} x faster in this run; "
          f"largest position difference from float32 {diff * 1000:.1f} mm (absolute encoding, untrained network)")
    xt = torch.as_tensor(norm.forward(x[:3000]), dtype=torch.float32)
    yt = torch.as_tensor(norm.forward(y[:3000]), dtype=torch.float32)
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-4)
    model.train()
    start = time.perf_counter()
    for k in range(0, len(xt), 100):
        optimiser.zero_grad()
        loss = nn.L1Loss()(model(xt[k:k + 100]), yt[k:k + 100])
        loss.backward()
        optimiser.step()
    dt = time.perf_counter() - start
    print(f"training: {len(xt) / dt:.0f} windows/s (batch 100, window 30)")


if __name__ == "__main__":
    main()
