"""Benchmark: YOLOv3-tiny (OpenCV DNN, CPU) frames per second at a few input sizes.

    .venv/bin/python bench/bench_yolo.py [IMAGE.png]

Without an image it renders a paper-room frame (speed does not depend on the content).
"""

from __future__ import annotations

import sys
import time

import cv2
import numpy as np

from slam.core.camera import SIMULATED
from slam.frontend.weights import fetch_weights
from slam.frontend.yolo import YoloDetector, YoloSettings
from slam.io.cache import default_cache_dir
from slam.sim.render import Renderer
from slam.sim.world import load_world


def main() -> None:
    if len(sys.argv) > 1:
        rgb = cv2.imread(sys.argv[1])[:, :, ::-1].copy()
    else:
        rgb = Renderer(load_world("paper-room"), SIMULATED).render(np.array([-3.0, -3.0, 0.3]), np.random.default_rng(0))[0]
    folder = fetch_weights(default_cache_dir())
    for size in (320, 416, 608):
        detector = YoloDetector(folder, YoloSettings(input_size=size))
        detector.detect_image(rgb)  # warm-up
        n = 20
        t = time.perf_counter()
        for _ in range(n):
            detector.detect_image(rgb)
        dt = (time.perf_counter() - t) / n
        print(f"YOLOv3-tiny at {size}x{size}: {dt * 1e3:.0f} ms a frame, {1 / dt:.1f} fps")


if __name__ == "__main__":
    main()
