"""Detectors: `Detector.detect(frame) -> [Detection]`.

SimulatedDetector reads a simulated sequence's instance ids and behaves like YOLO: the box
covers only the visible part of an object (so a half-hidden object gives a biased centroid,
the paper's main error source), with misses, box jitter, false positives and label confusion.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Protocol

import cv2
import numpy as np

from slam.core.errors import InputError
from slam.core.sequence import Frame
from slam.core.types import Detection


class Detector(Protocol):
    name: str
    reads: tuple[str, ...]  # the frame's images it decodes ("rgb", "instances"): a front-end pass decodes them ahead

    def detect(self, frame: Frame) -> list[Detection]: ...
    def settings_dict(self) -> dict: ...


@dataclass
class SimulatedDetectorSettings:
    miss_rate: float = 0.05  # probability that a visible object is not reported
    box_jitter: float = 3.0  # pixels, sigma of each box edge
    false_positive_rate: float = 0.02  # expected false boxes per frame
    label_confusion: float = 0.01  # probability of reporting another label
    min_pixels: int = 150  # smaller visible parts are not detected
    min_confidence: float = 0.25
    seed: int = 0


@dataclass(frozen=True)
class VisiblePart:
    """An object as a frame shows it: its id, its pixel count and the box of its visible part (x0, y0, x1, y1)."""

    id: int
    pixels: int
    box: tuple[int, int, int, int]


class SimulatedDetector:
    name = "simulated"
    reads = ("instances",)
    VISIBLE_SETTINGS = ("min_pixels",)  # what `visible` depends on; the rest is the noise `detect_visible` adds

    def __init__(self, labels: dict[int, str], settings: SimulatedDetectorSettings | None = None) -> None:
        self.labels = labels
        self.settings = settings or SimulatedDetectorSettings()
        self.label_names = sorted(set(labels.values()))
        # The last image `visible` read and what it found: a frame's pass and its live inputs ask for the
        # same (decoded once) image in turn. Replaced as one tuple, so a reader on another thread sees a pair.
        self._last_visible: tuple[np.ndarray, list[VisiblePart]] | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "_last_visible": None}  # a detector sent to a worker goes without the last image

    def settings_dict(self) -> dict:
        return {"name": self.name, **asdict(self.settings)}

    def detect(self, frame: Frame) -> list[Detection]:
        instances = frame.instances()
        if instances is None:
            raise InputError(f"{frame.source}: the simulated detector needs the instance ids of a simulated "
                             "sequence; use --detector yolo for real data")
        return self.detect_visible(self.visible(instances), frame.index, instances.shape)

    def visible(self, instances: np.ndarray) -> list[VisiblePart]:
        """The objects large enough to detect, in id order, each with its visible part's box: what
        the frame shows, before any of the detector's noise (which `detect_visible` adds)."""
        last = self._last_visible
        if last is not None and last[0] is instances:
            return list(last[1])
        # Counted by id, not sorted (np.unique): 1.0 ms a frame from 4.5 with OpenCV's histogram of the
        # 16-bit ids (float32 counts, exact up to 2^24 pixels).
        if instances.dtype == np.uint16 and instances.size < 1 << 24:
            top = int(instances.max()) + 1
            counts = cv2.calcHist([np.ascontiguousarray(instances)], [0], None, [top], [0, top]).ravel().astype(np.int64)
        else:
            counts = np.bincount(instances.reshape(-1))
        out = []
        for obj in np.flatnonzero(counts).tolist():
            count = int(counts[obj])
            if obj == 0 or count < self.settings.min_pixels or obj not in self.labels:
                continue
            mask = instances == obj
            rows = np.flatnonzero(mask.any(axis=1))
            cols = np.flatnonzero(mask[rows[0]:rows[-1] + 1].any(axis=0))  # only the rows it is on
            out.append(VisiblePart(obj, count, (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)))
        self._last_visible = (instances, out)
        return list(out)

    def detect_visible(self, visible: list[VisiblePart], index: int, shape: tuple[int, ...]) -> list[Detection]:
        """Frame `index`'s detections of its visible parts (image `shape`, rows and columns): misses,
        box jitter, label confusion, confidences and false positives, seeded per frame."""
        s = self.settings
        # Seeded per frame, so a frame's detections do not depend on which frames ran before.
        rng = np.random.default_rng([s.seed, 3, index])
        h, w = shape[:2]
        out: list[Detection] = []
        for part in visible:
            if rng.random() < s.miss_rate:
                continue
            # Edges rounded (half to even) and clipped to the image; min/max on Python numbers, as
            # np.clip would give, at a tenth of its cost (the app replays this for every frame).
            e0, e1, e2, e3 = (round(v) for v in np.array(part.box, float) + rng.normal(0.0, s.box_jitter, 4))
            x0, y0 = min(max(e0, 0), w - 1), min(max(e1, 0), h - 1)
            x1, y1 = min(max(e2, x0 + 1), w), min(max(e3, y0 + 1), h)
            label = self.labels[part.id]
            if rng.random() < s.label_confusion and len(self.label_names) > 1:
                label = str(rng.choice([n for n in self.label_names if n != label]))
            # Confidence grows with the visible area, as a real detector's tends to.
            score = float(min(max(0.5 + 0.5 * np.tanh(part.pixels / 3000.0) + rng.normal(0, 0.05), s.min_confidence), 0.99))
            out.append(Detection((x0, y0, x1, y1), label, score, part.id))
        for _ in range(rng.poisson(s.false_positive_rate)):
            bw, bh = int(rng.integers(20, 160)), int(rng.integers(20, 160))
            x0, y0 = int(rng.integers(0, w - bw)), int(rng.integers(0, h - bh))
            out.append(Detection((x0, y0, x0 + bw, y0 + bh), str(rng.choice(self.label_names)),
                                 float(rng.uniform(s.min_confidence, 0.6)), -1))
        return [d for d in out if d.score >= s.min_confidence]
