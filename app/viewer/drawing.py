"""What one frame looks like, as arrays the viewer (and the exports) hand to their scene: annotated
images, the frame's point cloud and clusters in the world, rays to landmarks, ellipses. Pure numpy."""

from __future__ import annotations

from collections.abc import Collection

import cv2
import numpy as np

from app.style import MATCHED, NEW, OBSERVED, PALETTE_ARRAY, SELECTED, UNCLUSTERED, WRONG
from slam.core.camera import Camera
from slam.core.geometry import base_to_camera_matrix, planar_to_matrix
from slam.core.types import Association, FrameRecord
from slam.eval.association import MERGE, SPLIT, UNKNOWN, Decision
from slam.mapping import depth_points


def detection_colours(record: FrameRecord, wrong: set[int] | frozenset = frozenset()) -> list[tuple[int, int, int]]:
    """Per detection: green matched to a landmark, orange made a new one, red no cluster, cyan a decision
    the truth says is wrong (`wrong`: a merge or a split; grey: observed, unassociated)."""
    by_detection = {record.observations[a.observation].detection: a for a in record.associations}
    out = []
    for k, cluster in enumerate(record.clusters):
        if cluster is None:
            out.append(UNCLUSTERED)
        elif k in wrong:
            out.append(WRONG)
        elif k in by_detection:
            out.append(NEW if by_detection[k].new else MATCHED)
        else:
            out.append(OBSERVED)
    return out


def annotated_rgb(rgb: np.ndarray, record: FrameRecord, wrong: set[int] | frozenset = frozenset(),
                  highlight: Collection[int] = ()) -> np.ndarray:
    """The frame with each detection's box and its label and confidence. A label goes where it covers no
    other box and no other label (above the box, inside its top, below it, inside its bottom: the first
    that is clear, else the least covered), and every box's outline is drawn last, so a label never hides a
    box. The detections in `highlight` (a bookmark's) are drawn thick in the selection colour; those in
    `wrong` (decisions the truth says are a merge or a split) in WRONG's colour."""
    img = np.ascontiguousarray(rgb.copy())
    boxes = [d.box for d in record.detections]
    colours = detection_colours(record, wrong)
    placed: list[tuple[int, int, int, int]] = []
    for k, d in enumerate(record.detections):
        text = f"{d.label} {d.score:.2f}"
        (w, h), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
        others = [b for j, b in enumerate(boxes) if j != k] + placed
        spot = min(_label_spots(d.box, w + 4, h + 6, img.shape), key=lambda r: _covered(r, others))
        placed.append(spot)
        cv2.rectangle(img, spot[:2], (spot[2] - 1, spot[3] - 1), colours[k], -1)
        cv2.putText(img, text, (spot[0] + 2, spot[3] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        if k in highlight:
            cv2.rectangle(img, (x0 - 3, y0 - 3), (x1 + 2, y1 + 2), SELECTED, 3)
        cv2.rectangle(img, (x0, y0), (x1 - 1, y1 - 1), colours[k], 2)
    return img


def _label_spots(box: tuple[int, int, int, int], w: int, h: int, shape: tuple) -> list[tuple[int, int, int, int]]:
    """Where a w x h label of `box` may go, in order of preference, each kept inside the image."""
    x0, y0, x1, y1 = box
    x = int(min(max(x0, 0), max(0, shape[1] - w)))
    tops = [y0 - h, y0, y1, y1 - h]
    return [(x, t, x + w, t + h) for t in (int(min(max(t, 0), max(0, shape[0] - h))) for t in tops)]


def _covered(r: tuple[int, int, int, int], boxes: list) -> int:
    """Pixels of rectangle `r` over the other boxes and labels."""
    return sum(max(0, min(r[2], b[2]) - max(r[0], b[0])) * max(0, min(r[3], b[3]) - max(r[1], b[1])) for b in boxes)


# OpenCV's turbo colour map as an RGB lookup table (applyColorMap's colours, in the page's channel order).
TURBO_RGB = np.ascontiguousarray(cv2.applyColorMap(np.arange(256, dtype=np.uint8)[:, None], cv2.COLORMAP_TURBO)[:, :, ::-1])


def coloured_depth(depth: np.ndarray, max_depth: float = 5.0) -> np.ndarray:
    """Depth (metres) in turbo colours up to `max_depth`, black where there is no reading: the colours
    applyColorMap gives, looked up in RGB and the misses masked by OpenCV (1 ms a half-size frame, from 4.9:
    a boolean assignment through a channel-reversed view was most of it)."""
    with np.errstate(invalid="ignore"):  # a nan becomes some colour here, and black below
        scaled = np.clip(depth / max_depth * 255, 0, 255).astype(np.uint8)
    out = cv2.LUT(cv2.merge([scaled] * 3), TURBO_RGB)
    return cv2.bitwise_and(out, out, mask=(depth > 0).astype(np.uint8))


def camera_in_world(pose: np.ndarray) -> np.ndarray:
    """4x4 pose of the camera optical frame for a planar base pose."""
    return planar_to_matrix(np.atleast_2d(pose))[0] @ base_to_camera_matrix()


def frame_cloud(depth: np.ndarray, rgb: np.ndarray | None, camera: Camera, pose: np.ndarray, stride: int = 4,
                max_depth: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """The frame's depth back-projected into the world at `pose`: points (M,3) float32, colours (M,3) uint8."""
    world, valid = depth_points(depth, camera, pose, stride, max_depth)
    colours = rgb[::stride, ::stride].reshape(-1, 3)[valid] if rgb is not None else np.full((len(world), 3), 180, np.uint8)
    return world.astype(np.float32), colours.astype(np.uint8)


def cluster_points(record: FrameRecord, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The frame's clusters (base frame in the record) in the world: points, colours, centroids (K,3)."""
    t = planar_to_matrix(np.atleast_2d(pose))[0]
    pts, cols, cents = [], [], []
    for k, c in enumerate(record.clusters):
        if c is None or len(c.points) == 0:
            continue
        p = np.column_stack([c.points, np.ones(len(c.points))]) @ t.T
        pts.append(p[:, :3])
        cols.append(np.repeat(PALETTE_ARRAY[k % len(PALETTE_ARRAY)][None], len(p), axis=0))
        cents.append((t @ np.append(c.centroid, 1.0))[:3])
    if not pts:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), np.zeros((0, 3))
    return np.concatenate(pts).astype(np.float32), np.concatenate(cols), np.array(cents)


def cross_segments(xy: np.ndarray, half: float, z: float) -> np.ndarray:
    """An x-shaped cross of half-width `half` on each of the (K,2) points, as (2K,2,3) segments."""
    d = np.array([[half, half], [half, -half]])
    segs = [np.stack([np.column_stack([xy - e, np.full(len(xy), z)]), np.column_stack([xy + e, np.full(len(xy), z)])],
                     axis=1) for e in d]
    return np.concatenate(segs).astype(np.float32) if len(xy) else np.zeros((0, 2, 3), np.float32)


def polyline_segments(xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    """(N,2) path to (N-1,2,3) line segments (rows with nan are skipped)."""
    ok = ~np.isnan(xy).any(axis=1)
    both = ok[:-1] & ok[1:]
    a = np.column_stack([xy[:-1], np.full(len(xy) - 1, z)])[both]
    b = np.column_stack([xy[1:], np.full(len(xy) - 1, z)])[both]
    return np.stack([a, b], axis=1) if len(a) else np.zeros((0, 2, 3))


def ellipse_segments(centres: np.ndarray, covariances: np.ndarray, sigmas: float = 2.0, sides: int = 24,
                     z: float = 0.0) -> np.ndarray:
    """Covariance ellipses (x-y, `sigmas` standard deviations) as line segments (K*sides,2,3)."""
    t = np.linspace(0, 2 * np.pi, sides + 1)
    circle = np.stack([np.cos(t), np.sin(t)], axis=1)
    out = []
    for c, cov in zip(centres, covariances, strict=True):
        if np.isnan(cov).any():
            continue
        vals, vecs = np.linalg.eigh(cov[:2, :2])
        ring = c[:2] + sigmas * (circle * np.sqrt(np.maximum(vals, 0))) @ vecs.T
        out.append(polyline_segments(ring, z))
    return np.concatenate(out) if out else np.zeros((0, 2, 3))


def observation_rays(record: FrameRecord, pose: np.ndarray, landmark_xy: dict[int, np.ndarray], z: float = 0.3,
                     wrong: set[int] | frozenset = frozenset()) -> tuple[np.ndarray, np.ndarray]:
    """Segments from the pose to each landmark this frame observed, coloured new / matched, cyan where
    the truth says the decision was wrong (`wrong`: detections)."""
    segs, cols = [], []
    for a in record.associations:
        xy = landmark_xy.get(a.landmark)
        if xy is None:
            continue
        segs.append([[pose[0], pose[1], z], [xy[0], xy[1], z]])
        detection = record.observations[a.observation].detection
        cols.append(WRONG if detection in wrong else NEW if a.new else MATCHED)
    if not segs:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3), np.uint8)
    c = np.array(cols, np.uint8)
    return np.array(segs), np.stack([c, c], axis=1)


AB_MARK = "≠"  # a detection whose landmark differs between A and B, in the frame table
WRONG_MARK = "✗"  # a decision the truth says is wrong (a merge or a split)


def _by_detection(record: FrameRecord) -> dict[int, Association]:
    return {record.observations[a.observation].detection: a for a in record.associations}


def _landmark_cell(a: Association | None) -> str:
    return "" if a is None else (f"new #{a.landmark}" if a.new else f"#{a.landmark} at {a.distance:.2f}")


def _object(instance: int) -> str:
    return "–" if instance < 0 else "wall or floor" if instance == 0 else f"object {instance}"


def _truth_cell(d: Decision | None) -> str:
    """What the truth says of the decision: right, or which of the two wrongs and why."""
    if d is None or d.kind == UNKNOWN:
        return ""
    if d.kind == MERGE:
        return f"**{WRONG_MARK} merge**: #{d.landmark} is object {d.owner}'s"
    if d.kind == SPLIT:
        return f"**{WRONG_MARK} split**: object {d.truth} has #{d.home}"
    return "✓"


def frame_table(record: FrameRecord, pinned: FrameRecord | None = None, differs: set[int] | frozenset = frozenset(),
                before: FrameRecord | None = None, changed: set[int] | frozenset = frozenset(),
                decided: dict[int, Decision] | None = None, highlight: set[int] | frozenset = frozenset()) -> str:
    """Markdown: this frame's detections, their clusters (or why none), observations and what the
    associator decided; with the truth (`decided`, simulated sequences), each cluster's true object and
    whether the decision was right; after a live change (`before`: the record before it), what each
    detection went to then, the `changed` rows marked; with a pinned solution's record, what B decided
    (B's own ids), the rows in `differs` marked ≠. Rows in `highlight` (a bookmark's) are bold."""
    by_detection = _by_detection(record)
    columns = ["#", "label", "conf", "cluster (points, size)", "range, bearing", "landmark (at: m from it)"]
    if decided is not None:
        columns[3:3] = ["true object"]
        columns.append("truth")
    if before is not None:
        columns.append("before the change")
    if pinned is not None:
        columns.append("B (pinned)")
    rows = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    b_by_detection = _by_detection(pinned) if pinned is not None else {}
    before_by_detection = _by_detection(before) if before is not None else {}
    observed = {o.detection: o for o in record.observations}
    for k, d in enumerate(record.detections):
        c = record.clusters[k]
        cluster = f"none: {record.misses.get(k, 'no cluster')}" if c is None else f"{len(c.points)} pts, {c.size:.2f} m"
        if c is not None and k in record.misses:
            cluster += f" ({record.misses[k]})"
        o = observed.get(k)
        seen = "" if o is None else f"{o.range:.2f} m, {np.degrees(o.bearing):.0f}°"
        cells = [str(k), d.label, f"{d.score:.2f}", cluster, seen, _landmark_cell(by_detection.get(k))]
        if decided is not None:
            cells[3:3] = [_object(-1 if c is None else c.instance)]
            cells.append(_truth_cell(decided.get(k)))
        if before is not None:
            was = _landmark_cell(before_by_detection.get(k)) or "none"
            cells.append(f"**changed** from {was}" if k in changed else was)
        if pinned is not None:
            cell = _landmark_cell(b_by_detection.get(k))
            cells.append(f"**{AB_MARK}** {cell or 'none'}" if k in differs else cell)
        if k in highlight:
            cells = [f"**{x}**" if x and not x.startswith("**") else x for x in cells]
        rows.append("| " + " | ".join(cells) + " |")
    if not record.detections:
        rows.append("| " + " | ".join(["", "no detections", *[""] * (len(columns) - 2)]) + " |")
    return "\n".join(rows)
