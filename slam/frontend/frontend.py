"""The front-end pass: detect, segment and observe every frame (`run_frontend`), cached per sequence
and settings (and the detections on their own, per detector, so that a change of segmentation never
runs the detector again). Its records are what the back-end associates and solves."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Iterator
from contextlib import ExitStack, closing
from dataclasses import asdict
from pathlib import Path

import numpy as np

from slam.core.geometry import compose, matrix_to_quat
from slam.core.progress import SILENT, Progress
from slam.core.sequence import Frame, Sequence
from slam.core.types import Cluster, Detection, FrameRecord, FrontEnd, Observation
from slam.frontend.detect import Detector
from slam.frontend.segment import ObservationSettings, Segmenter, Unclustered, observe, plausible_range
from slam.frontend.visual_odometry import RgbdOdometry
from slam.io.outputs import atomic_write_text
from slam.io.prefetch import frames_ahead
from slam.io.records import load_records, save_records

# 5: clusters' true objects, the ground fitted, why a detection has no observation (4), and every float of
# the cache kept exactly (a cached front-end solves exactly as a fresh one).
FRONTEND_VERSION = 5


def frontend_key(sequence: Sequence, settings: dict) -> str:
    blob = json.dumps({"version": FRONTEND_VERSION, "sequence": sequence.fingerprint(), **settings}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def frontend_settings(detector: dict, segmenter: Segmenter, observation: ObservationSettings) -> dict:
    """What a front-end pass depends on besides the sequence (and visual odometry's settings, where it
    runs), the detector's settings given as its settings_dict: what the pass's cache key is made of."""
    return {"detector": detector, "segmenter": segmenter.settings_dict(), "observation": asdict(observation)}


def detections_file(sequence: Sequence, detector: Detector, cache_dir: Path) -> Path:
    """Where the detector's detections on the sequence are cached (keyed by the detector and its
    settings, so a change of segmentation settings never runs YOLO again)."""
    key = hashlib.sha256(json.dumps({"sequence": sequence.fingerprint(), **detector.settings_dict(), "version": 2},
                                    sort_keys=True).encode()).hexdigest()[:20]  # 2: the scores kept exactly
    return cache_dir / f"detections-{key}.jsonl"


def observations_of(detections: list[Detection], clusters: list[Cluster | None],
                    settings: ObservationSettings) -> tuple[list[Observation], dict[int, str]]:
    """A frame's observations, one per cluster, and why a cluster was not observed: a cluster at a range
    no camera measures (bad depth) is kept in the record and not observed."""
    observations, misses = [], {}
    for k, c in enumerate(clusters):
        if c is None:
            continue
        o = observe(c, k, detections[k].label, settings)
        if plausible_range(o, settings):
            observations.append(o)
        else:
            misses[k] = (f"its cluster is at {o.range:.2f} m, a range no camera measures "
                         f"({settings.min_range:g}-{settings.max_range:g} m)")
    return observations, misses


def segmented(segmenter: Segmenter, depth: np.ndarray, detections: list[Detection], observation: ObservationSettings,
              instances: np.ndarray | None = None) -> tuple[list[Cluster | None], list[Observation], dict[int, str]]:
    """A frame's clusters (None where there is none), observations, and why each detection without an
    observation has none."""
    found = segmenter.segment_frame(depth, detections, instances)
    clusters = [c if isinstance(c, Cluster) else None for c in found]
    observations, misses = observations_of(detections, clusters, observation)
    misses |= {k: c.reason for k, c in enumerate(found) if isinstance(c, Unclustered)}
    return clusters, observations, misses


def run_frontend(sequence: Sequence, detector: Detector, segmenter: Segmenter, observation: ObservationSettings,
                 cache_dir: Path | None = None, progress: Progress = SILENT) -> FrontEnd:
    """Detect, segment and observe every frame, or load the cached result of an identical pass;
    `progress` hears the step "front-end" as it goes (the app's page shows it while it prepares)."""
    frontend_pass = FrontEndPass(sequence, detector, segmenter, observation, cache_dir)
    cached = frontend_pass.cached()
    if cached is not None:
        return cached
    records: list[FrameRecord] = []
    with progress.step("front-end", len(sequence)) as advance:
        for _, record in frontend_pass.records():
            records.append(record)
            advance()
    return frontend_pass.saved(records)


class FrontEndPass:
    """`run_frontend` in its parts, for a caller that takes the records as they come (the app's start,
    which steps the frames made so far): the cached pass (`cached`), the records frame by frame
    (`records`), and the pass kept in the cache (`saved`)."""

    def __init__(self, sequence: Sequence, detector: Detector, segmenter: Segmenter, observation: ObservationSettings,
                 cache_dir: Path | None = None) -> None:
        self.sequence, self.detector, self.segmenter, self.observation = sequence, detector, segmenter, observation
        self.cache_dir = cache_dir
        self.settings = frontend_settings(detector.settings_dict(), segmenter, observation)
        self.vo = None
        if sequence.odometry is None:
            # No wheel odometry (TUM folders have none): visual odometry, never the ground truth.
            self.vo = RgbdOdometry(sequence.camera)
            self.settings["visual_odometry"] = self.vo.settings_dict()
        self._detections: dict[int, list[Detection]] | None = None  # read from the cache on first use
        self._known: set[int] = set()

    @property
    def detections(self) -> dict[int, list[Detection]]:
        """Each frame's detections so far (the cached ones first)."""
        if self._detections is None:
            det_file = detections_file(self.sequence, self.detector, self.cache_dir) if self.cache_dir else None
            self._detections = load_detections(det_file) if det_file is not None and det_file.exists() else {}
            self._known = set(self._detections)
        return self._detections

    @property
    def is_cached(self) -> bool:
        """Whether an identical pass is in the cache (`cached` reads it)."""
        folder = self._folder(self.sequence)
        return folder is not None and (folder / "frames.jsonl").exists()

    def _folder(self, sequence: Sequence) -> Path | None:
        return self.cache_dir / f"frontend-{frontend_key(sequence, self.settings)}" if self.cache_dir else None

    def cached(self) -> FrontEnd | None:
        """The cached result of an identical pass, if there is one (and it reads)."""
        folder = self._folder(self.sequence)
        if folder is not None and (folder / "frames.jsonl").exists():
            try:
                return FrontEnd(load_records(folder), self.settings, frontend_key(self.sequence, self.settings))
            except (OSError, ValueError, KeyError):
                pass  # a damaged cache is recomputed
        return None

    def records(self, frames: Iterable[Frame] | None = None) -> Iterator[tuple[Frame, FrameRecord]]:
        """Each frame with its record, in order: of `frames` (frame 0 first, as they come), by default every
        frame of the sequence, decoded ahead on other threads."""
        cached, vo = self.detections, self.vo
        truth = self.sequence.world is not None  # a simulated sequence: its instance images say each cluster's true object

        def images(i: int) -> tuple[str, ...]:
            # Decoded ahead: depth always, the detector's own images only where its detections are not
            # cached, colour for visual odometry.
            return ("depth", *(self.detector.reads if i not in cached else ()), *(("rgb",) if vo is not None else ()),
                    *(("instances",) if truth else ()))

        pose = np.zeros(3)
        with ExitStack() as stack:
            given = stack.enter_context(closing(frames_ahead(self.sequence, images))) if frames is None else frames
            for frame in given:
                if frame.index not in cached:
                    cached[frame.index] = self.detector.detect(frame)
                record, pose = _frame_record(self.sequence, frame, cached[frame.index], self.segmenter,
                                             self.observation, vo, pose)
                yield frame, record

    def saved(self, records: list[FrameRecord], sequence: Sequence | None = None) -> FrontEnd:
        """The pass's records as a FrontEnd, kept in the cache (its detections too) under the key of
        `sequence` (default: the one it went over; the same frames where they have moved since)."""
        sequence = sequence or self.sequence
        if self.cache_dir is not None and set(self.detections) != self._known:
            save_detections(self.detections, detections_file(sequence, self.detector, self.cache_dir))
        folder = self._folder(sequence)
        if folder is not None:
            save_records(records, folder, exact=True)
        return FrontEnd(records, self.settings, frontend_key(sequence, self.settings))


def _frame_record(sequence: Sequence, frame: Frame, detections: list[Detection], segmenter: Segmenter,
                  observation: ObservationSettings, vo: RgbdOdometry | None,
                  pose: np.ndarray) -> tuple[FrameRecord, np.ndarray]:
    """One frame's record (its detections segmented and observed), and the visual odometry's pose after it
    (`pose` moved by the frame's step; unused with wheel odometry)."""
    i, depth = frame.index, frame.depth()
    failure, camera_pose = None, None
    if vo is not None:
        step = vo.step(frame.rgb(), depth)
        pose, failure = compose(pose, step.delta)[0], step.failure
        camera_pose = np.concatenate([vo.camera_pose[:3, 3], matrix_to_quat(vo.camera_pose[:3, :3])])
    clusters, observations, misses = segmented(segmenter, depth, detections, observation, frame.instances())
    odo = pose.copy() if sequence.odometry is None else sequence.odometry[i].copy()
    gt = sequence.ground_truth
    record = FrameRecord(i, frame.stamp, odo, detections, clusters, observations,
                         ground_truth=None if gt is None or np.isnan(gt[i]).any() else gt[i].copy(),
                         odometry_failure=failure, camera_pose=camera_pose, misses=misses)
    return record, pose


def load_detections(path: Path) -> dict[int, list[Detection]]:
    try:
        out = {}
        with open(path) as f:
            for line in f:
                d = json.loads(line)
                out[int(d["frame"])] = [Detection.from_dict(x) for x in d["detections"]]
        return out
    except (OSError, ValueError, KeyError):
        return {}  # a damaged cache is recomputed


def save_detections(detections: dict[int, list[Detection]], path: Path) -> None:
    lines = [json.dumps({"frame": i, "detections": [d.as_dict(exact=True) for d in ds]}) for i, ds in sorted(detections.items())]
    atomic_write_text(path, "\n".join(lines) + "\n")


