"""Data sources: `open_sequence(path)` gives a Sequence whatever the path holds.

TUM-format folders (slam.io.tum_folder: what `slamscope simulate` writes, what the TUM RGB-D
benchmark ships, and the layout ORB-SLAM2 users make from their own cameras), `.tgz` archives
(slam.io.tum_archive) and ROS bags (slam.io.bag). Frames are read lazily, one at a time. What the
readers share (decoding, stamped lists, recorded poses) is slam.io.reading, camera files
slam.io.camera_file; neither imports a reader.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slam.core.errors import InputError
from slam.core.sequence import Sequence
from slam.io.bag import BagSequence
from slam.io.tum_archive import TumArchive
from slam.io.tum_folder import TumFolder

# Depth no RGB-D camera reads as a typical value: most of a scene nearer than this or farther than
# that, or much of it beyond any RGB-D camera's reach, means the depth PNGs' units are not what the
# depth scale says.
PLAUSIBLE_MEDIAN_DEPTH = (0.25, 8.0)  # metres
FARTHEST_READING, FAR_SHARE = 10.0, 0.25  # metres; no more than this share of the readings beyond it
KNOWN_DEPTH_SCALES = {1000.0: "millimetres", 5000.0: "TUM's 5000 per metre"}  # the usual ones: RealSense and others, TUM


def depth_scale_hint(sequence: Sequence, samples: int = 5) -> str | None:
    """One line when the depth PNGs' scale is plainly wrong, from the depth's own distribution in a few
    frames spread over the sequence (its median below 0.25 m or beyond 8 m, or a quarter of its readings
    beyond 10 m), naming the likely scale; one line too when those frames hold no depth at all; else
    None. Only for readers with a depth scale (TUM folders and archives)."""
    scale = sequence.depth_scale
    if scale is None or len(sequence) == 0:
        return None
    picked = np.unique(np.linspace(0, len(sequence) - 1, min(samples, len(sequence))).round().astype(int))
    valid = [d[d > 0] for d in (sequence.frame(int(i)).depth() for i in picked)]
    pooled = np.concatenate(valid) if valid else np.zeros(0)
    if len(pooled) == 0:
        return (f"{sequence.name}: the {len(picked)} depth images sampled hold no reading at all (every pixel 0): "
                "nothing can be observed (expected 16-bit depth PNGs, 0 where the sensor read nothing)")
    median, far = float(np.median(pooled)), float(np.mean(pooled > FARTHEST_READING))
    low, high = PLAUSIBLE_MEDIAN_DEPTH
    if low <= median <= high and far <= FAR_SHARE:
        return None
    units = median * scale  # the PNGs' own median value
    # The known scale that puts the median nearest a room's typical 1.5 m (on a log scale).
    likely = min(KNOWN_DEPTH_SCALES, key=lambda k: abs(np.log(units / k / 1.5)))
    if not low <= units / likely <= high or likely == scale:
        likely = float(round(units / 1.5))
    what = KNOWN_DEPTH_SCALES.get(likely, f"{likely:g} units per metre")
    return (f"{sequence.name}: depth looks like {what}: try --depth-scale {likely:g} (the median depth of "
            f"{len(picked)} frames is {median:.3g} m at {scale:g} per metre, {far:.0%} of it beyond "
            f"{FARTHEST_READING:g} m; {units / likely:.3g} m at {likely:g})")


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
