"""The real detector: YOLOv3-tiny (COCO, 80 classes) through OpenCV's DNN module (Darknet reader,
which OpenCV 5 removed: opencv-python-headless is pinned below 5)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from slam.errors import InputError
from slam.sources import Frame
from slam.types import Detection
from slam.weights import FILES, check_weights


@dataclass
class YoloSettings:
    input_size: int = 416  # pixels, a multiple of 32
    confidence: float = 0.25
    nms: float = 0.45


class YoloDetector:
    name = "yolov3-tiny"

    def __init__(self, folder: Path, settings: YoloSettings | None = None) -> None:
        self.settings = settings or YoloSettings()
        weights, cfg, names = (folder / f for f in FILES)
        for f in (weights, cfg, names):
            if not f.exists():
                raise InputError(f"{f}: not found; run 'slamscope fetch-weights'")
        check_weights(weights)
        self.net = cv2.dnn.readNetFromDarknet(str(cfg), str(weights))
        self.classes = [line.strip() for line in names.read_text().splitlines() if line.strip()]
        self.outputs = self.net.getUnconnectedOutLayersNames()

    def settings_dict(self) -> dict:
        return {"name": self.name, **asdict(self.settings)}

    def detect_image(self, rgb: np.ndarray) -> list[Detection]:
        s = self.settings
        h, w = rgb.shape[:2]
        blob = cv2.dnn.blobFromImage(rgb, 1 / 255.0, (s.input_size, s.input_size), swapRB=False, crop=False)
        self.net.setInput(blob)
        rows = np.concatenate([o.reshape(-1, o.shape[-1]) for o in self.net.forward(self.outputs)])
        scores = rows[:, 5:]
        cls = scores.argmax(axis=1)
        conf = scores[np.arange(len(rows)), cls]
        keep = conf >= s.confidence
        rows, cls, conf = rows[keep], cls[keep], conf[keep]
        boxes = [[float((r[0] - r[2] / 2) * w), float((r[1] - r[3] / 2) * h), float(r[2] * w), float(r[3] * h)] for r in rows]
        out = []
        for i in np.array(cv2.dnn.NMSBoxes(boxes, conf.tolist(), s.confidence, s.nms)).reshape(-1):
            x, y, bw, bh = boxes[i]
            x0, y0 = int(np.clip(round(x), 0, w - 1)), int(np.clip(round(y), 0, h - 1))
            x1, y1 = int(np.clip(round(x + bw), x0 + 1, w)), int(np.clip(round(y + bh), y0 + 1, h))
            out.append(Detection((x0, y0, x1, y1), self.classes[int(cls[i])], float(conf[i])))
        return out

    def detect(self, frame: Frame) -> list[Detection]:
        return self.detect_image(frame.rgb())
