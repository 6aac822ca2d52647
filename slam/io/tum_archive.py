"""A TUM RGB-D `.tgz` read in place: one pass indexes its members, then two readers (colour and
depth) each move forward through the compressed stream as the frames are read in order."""

from __future__ import annotations

import hashlib
import json
import tarfile
from pathlib import Path, PurePosixPath

from slam.core.errors import InputError
from slam.core.sequence import Frame
from slam.io.camera_file import CameraFile, camera_file_from_dict, camera_for, depth_scale_for, load_camera_file
from slam.io.reading import (
    ASSOCIATION_FILES,
    associated_file_lists,
    decode_depth_png,
    decode_instances,
    decode_rgb,
    reading_digest,
    recorded_poses,
)


class TumArchive:
    def __init__(self, path: str | Path, camera_file: Path | None = None, depth_scale: float | None = None,
                 restamp: float | None = None) -> None:
        self.path = Path(path)
        try:
            index = tarfile.open(self.path, "r:*")
            members = {m.name: m for m in index.getmembers() if m.isfile()}
        except (tarfile.TarError, OSError, EOFError) as e:
            raise InputError(f"{self.path}: not a readable archive ({e})") from None
        lists = sorted(n for n in members if PurePosixPath(n).name in ("rgb.txt", *ASSOCIATION_FILES))
        if not lists:
            raise InputError(f"{self.path}: no rgb.txt inside; expected a TUM RGB-D archive")
        prefix = str(PurePosixPath(lists[0]).parent)
        prefix = "" if prefix == "." else prefix + "/"
        self.name = prefix.rstrip("/").split("/")[-1] or self.path.name.split(".")[0]
        self._members = members
        self._prefix = prefix

        def text(name: str) -> str | None:
            m = members.get(prefix + name)
            return None if m is None else index.extractfile(m).read().decode()

        label = f"{self.path}:{prefix}"
        association = next((n for n in ASSOCIATION_FILES if prefix + n in members), None)
        rgb_text, depth_text = text("rgb.txt"), text("depth.txt")
        if association is None and (rgb_text is None or depth_text is None):
            missing = "rgb.txt" if rgb_text is None else "depth.txt"
            raise InputError(f"{self.path}: no {missing} inside; expected a TUM RGB-D archive")
        self.stamps, rgb_names, depth_names = associated_file_lists(
            Path(label + "rgb.txt"), Path(label + "depth.txt"), self.path, rgb_text, depth_text,
            associations=None if association is None else Path(label + association),
            associations_text=None if association is None else text(association), restamp=restamp)
        self._rgb = [prefix + n for n in rgb_names]
        self._depth = [prefix + n for n in depth_names]
        for name in (self._rgb[0], self._depth[0]):
            if name not in members:
                raise InputError(f"{self.path}: {name} is listed but not in the archive")
        intrinsics = _intrinsics(camera_file, text("camera.json"), label)
        self.camera = camera_for(self.name) if intrinsics is None else intrinsics.camera
        self.depth_scale = depth_scale_for(depth_scale, intrinsics)
        self._digest = reading_digest(self.camera, camera_file, self.depth_scale, restamp)
        world = text("world.json")  # simulated sequences packed as archives keep their world and instance ids
        self.world = None if world is None else json.loads(world)
        self._instances = [prefix + "instances/" + PurePosixPath(n).name for n in self._depth]
        if self._instances[0] not in members:
            self._instances = None

        def listed(name: str) -> tuple[Path, str | None] | None:
            content = text(name)
            return None if content is None else (Path(label + name), content)

        poses = recorded_poses(self.path, self.stamps, restamp, listed)
        self.ground_truth, self.ground_truth_camera = poses.ground_truth, poses.ground_truth_camera
        self.odometry, self.warnings = poses.odometry, poses.warnings
        self.odometry_source = "wheel" if self.odometry is not None else "none"
        index.close()
        # One reader per image kind: each only ever seeks forward while frames are read in order.
        self._readers: dict[str, tarfile.TarFile] = {}

    concurrent_reads = False  # its readers only move forward

    def _read(self, kind: str, name: str) -> bytes:
        member = self._members.get(name)
        if member is None:
            raise InputError(f"{self.path}: {name} is listed but not in the archive")
        reader = self._readers.get(kind)
        if reader is None:
            reader = self._readers[kind] = tarfile.open(self.path, "r:*")
        try:
            return reader.extractfile(member).read()
        except (tarfile.TarError, OSError, EOFError) as e:
            raise InputError(f"{self.path}: cannot read {name} ({e})") from None

    def __len__(self) -> int:
        return len(self.stamps)

    def frame(self, index: int) -> Frame:
        rgb, depth = self._rgb[index], self._depth[index]
        inst = self._instances[index] if self._instances else None
        size = (self.camera.width, self.camera.height)
        return Frame(index, float(self.stamps[index]), str(self.path),
                     lambda: decode_rgb(self._read("rgb", rgb), f"{self.path}:{rgb}", size),
                     lambda: decode_depth_png(self._read("depth", depth), f"{self.path}:{depth}", self.depth_scale, size),
                     None if inst is None else (lambda: decode_instances(self._read("instances", inst), f"{self.path}:{inst}",
                                                                         size)))

    def fingerprint(self) -> str:
        st = self.path.stat()
        h = hashlib.sha256(f"{self.path.resolve()}:{st.st_size}:{st.st_mtime_ns}".encode())
        if self._digest:
            h.update(self._digest.encode())
        return h.hexdigest()[:16]


def _intrinsics(camera_file: Path | None, own: str | None, label: str) -> CameraFile | None:
    """The camera file given, else the archive's own camera.json (`own`, its text), else None."""
    if camera_file is not None:
        return load_camera_file(camera_file)
    return None if own is None else camera_file_from_dict(json.loads(own), label + "camera.json")
