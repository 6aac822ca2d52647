"""The real detector: YOLOv3-tiny (COCO, 80 classes) through OpenCV's DNN module (Darknet reader,
which OpenCV 5 removed: opencv-python-headless is pinned below 5)."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from slam.core.errors import InputError
from slam.core.sequence import Frame
from slam.core.types import Detection
from slam.frontend.weights import FILES, check_weights


@dataclass
class YoloSettings:
    input_size: int = 416  # pixels, a multiple of 32
    confidence: float = 0.25
    nms: float = 0.45


def read_classes(path: Path) -> list[str]:
    try:
        names = [line.strip() for line in Path(path).read_text().splitlines() if line.strip()]
    except FileNotFoundError:
        raise InputError(f"{path}: class names file not found") from None
    if not names:
        raise InputError(f"{path}: expected one class name a line")
    return names


class YoloDetector:
    """YOLO through OpenCV's DNN module: YOLOv3-tiny (Darknet, the default), or a YOLOv5 / YOLOv8
    ONNX export (`from_onnx`), whose output rows are (cx, cy, w, h, [objectness], class scores...)."""

    reads = ("rgb",)

    def __init__(self, folder: Path, settings: YoloSettings | None = None) -> None:
        weights, cfg, names = (folder / f for f in FILES)
        for f in (weights, cfg, names):
            if not f.exists():
                raise InputError(f"{f}: not found; run 'slamscope fetch-weights'")
        check_weights(weights)
        self._setup(cv2.dnn.readNetFromDarknet(str(cfg), str(weights)), read_classes(names), settings, "yolov3-tiny", "darknet")

    @classmethod
    def from_onnx(cls, path: Path, classes: str | Path | None, settings: YoloSettings | None = None) -> YoloDetector:
        if classes is None:
            raise InputError(f"{path}: an ONNX detector needs its class list (--classes FILE, one name a line)")
        if not Path(path).exists():
            raise InputError(f"{path}: ONNX model not found")
        try:
            net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as e:
            raise InputError(f"{path}: OpenCV cannot read this ONNX model ({str(e).strip().splitlines()[-1]})") from None
        self = cls.__new__(cls)
        self._setup(net, read_classes(Path(classes)), settings or YoloSettings(input_size=640), f"onnx:{Path(path).name}",
                    "onnx")
        return self

    def _setup(self, net: cv2.dnn.Net, classes: list[str], settings: YoloSettings | None, name: str, kind: str) -> None:
        self.net, self.classes, self.name, self.kind = net, classes, name, kind
        self.settings = settings or YoloSettings()
        self.outputs = self.net.getUnconnectedOutLayersNames()

    def settings_dict(self) -> dict:
        return {"name": self.name, **asdict(self.settings)}

    def _rows(self, outputs: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, float]:
        """Boxes (cx, cy, w, h) and class scores from the network's outputs, and the box scale
        (Darknet gives fractions of the image; ONNX exports give input pixels)."""
        n = len(self.classes)
        if self.kind == "darknet":
            rows = np.concatenate([o.reshape(-1, o.shape[-1]) for o in outputs])
            return rows[:, :4], rows[:, 5:], 1.0
        out = outputs[0].reshape(outputs[0].shape[-2:]) if outputs[0].ndim == 3 else outputs[0]
        if out.shape[0] in (n + 4, n + 5) and out.shape[1] not in (n + 4, n + 5):
            out = out.T  # YOLOv8: (4 + classes, boxes)
        if out.shape[1] == n + 5:  # YOLOv5: objectness times class probability
            return out[:, :4], out[:, 5:] * out[:, 4:5], 1.0 / self.settings.input_size
        if out.shape[1] == n + 4:
            return out[:, :4], out[:, 4:], 1.0 / self.settings.input_size
        raise InputError(f"{self.name}: output of shape {outputs[0].shape} does not fit {n} classes "
                         "(expected YOLOv5 (N, 5 + classes) or YOLOv8 (4 + classes, N))")

    def detect_image(self, rgb: np.ndarray) -> list[Detection]:
        s = self.settings
        h, w = rgb.shape[:2]
        blob = cv2.dnn.blobFromImage(rgb, 1 / 255.0, (s.input_size, s.input_size), swapRB=False, crop=False)
        self.net.setInput(blob)
        xywh, scores, scale = self._rows(list(self.net.forward(self.outputs)))
        cls = scores.argmax(axis=1)
        conf = scores[np.arange(len(scores)), cls]
        keep = conf >= s.confidence
        xywh, cls, conf = xywh[keep] * scale, cls[keep], conf[keep]
        boxes = [[float((r[0] - r[2] / 2) * w), float((r[1] - r[3] / 2) * h), float(r[2] * w), float(r[3] * h)] for r in xywh]
        out = []
        for i in np.array(cv2.dnn.NMSBoxes(boxes, conf.tolist(), s.confidence, s.nms)).reshape(-1):
            x, y, bw, bh = boxes[i]
            x0, y0 = int(np.clip(round(x), 0, w - 1)), int(np.clip(round(y), 0, h - 1))
            x1, y1 = int(np.clip(round(x + bw), x0 + 1, w)), int(np.clip(round(y + bh), y0 + 1, h))
            out.append(Detection((x0, y0, x1, y1), self.classes[int(cls[i])], float(conf[i])))
        return out

    def detect(self, frame: Frame) -> list[Detection]:
        return self.detect_image(frame.rgb())
