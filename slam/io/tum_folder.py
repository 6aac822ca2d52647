"""A TUM RGB-D folder (what `slamscope simulate` writes, what the benchmark ships, and ORB-SLAM2's
folders from users' own cameras), read lazily, a frame at a time."""

from __future__ import annotations

import hashlib
from pathlib import Path

from slam.core.errors import InputError
from slam.core.sequence import Frame
from slam.io.camera_file import camera_for, depth_scale_for, load_camera_file
from slam.io.formats import read_json
from slam.io.png import check_png_file
from slam.io.reading import (
    ASSOCIATION_FILES,
    associated_file_lists,
    decode_depth_png,
    decode_instances,
    decode_rgb,
    reading_digest,
    recorded_poses,
)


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
        size = (self.camera.width, self.camera.height)
        if rgb.suffix.lower() == ".png":
            check_png_file(rgb, size, "colour image")
        return Frame(index, float(self.stamps[index]), str(self.path), lambda: decode_rgb(rgb, str(rgb), size),
                     lambda: decode_depth_png(depth, str(depth), self.depth_scale, size),
                     None if inst is None else (lambda: decode_instances(inst, str(inst), size)))

    def fingerprint(self) -> str:
        """Identifies the sequence's content cheaply (the lists' contents, every image's size and
        modification time, so that an image changed in place is a new sequence to the caches) and how it
        is read (camera file, depth scale, re-stamping)."""
        h = hashlib.sha256(str(self.path.resolve()).encode())
        for name in ("rgb.txt", "depth.txt", *ASSOCIATION_FILES, "odometry.txt", "groundtruth.txt", "camera.json",
                     "world.json", "simulation.json"):
            p = self.path / name
            if p.exists():
                h.update(p.read_bytes())
        for image in (*self._rgb, *self._depth, *(self._instances or ())):
            try:
                st = image.stat()
                h.update(f"{st.st_size}:{st.st_mtime_ns};".encode())
            except OSError:
                h.update(b"missing;")
        if self._digest:
            h.update(self._digest.encode())
        return h.hexdigest()[:16]
