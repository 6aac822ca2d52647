"""Live front-end changes (the app's cluster tolerance, and on simulated sequences the simulated
detector's miss rate and box jitter): the front-end re-run from what those values do not change,
kept per frame, instead of decoding and segmenting every frame again.

One pass over the sequence (`LiveFrontEnd.prepare`, its PNGs decoded ahead on other threads) keeps,
per frame: the simulated detector's visible parts (before its misses and jitter), the depth in a
window around each of them (MARGIN pixels wider, so that a jittered box still lies inside) and around
each false positive, and each box's points (`BoxPoints`: what the cluster tolerance does not change).
A re-run replays the detector, takes each box's points from those kept or reads them from its window,
decoding a frame again only for a box outside every window (a false positive that a new miss rate
moved, a box jittered far: its windows are then widened for the new jitter), and clusters them, here
and in a helper process (open3d holds the GIL while it clusters), but for the boxes the previous
re-run clustered at the same segmentation settings (a new miss rate keeps most boxes). Its records
are those of a fresh `run_frontend` at the new settings (tests/test_live.py).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import threading
import time
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor, ThreadPoolExecutor
from contextlib import closing
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from slam.core.progress import SILENT, Progress
from slam.core.sequence import Frame, Sequence
from slam.core.types import Cluster, Detection, FrameRecord, FrontEnd
from slam.frontend.detect import Detector, SimulatedDetector, VisiblePart
from slam.frontend.frontend import detections_file, frontend_key, frontend_settings, observations_of, save_detections
from slam.frontend.segment import AT_THE_EDGE, LEVEL, BoxPoints, EuclideanClusterSegmenter, Ground, Unclustered, cluster_labels
from slam.io.prefetch import frames_ahead
from slam.io.records import load_records, save_records
from slam.pipeline import RunSettings, detector_name, make_detector, make_segmenter

Box = tuple[int, int, int, int]
MARGIN = 12  # pixels of depth kept around each visible part: 4 sigma of the default 3 px box jitter
# Settings a front-end needs besides its stages' (how the sequence is read, which detector).
READING = ("detector_name", "yolo", "classes", "camera_file", "topics", "depth_scale", "restamp")
HELPER_ENV = "SLAMSCOPE_LIVE_HELPER"  # "0": re-runs cluster in this process only
_helper: ProcessPoolExecutor | None = None
_helper_lock = threading.Lock()


def helper() -> ProcessPoolExecutor | None:
    """The one process (per slamscope process) that clusters beside this one during re-runs, started on
    first use (spawned, not forked: the app has threads of its own); None on a single core or with
    SLAMSCOPE_LIVE_HELPER=0."""
    global _helper
    if (os.cpu_count() or 1) < 2 or os.environ.get(HELPER_ENV, "1") == "0":
        return None
    with _helper_lock:
        if _helper is None:
            _helper = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"), initializer=_ends_with,
                                          initargs=(os.getpid(),))
        return _helper


def _ends_with(parent: int) -> None:
    """The helper's initializer: a thread that ends the helper once the process that started it is gone. A
    SIGKILL of the app gives the app no way to say so, and the helper (some 260 MB) outlived it, holding
    its terminal's pipes."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(0)

    threading.Thread(target=watch, daemon=True, name="parent-watch").start()


@dataclass
class DepthWindows:
    """A frame's depth in rectangles (x0, y0, x1, y1) around boxes; kept in the depth PNG's integer
    units where these give back exactly the metres the frame had (TUM folders: half the memory), else
    as the metres themselves."""

    rects: list[Box]
    pixels: list[np.ndarray]
    scale: float | None  # the units' count per metre; None: the pixels are float32 metres
    ids: list[np.ndarray] | None = None  # the true object ids in each rectangle (simulated sequences)

    @classmethod
    def around(cls, depth: np.ndarray, boxes: list[Box], margin: int, scale: float | None,
               instances: np.ndarray | None = None) -> DepthWindows:
        h, w = depth.shape
        rects = sorted({(max(0, x0 - margin), max(0, y0 - margin), min(w, x1 + margin), min(h, y1 + margin))
                        for x0, y0, x1, y1 in boxes})
        crops = [depth[y0:y1, x0:x1] for x0, y0, x1, y1 in rects]
        ids = None if instances is None else [instances[y0:y1, x0:x1].copy() for x0, y0, x1, y1 in rects]
        if scale is not None:
            units = [np.rint(c.astype(np.float64) * scale) for c in crops]
            if all(u.size == 0 or (u.min() >= 0 and u.max() <= np.iinfo(np.uint16).max) for u in units):
                units = [u.astype(np.uint16) for u in units]
                # Exactly as decode_depth_png makes metres of them, or not at all.
                if all(np.array_equal(u.astype(np.float32) / scale, c) for u, c in zip(units, crops, strict=True)):
                    return cls(rects, units, scale, ids)
        return cls(rects, [c.copy() for c in crops], None, ids)

    def holds(self, box: Box) -> bool:
        return self._window(box) is not None

    def depth(self, box: Box) -> tuple[np.ndarray, np.ndarray | None]:
        """The depth (float32 metres) inside `box`, which a window holds, and its true object ids (or None)."""
        k = self._window(box)
        assert k is not None, box
        (wx0, wy0, _, _), (x0, y0, x1, y1) = self.rects[k], box
        crop = self.pixels[k][y0 - wy0:y1 - wy0, x0 - wx0:x1 - wx0]
        ids = None if self.ids is None else self.ids[k][y0 - wy0:y1 - wy0, x0 - wx0:x1 - wx0]
        return (crop if self.scale is None else crop.astype(np.float32) / self.scale), ids

    @property
    def nbytes(self) -> int:
        return sum(p.nbytes for p in self.pixels) + sum(i.nbytes for i in self.ids or [])

    def _window(self, box: Box) -> int | None:
        x0, y0, x1, y1 = box
        for k, (wx0, wy0, wx1, wy1) in enumerate(self.rects):
            if wx0 <= x0 and wy0 <= y0 and x1 <= wx1 and y1 <= wy1:
                return k
        return None


@dataclass
class FrameInputs:
    """What one frame's front-end re-runs from."""

    shape: tuple[int, int]  # the image's rows and columns
    visible: list[VisiblePart] | None  # the simulated detector's (None: a detector without live settings)
    windows: DepthWindows | None  # depth around the boxes a re-run may make (None: its boxes never change)
    points: dict[Box, BoxPoints | Unclustered]  # each box's points (or why none), for the boxes of the latest pass
    ground: Ground = LEVEL  # the frame's floor (EuclideanClusterSegmenter.ground)
    clusters: dict[Box, Cluster | Unclustered] = field(default_factory=dict)  # each box's cluster in the latest re-run


def frame_inputs(sequence: Sequence, segmenter: EuclideanClusterSegmenter, frame: Frame, detections: list[Detection],
                 detector: Detector | None) -> FrameInputs:
    """What one frame's front-end re-runs from (see the module's docstring), its detections those of the
    pass; `detector`: the simulated detector at the pass's settings, on a simulated sequence."""
    depth, instances = frame.depth(), frame.instances()
    visible, windows = None, None
    if isinstance(detector, SimulatedDetector):
        visible = detector.visible(instances)
        windows = LiveFrontEnd._windows(depth, visible, detections, MARGIN, sequence.depth_scale, instances)
    ground = segmenter.ground(depth) if detections else LEVEL
    points = {d.box: segmenter.box_points(depth, d, ground=ground, instances=instances) for d in detections}
    return FrameInputs(depth.shape, visible, windows, points, ground)


class LiveFrontEnd:
    """Front-ends of one sequence at other live values, made from a prepared pass (see the module's
    docstring). Thread-safe: `prepare` may run on a thread of its own while `rerun` waits for it."""

    def __init__(self, sequence: Sequence, settings: RunSettings, frontend: FrontEnd, cache_dir: Path | None = None) -> None:
        self.sequence, self.settings, self.base, self.cache_dir = sequence, settings, frontend, cache_dir
        self.simulated = detector_name(sequence, settings) == "simulated"
        self.segmenter = make_segmenter(sequence, settings)
        self.inputs: list[FrameInputs] | None = None
        self._clustered_with: dict | None = None  # the segmentation settings of FrameInputs.clusters
        self.progress: Progress = SILENT  # who hears how far the work is (the latest caller)
        self._lock = threading.Lock()
        self._reported: tuple[str, int] | None = None
        # Front-ends made here go to the cache (as run_frontend's do) on a thread of their own, after the change.
        self._writer = ThreadPoolExecutor(1, thread_name_prefix="frontend-cache")

    def covers(self, settings: RunSettings) -> bool:
        """Whether the front-end at `settings` can be made from what is kept: the sequence read alike,
        the same detector, and only what BoxPoints and the visible parts do not depend on changed."""
        a, b = self.settings, settings
        if any(getattr(a, k) != getattr(b, k) for k in READING):
            return False
        if any(getattr(a.segmentation, k) != getattr(b.segmentation, k) for k in EuclideanClusterSegmenter.BOX_POINTS_SETTINGS):
            return False
        if self.simulated:
            return all(getattr(a.detector, k) == getattr(b.detector, k) for k in SimulatedDetector.VISIBLE_SETTINGS)
        return a.detector == b.detector

    def prepare(self, progress: Progress | None = None) -> None:
        """The one pass over the sequence that keeps each frame's inputs; at once when done before."""
        if progress is not None:
            self.progress = progress
        with self._lock:
            if self.inputs is not None:
                return
            pool = helper()
            if pool is not None:  # started now, so that its imports are done before the first re-run
                pool.submit(cluster_labels, [], 0.1)
            detector = make_detector(self.sequence, self.settings) if self.simulated else None
            records, inputs = self.base.records, []
            images = ("depth", "instances") if self.simulated else ("depth",)
            with closing(frames_ahead(self.sequence, lambda _: images)) as frames:
                for i, frame in enumerate(frames):
                    inputs.append(frame_inputs(self.sequence, self.segmenter, frame, records[i].detections, detector))
                    self._report("reading the frames", (i + 1) / len(records))
            self.inputs = inputs

    def adopt(self, inputs: list[FrameInputs]) -> None:
        """The pass made elsewhere, frame by frame (frame_inputs: the app's start keeps them as it makes the
        front-end), taken as this one's."""
        assert len(inputs) == len(self.base.records), "one FrameInputs per frame"
        with self._lock:
            self.inputs = inputs

    def rerun(self, settings: RunSettings, progress: Progress | None = None) -> FrontEnd:
        """The front-end at `settings` (which `covers` must accept): from the cache where an identical
        pass was saved, else made from the kept inputs (prepared first, if not yet)."""
        assert self.covers(settings), "a front-end change outside what LiveFrontEnd keeps"
        # The latest caller hears how far it is, the pass included if another thread is making it.
        self.progress, self._reported = progress or SILENT, None
        self.prepare()
        with self._lock:
            return self._rerun(settings)

    def saved(self) -> None:
        """Wait until the front-ends made so far are in the cache."""
        self._writer.submit(lambda: None).result()

    @property
    def nbytes(self) -> int:
        """Memory the kept inputs take (depth windows and box points)."""
        total = 0
        for inp in self.inputs or []:
            total += inp.windows.nbytes if inp.windows else 0
            total += sum(p.points.nbytes + p.u.nbytes + p.v.nbytes + (0 if p.instances is None else p.instances.nbytes)
                         for p in inp.points.values() if isinstance(p, BoxPoints))
        return total

    # -- inside ---------------------------------------------------------------------------------
    def _rerun(self, settings: RunSettings) -> FrontEnd:
        detector = make_detector(self.sequence, settings) if self.simulated else None
        segmenter = make_segmenter(self.sequence, settings)
        inputs, records = self.inputs, self.base.records
        assert inputs is not None
        # Another detector has no live settings: its detections are the base front-end's.
        detector_settings = self.base.settings["detector"] if detector is None else detector.settings_dict()
        fe_settings = {**self.base.settings, **frontend_settings(detector_settings, segmenter, settings.observation)}
        key = frontend_key(self.sequence, fe_settings)
        folder = self.cache_dir / f"frontend-{key}" if self.cache_dir is not None else None
        if folder is not None and (folder / "frames.jsonl").exists():
            try:
                return FrontEnd(load_records(folder), fe_settings, key)
            except (OSError, ValueError, KeyError):
                pass  # a damaged cache is made again
        new_detections = isinstance(detector, SimulatedDetector) and fe_settings["detector"] != self.base.settings["detector"]
        if isinstance(detector, SimulatedDetector) and new_detections:
            detections = [detector.detect_visible(inp.visible or [], i, inp.shape) for i, inp in enumerate(inputs)]
        else:
            detections = [r.detections for r in records]
        points = self._gathered(segmenter, inputs, detections, settings.detector.box_jitter)
        # A box clustered at these segmentation settings before (a new miss rate keeps most boxes) is not
        # clustered again; the others are, here and in the helper process.
        same = asdict(settings.segmentation) == self._clustered_with
        jobs = [(i, box, p) for i, (inp, mine) in enumerate(zip(inputs, points, strict=True)) for box, p in mine.items()
                if isinstance(p, BoxPoints) and not (same and box in inp.clusters)]
        labels = self._labels([p.points for _, _, p in jobs], settings.segmentation.cluster_tolerance)
        found = {(i, box): k for k, (i, box, _) in enumerate(jobs)}
        out: list[FrameRecord] = []
        for i, (inp, dets) in enumerate(zip(inputs, detections, strict=True)):
            kept: dict[Box, Cluster | Unclustered] = {}
            for d in dets:
                if d.box not in kept:
                    box_points = points[i][d.box]
                    kept[d.box] = (box_points if isinstance(box_points, Unclustered)
                                   else inp.clusters[d.box] if (i, d.box) not in found
                                   else segmenter.cluster(box_points, d, labels[found[i, d.box]]))
            inp.points, inp.clusters = points[i], kept
            found_here = [kept[d.box] for d in dets]
            clusters = [c if isinstance(c, Cluster) else None for c in found_here]
            observations, misses = observations_of(dets, clusters, settings.observation)
            misses |= {k: c.reason for k, c in enumerate(found_here) if isinstance(c, Unclustered)}
            out.append(replace(records[i], detections=dets, clusters=clusters, observations=observations, misses=misses))
        self._clustered_with = asdict(settings.segmentation)
        frontend = FrontEnd(out, fe_settings, key)
        if folder is not None:
            self._writer.submit(self._save, frontend, folder, detector if new_detections else None, detections)
        return frontend

    def _gathered(self, segmenter: EuclideanClusterSegmenter, inputs: list[FrameInputs], detections: list[list[Detection]],
                  box_jitter: float) -> list[dict[Box, BoxPoints | Unclustered]]:
        """Each frame's points by box: kept, read from a depth window, or from the frame decoded again;
        the windows of a frame decoded again are widened for this jitter."""
        # Frames with a box whose points are neither kept nor in a window are decoded again.
        again = [i for i, (inp, dets) in enumerate(zip(inputs, detections, strict=True))
                 if any(d.box not in inp.points and segmenter.observable(d) and not (inp.windows and inp.windows.holds(d.box))
                        for d in dets)]
        margin = max(MARGIN, math.ceil(4 * box_jitter))
        scale = self.sequence.depth_scale
        points: list[dict[Box, BoxPoints | Unclustered]] = []
        images = ("depth", "instances") if self.simulated else ("depth",)
        with closing(frames_ahead(self.sequence, lambda _: images, again)) as decoded:
            redo = set(again)
            for i, (inp, dets) in enumerate(zip(inputs, detections, strict=True)):
                frame = next(decoded) if i in redo else None
                depth, instances = (None, None) if frame is None else (frame.depth(), frame.instances())
                mine: dict[Box, BoxPoints | Unclustered] = {}
                for d in dets:
                    if d.box not in mine:
                        mine[d.box] = self._points(segmenter, inp, d, depth, instances)
                points.append(mine)
                if depth is not None and inp.visible is not None:  # widened for this jitter
                    inp.windows = self._windows(depth, inp.visible, dets, margin, scale, instances)
        return points

    def _labels(self, clouds: list[np.ndarray], tolerance: float) -> list[np.ndarray]:
        """cluster_labels of every cloud: clustering is most of a re-run, and open3d holds the GIL while
        it clusters, so a helper process takes chunks from the back of the list while this one works
        from the front (whichever is quicker takes more); the labels do not depend on who made them."""
        out: list[np.ndarray | None] = [None] * len(clouds)
        total = sum(len(c) for c in clouds)
        if not total:  # every box kept its cluster
            self._report("re-segmenting", 1.0)
            return out  # type: ignore[return-value]
        chunks, chunk, size = deque(), [], 0
        for k, c in enumerate(clouds):  # ~2 % of the points a chunk
            chunk.append(k)
            size += len(c)
            if size >= total / 50:
                chunks.append(chunk)
                chunk, size = [], 0
        if chunk:
            chunks.append(chunk)
        pool = helper()
        away: deque[tuple[list[int], Future]] = deque()
        done = 0

        def put(chunk: list[int], labels: list[np.ndarray]) -> None:
            nonlocal done
            for k, lab in zip(chunk, labels, strict=True):
                out[k] = lab
                done += len(clouds[k])
            self._report("re-segmenting", done / total)

        while chunks or away:
            while pool is not None and chunks and len(away) < 2:
                chunk = chunks.pop()
                away.append((chunk, pool.submit(cluster_labels, [clouds[k] for k in chunk], tolerance)))
            if chunks:
                chunk = chunks.popleft()
                put(chunk, cluster_labels([clouds[k] for k in chunk], tolerance))
            while away and (away[0][1].done() or not chunks):  # (nothing left here: wait for the helper)
                chunk, future = away.popleft()
                try:
                    labels = future.result()
                except Exception:  # a helper that died: its chunks are made here, and it is not asked again
                    pool = None
                    labels = cluster_labels([clouds[k] for k in chunk], tolerance)
                put(chunk, labels)
        return out  # type: ignore[return-value]

    def _points(self, segmenter: EuclideanClusterSegmenter, inp: FrameInputs, d: Detection,
                depth: np.ndarray | None, instances: np.ndarray | None) -> BoxPoints | Unclustered:
        if d.box in inp.points:
            return inp.points[d.box]
        if not segmenter.observable(d):
            return AT_THE_EDGE
        if inp.windows is not None and inp.windows.holds(d.box):
            window, ids = inp.windows.depth(d.box)
            return segmenter.box_points(window, d, (d.box[0], d.box[1]), inp.ground, ids)
        assert depth is not None, d.box
        return segmenter.box_points(depth, d, ground=inp.ground, instances=instances)

    @staticmethod
    def _windows(depth: np.ndarray, visible: list[VisiblePart], detections: list[Detection], margin: int,
                 scale: float | None, instances: np.ndarray | None) -> DepthWindows:
        # Around each visible part (its jittered boxes), and each false positive (not a visible part's box).
        boxes = [p.box for p in visible] + [d.box for d in detections if d.instance < 0]
        return DepthWindows.around(depth, boxes, margin, scale, instances)

    def _save(self, frontend: FrontEnd, folder: Path, detector: SimulatedDetector | None,
              detections: list[list[Detection]]) -> None:
        # A cache that cannot be written costs a later start its speed, not this change its result.
        try:
            save_records(frontend.records, folder, exact=True)
            if detector is not None and self.cache_dir is not None:
                path = detections_file(self.sequence, detector, self.cache_dir)
                if not path.exists():
                    save_detections(dict(enumerate(detections)), path)
        except OSError:
            pass

    def _report(self, what: str, share: float) -> None:
        # Every 5 %: often enough to watch, seldom enough not to flood a page.
        step = (what, int(share * 20))
        if step != self._reported or share >= 1:
            self._reported = step
            self.progress.report(what, share)
