"""The per-frame records on disk (a front-end cache, a run folder's records/): frames.jsonl, one
FrameRecord a line, and clusters.npz, every cluster's points; written atomically."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from slam.core.types import Association, Cluster, Detection, FrameRecord, Observation
from slam.io.outputs import temporary_sibling, write_error


def save_records(records: list[FrameRecord], folder: Path, exact: bool = False) -> None:
    """frames.jsonl (one FrameRecord a line) and clusters.npz (every cluster's points), atomically;
    `exact`: every float as it is (a front-end cache), else rounded as a run folder shows them."""
    tmp = temporary_sibling(folder)  # records/ gets the permissions of the rest of the run folder
    try:
        points, offsets = [], [0]
        with open(tmp / "frames.jsonl", "w") as f:
            for r in records:
                f.write(json.dumps(r.as_dict(exact)) + "\n")
                for c in r.clusters:
                    if c is not None:
                        points.append(c.points)
                        offsets.append(offsets[-1] + len(c.points))
        np.savez(tmp / "clusters.npz", points=np.concatenate(points) if points else np.zeros((0, 3), np.float32),
                 offsets=np.array(offsets))
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise write_error(e, folder) from None


def load_records(folder: Path) -> list[FrameRecord]:
    """Read what save_records wrote (a front-end cache or a run's records)."""
    with np.load(folder / "clusters.npz") as z:
        points, offsets = z["points"], z["offsets"]
    records, k = [], 0
    with open(folder / "frames.jsonl") as f:
        for line in f:
            d = json.loads(line)
            clusters: list[Cluster | None] = []
            for c in d["clusters"]:
                if c is None:
                    clusters.append(None)
                    continue
                clusters.append(Cluster(points[offsets[k]:offsets[k + 1]], np.array(c["centroid"]), c["size"], c["candidates"],
                                        int(c.get("instance", -1))))
                k += 1

            def vec(v: list | None) -> np.ndarray | None:
                return None if v is None else np.array(v)

            records.append(FrameRecord(
                d["index"], d["stamp"], np.array(d["odometry"]), [Detection.from_dict(x) for x in d["detections"]],
                clusters, [Observation.from_dict(x) for x in d["observations"]],
                [Association(a["observation"], a["landmark"], a["new"], np.nan if a["distance"] is None else a["distance"])
                 for a in d["associations"]],
                vec(d["estimate"]), vec(d["ground_truth"]),
                {int(k): np.array(v) for k, v in d.get("landmarks", {}).items()},
                d.get("odometry_failure"), vec(d.get("camera_pose")),
                {int(k): str(v) for k, v in d.get("misses", {}).items()}))
    return records
