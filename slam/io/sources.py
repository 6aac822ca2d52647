"""Data sources: `open_sequence(path)` gives a Sequence whatever the path holds.

TUM-format folders (what `slamscope simulate` writes, what the TUM RGB-D benchmark ships, and the
layout ORB-SLAM2 users make from their own cameras: rgb.txt, depth.txt and/or associations.txt,
any folder names the lists point to), `.tgz` archives (slam.tumarchive) and ROS bags
(slam.bagreader). Frames are read lazily, one at a time. What the readers share (frames, decoding,
camera files, stamped lists) is slam.reading, which imports none of them.
"""

from __future__ import annotations

import hashlib
import os
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Protocol

import numpy as np

from slam.bagreader import BagSequence
from slam.errors import InputError
from slam.fileio import read_json
from slam.pngcheck import check_png_file
from slam.reading import (
    ASSOCIATION_FILES,
    Frame,
    associated_file_lists,
    camera_for,
    decode_depth_png,
    decode_instances,
    decode_rgb,
    depth_scale_for,
    load_camera_file,
    reading_digest,
    recorded_poses,
)
from slam.tumarchive import TumArchive
from slam.types import Camera


def read_depth_png(path: Path) -> np.ndarray:
    return decode_depth_png(Path(path), str(path))


class Sequence(Protocol):
    """What every data source offers the pipeline."""

    name: str
    camera: Camera
    stamps: np.ndarray  # (N,) frame times
    odometry: np.ndarray | None  # (N,3) planar base poses from wheel odometry at the frame times
    odometry_source: str  # "wheel" or "none" (the pipeline then runs visual odometry)
    ground_truth: np.ndarray | None  # (N,3) planar base poses, nan where there is none
    world: dict | None  # simulated sequences: the world

    def __len__(self) -> int: ...
    def frame(self, index: int) -> Frame: ...
    def fingerprint(self) -> str: ...


PREFETCH_ENV = "SLAMSCOPE_PREFETCH"  # "0": frames_ahead decodes nothing ahead (to compare, or to debug a reader)


def frames_ahead(sequence: Sequence, images: Callable[[int], Iterable[str]], indices: list[int] | None = None,
                 ahead: int = 8, workers: int = 2) -> Iterator[Frame]:
    """The sequence's frames in order (or those of `indices`), with the images that `images(i)` names
    ("rgb", "depth", "instances") already being decoded on `workers` threads up to `ahead` frames
    before frame i is used.

    PNG decoding is most of what a front-end pass spends on a simulated sequence (a noisy 16-bit depth
    PNG takes ~5 ms), and OpenCV releases the GIL while it decodes, so on another core it runs beside
    segmentation. A prefetched image is decoded once (the frame hands out the same array each call).
    An error (a missing or damaged file) is raised where frame i or its image is asked for, as without
    prefetching, never early. Only sequences whose images may be read from several threads in any
    order say so (`concurrent_reads`: TUM folders; an archive's or a bag's readers only move forward);
    the others, and SLAMSCOPE_PREFETCH=0, get the plain lazy frames."""
    order = range(len(sequence)) if indices is None else indices
    n = len(order)
    if workers < 1 or not getattr(sequence, "concurrent_reads", False) or os.environ.get(PREFETCH_ENV, "1") == "0":
        yield from (sequence.frame(i) for i in order)
        return
    pool = ThreadPoolExecutor(workers, thread_name_prefix="decode")
    pending: deque[Frame | Exception] = deque()

    def submit(i: int) -> None:
        try:
            frame = sequence.frame(i)
        except Exception as e:  # raised when frame i's turn comes
            pending.append(e)
            return
        futures: dict[str, Future] = {name: pool.submit(getattr(frame, name)) for name in images(i)}
        pending.append(replace(frame, **{f"load_{name}": f.result for name, f in futures.items()}))

    try:
        for k in range(min(ahead, n)):
            submit(order[k])
        for k in range(n):
            item = pending.popleft()
            if isinstance(item, Exception):
                raise item
            if k + ahead < n:
                submit(order[k + ahead])
            yield item
    finally:
        # A consumer that stops early (an error, an interrupt) leaves nothing decoding behind it.
        pool.shutdown(wait=True, cancel_futures=True)


class TumFolder:
    """A TUM RGB-D folder: rgb.txt and depth.txt or ORB-SLAM2's associations.txt, optional
    groundtruth.txt (camera frame), odometry.txt (base frame), camera.json, world.json and
    instances/ (simulated)."""

    def __init__(self, path: str | Path, camera_file: Path | None = None, depth_scale: float | None = None,
                 restamp: float | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise InputError(f"{self.path}: sequence folder not found")
        self.name = self.path.name
        associations = next((self.path / n for n in ASSOCIATION_FILES if (self.path / n).is_file()), None)
        if associations is None:
            for required in ("rgb.txt", "depth.txt"):
                if not (self.path / required).is_file():
                    raise InputError(f"{self.path}: no {required}; expected a TUM RGB-D folder (rgb.txt, depth.txt, "
                                     "rgb/, depth/) or ORB-SLAM2's associations.txt")
        self.stamps, rgb_names, depth_names = associated_file_lists(
            self.path / "rgb.txt", self.path / "depth.txt", self.path, associations=associations, restamp=restamp)
        self._rgb = [self.path / n for n in rgb_names]
        self._depth = [self.path / n for n in depth_names]
        instances = self.path / "instances"
        self._instances = [instances / p.name for p in self._depth] if instances.is_dir() else None
        own = self.path / "camera.json"
        given = camera_file or (own if own.exists() else None)
        intrinsics = None if given is None else load_camera_file(given)
        self.camera = camera_for(self.name) if intrinsics is None else intrinsics.camera
        self.depth_scale = depth_scale_for(depth_scale, intrinsics)
        self._digest = reading_digest(self.camera, camera_file, self.depth_scale, restamp)
        self.world = read_json(self.path / "world.json") if (self.path / "world.json").exists() else None
        poses = recorded_poses(self.path, self.stamps, restamp,
                               lambda name: (self.path / name, None) if (self.path / name).exists() else None)
        self.ground_truth, self.ground_truth_camera = poses.ground_truth, poses.ground_truth_camera
        self.odometry, self.warnings = poses.odometry, poses.warnings
        self.odometry_source = "wheel" if self.odometry is not None else "none"

    # Each image is a file of its own, so frames_ahead may decode several at once, on several threads.
    concurrent_reads = True

    def __len__(self) -> int:
        return len(self.stamps)

    def frame(self, index: int) -> Frame:
        rgb, depth = self._rgb[index], self._depth[index]
        inst = self._instances[index] if self._instances else None
        # The simulated detector never decodes the colour image: its first and last bytes tell that it is
        # there, whole and the camera's size, so a damaged one is named here, not when something draws it.
        if rgb.suffix.lower() == ".png":
            check_png_file(rgb, (self.camera.width, self.camera.height), "colour image")
        return Frame(index, float(self.stamps[index]), str(self.path), lambda: decode_rgb(rgb, str(rgb)),
                     lambda: decode_depth_png(depth, str(depth), self.depth_scale),
                     None if inst is None else (lambda: decode_instances(inst, str(inst))))

    def fingerprint(self) -> str:
        """Identifies the sequence's content cheaply (file lists, sizes and mtimes of the lists) and
        how it is read (camera file, depth scale, re-stamping)."""
        h = hashlib.sha256(str(self.path.resolve()).encode())
        for name in ("rgb.txt", "depth.txt", *ASSOCIATION_FILES, "odometry.txt", "groundtruth.txt", "camera.json",
                     "world.json", "simulation.json"):
            p = self.path / name
            if p.exists():
                h.update(p.read_bytes())
        if self._digest:
            h.update(self._digest.encode())
        return h.hexdigest()[:16]


# Depth no RGB-D camera reads as a typical value: most of a scene nearer than this or farther than
# that means the depth PNGs' units are not what the depth scale says.
PLAUSIBLE_MEDIAN_DEPTH = (0.25, 20.0)  # metres
KNOWN_DEPTH_SCALES = {1000.0: "millimetres", 5000.0: "TUM's 5000 per metre"}  # the usual ones: RealSense and others, TUM


def depth_scale_hint(sequence: Sequence, samples: int = 5) -> str | None:
    """One line when the depth PNGs' scale is plainly wrong (the median valid depth of a few frames
    spread over the sequence below 0.25 m or beyond 20 m), naming the likely scale; else None.
    Only for readers with a depth scale (TUM folders and archives)."""
    scale = getattr(sequence, "depth_scale", None)
    if scale is None or len(sequence) == 0:
        return None
    picked = np.unique(np.linspace(0, len(sequence) - 1, min(samples, len(sequence))).round().astype(int))
    valid = [d[d > 0] for d in (sequence.frame(int(i)).depth() for i in picked)]
    pooled = np.concatenate(valid) if valid else np.zeros(0)
    if len(pooled) == 0:
        return None  # no depth at all is for the odometry and segmentation to report
    median = float(np.median(pooled))
    low, high = PLAUSIBLE_MEDIAN_DEPTH
    if low <= median <= high:
        return None
    units = median * scale  # the PNGs' own median value
    # The known scale that puts the median nearest a room's typical 1.5 m (on a log scale).
    likely = min(KNOWN_DEPTH_SCALES, key=lambda k: abs(np.log(units / k / 1.5)))
    if not low <= units / likely <= high:
        likely = float(round(units / 1.5))
    what = KNOWN_DEPTH_SCALES.get(likely, f"{likely:g} units per metre")
    return (f"{sequence.name}: depth looks like {what}: try --depth-scale {likely:g} (the median depth of "
            f"{len(picked)} frames is {median:.3g} m at {scale:g} per metre, {units / likely:.3g} m at {likely:g})")


def open_sequence(path: str | Path, camera_file: Path | None = None, topics: dict[str, str] | None = None,
                  depth_scale: float | None = None, restamp: float | None = None) -> Sequence:
    """Pick the reader for `path`: a TUM folder, a TUM .tgz / .tar.gz, or a ROS bag (.bag, ROS 2 folder, .mcap).

    depth_scale: the depth PNGs' units per metre (default: the camera file's, else 5000); restamp:
    stamp frame i at i / restamp seconds (TUM folders and archives whose stamps are unusable)."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such sequence (expected a TUM RGB-D folder, .tgz archive or ROS bag)")
    name = p.name.lower()
    if name.endswith((".tgz", ".tar.gz", ".tar")):
        return TumArchive(p, camera_file, depth_scale, restamp)
    if name.endswith((".bag", ".mcap")) or (p.is_dir() and (p / "metadata.yaml").exists()):
        if depth_scale is not None or restamp is not None:
            # A bag's messages carry their own stamps and depth encoding (32FC1 metres or 16UC1 millimetres).
            flag = "--depth-scale" if depth_scale is not None else "--restamp"
            raise InputError(f"{p}: {flag} applies to TUM folders and archives, not to ROS bags")
        return BagSequence(p, camera_file, topics)
    if p.is_dir():
        return TumFolder(p, camera_file, depth_scale, restamp)
    raise InputError(f"{p}: unsupported sequence; expected a TUM RGB-D folder, a .tgz archive or a ROS bag")
