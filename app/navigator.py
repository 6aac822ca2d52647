"""The failure-case navigator: frames worth looking at, found from the per-frame records.

Each function returns a frame index after `current` (wrapping to the start), or None when there is none.
"""

from __future__ import annotations

import numpy as np

from slam.core.types import FrameRecord


def _next(hits: list[int], current: int) -> int | None:
    if not hits:
        return None
    later = [h for h in hits if h > current]
    return later[0] if later else hits[0]


def largest_error(errors: np.ndarray | None) -> int | None:
    """The frame of the largest error (the step errors: where the error grows most)."""
    if errors is None or np.isnan(errors).all():
        return None
    return int(np.nanargmax(errors))


def new_landmark_frames(records: list[FrameRecord]) -> list[int]:
    return [r.index for r in records if any(a.new for a in r.associations)]


def unclustered_frames(records: list[FrameRecord]) -> list[int]:
    """Frames where some detection got no cluster (occluded, cut by the image edge, out of range)."""
    return [r.index for r in records if any(c is None for c in r.clusters)]


def _landmark_keys(records: list[FrameRecord]) -> dict[int, tuple[int, int]]:
    """Each landmark named by where it was made (frame, detection), so two runs' ids compare."""
    keys = {}
    for r in records:
        for a in r.associations:
            if a.new:
                keys[a.landmark] = (r.index, r.observations[a.observation].detection)
    return keys


def association_signature(record: FrameRecord, keys: dict[int, tuple[int, int]]) -> dict[int, tuple[int, int] | None]:
    """detection index -> the landmark it went to (by where that landmark was made)."""
    return {record.observations[a.observation].detection: keys.get(a.landmark) for a in record.associations}


def association_differences(a: list[FrameRecord], b: list[FrameRecord]) -> dict[int, set[int]]:
    """Frame index -> its detections that went to different landmarks (or to none) in two runs over the
    same sequence: the one comparison behind the navigator's changed associations and the A/B diff."""
    ka, kb = _landmark_keys(a), _landmark_keys(b)
    out = {}
    for ra, rb in zip(a, b, strict=False):
        sa, sb = association_signature(ra, ka), association_signature(rb, kb)
        if sa != sb:
            out[ra.index] = {d for d in sa.keys() | sb.keys() if sa.get(d) != sb.get(d)}
    return out


def changed_association_frames(a: list[FrameRecord], b: list[FrameRecord]) -> list[int]:
    """Frames whose detections went to different landmarks in two runs over the same sequence."""
    return sorted(association_differences(a, b))


def next_frame(kind: str, records: list[FrameRecord], current: int, *, previous: list[FrameRecord] | None = None,
               errors: np.ndarray | None = None, bookmarks: list[int] | None = None,
               pinned: list[FrameRecord] | None = None, wrong: list[int] | None = None) -> int | None:
    """The frame to jump to for a navigator button: `errors` are the step errors (app.findings: where the
    error grows, not an artefact of aligning the whole trajectory), `pinned` B's records (the A/B
    differences), `wrong` the frames with a wrong association (the truth's merges and splits)."""
    if kind == "largest-error":
        return largest_error(errors)
    if kind == "wrong-association":
        return _next(wrong or [], current)
    if kind == "new-landmark":
        return _next(new_landmark_frames(records), current)
    if kind == "unclustered":
        return _next(unclustered_frames(records), current)
    if kind == "association-change":
        return _next(changed_association_frames(previous, records), current) if previous is not None else None
    if kind == "ab-difference":
        return _next(changed_association_frames(pinned, records), current) if pinned is not None else None
    if kind == "bookmark":
        return _next(sorted(bookmarks or []), current)
    raise ValueError(f"unknown navigator kind {kind!r}")
