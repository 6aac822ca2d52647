"""The pipeline: a front-end pass (detect, segment, observe) that is cached per sequence and
settings, and a back-end pass over its records: one association loop (`associate_and_solve`) with
the associator and the back-end passed in, as iSAM2 frame by frame (`solve`) or as the live batch
re-solve from a given trajectory (`resolve`)."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Callable
from contextlib import closing
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from slam.associate import AssociationSettings, Associator, LandmarkMap, NearestNeighbourAssociator
from slam.backend import Backend, BackendSettings, BatchBackend, ISAM2Backend, Repair
from slam.detect import Detector
from slam.fileio import temporary_sibling
from slam.geometry import compose, matrix_to_quat
from slam.segment import ObservationSettings, Segmenter, observe, plausible_range
from slam.sources import Sequence, frames_ahead
from slam.types import Association, Cluster, Detection, FrameRecord, Landmark, Observation

FRONTEND_VERSION = 2


def default_cache_dir() -> Path:
    base = os.environ.get("SLAMSCOPE_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "slamscope")
    return Path(base)


@dataclass
class FrontEnd:
    """The front-end's result for a whole sequence: one record per frame with detections,
    clusters and observations (no associations or estimates yet)."""

    records: list[FrameRecord]
    settings: dict
    key: str

    @property
    def odometry_source(self) -> str:
        return "visual (open3d RGB-D odometry)" if "visual_odometry" in self.settings else "wheel"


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
    key = hashlib.sha256(json.dumps({"sequence": sequence.fingerprint(), **detector.settings_dict()},
                                    sort_keys=True).encode()).hexdigest()[:20]
    return cache_dir / f"detections-{key}.jsonl"


def observations_of(detections: list[Detection], clusters: list[Cluster | None],
                    settings: ObservationSettings) -> list[Observation]:
    """A frame's observations: one per cluster, but a cluster at a range no camera measures (bad depth)
    is kept in the record and not observed."""
    return [o for o in (observe(c, k, detections[k].label, settings) for k, c in enumerate(clusters) if c is not None)
            if plausible_range(o, settings)]


def run_frontend(sequence: Sequence, detector: Detector, segmenter: Segmenter, observation: ObservationSettings,
                 cache_dir: Path | None = None, progress: bool = True,
                 report: Callable[[str, float], None] | None = None) -> FrontEnd:
    """Detect, segment and observe every frame, or load the cached result of an identical pass;
    `report("front-end", share)` hears how far it is (the app's page shows it while it prepares)."""
    settings = frontend_settings(detector.settings_dict(), segmenter, observation)
    vo = None
    if sequence.odometry is None:
        # No wheel odometry (TUM folders have none): visual odometry, never the ground truth.
        from slam.visual_odometry import RgbdOdometry

        vo = RgbdOdometry(sequence.camera)
        settings["visual_odometry"] = vo.settings_dict()
    key = frontend_key(sequence, settings)
    folder = cache_dir / f"frontend-{key}" if cache_dir else None
    if folder is not None and (folder / "frames.jsonl").exists():
        try:
            return FrontEnd(load_records(folder), settings, key)
        except (OSError, ValueError, KeyError):
            pass  # a damaged cache is recomputed
    odometry = sequence.odometry
    gt = sequence.ground_truth
    pose = np.zeros(3)
    det_file = detections_file(sequence, detector, cache_dir) if cache_dir else None
    cached = load_detections(det_file) if det_file is not None and det_file.exists() else {}
    fresh = False
    records = []
    # The images each frame will need, decoded ahead on other threads (depth always; the detector's
    # own only where its detections are not cached; colour for visual odometry).
    reads = tuple(getattr(detector, "reads", ("rgb",)))

    def images(i: int) -> tuple[str, ...]:
        return ("depth", *(reads if i not in cached else ()), *(("rgb",) if vo is not None else ()))

    # The context closes the bar on an error, so the error prints on a line of its own.
    with tqdm(total=len(sequence), desc="front-end", unit="frame", disable=not progress) as bar, \
            closing(frames_ahead(sequence, images)) as frames:
        for i, frame in enumerate(frames):
            depth = frame.depth()
            failure, camera_pose = None, None
            if vo is not None:
                step = vo.step(frame.rgb(), depth)
                pose, failure = compose(pose, step.delta)[0], step.failure
                camera_pose = np.concatenate([vo.camera_pose[:3, 3], matrix_to_quat(vo.camera_pose[:3, :3])])
            if i in cached:
                detections = cached[i]
            else:
                detections = cached[i] = detector.detect(frame)
                fresh = True
            clusters = [segmenter.segment(depth, d) for d in detections]
            observations = observations_of(detections, clusters, observation)
            odo = pose.copy() if odometry is None else odometry[i].copy()
            records.append(FrameRecord(i, frame.stamp, odo, detections, clusters, observations,
                                       ground_truth=None if gt is None or np.isnan(gt[i]).any() else gt[i].copy(),
                                       odometry_failure=failure, camera_pose=camera_pose))
            bar.update()
            if report is not None:
                report("front-end", (i + 1) / len(sequence))
    if det_file is not None and fresh:
        save_detections(cached, det_file)
    if folder is not None:
        save_records(records, folder)
    return FrontEnd(records, settings, key)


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
    from slam.fileio import atomic_write_text

    lines = [json.dumps({"frame": i, "detections": [d.as_dict() for d in ds]}) for i, ds in sorted(detections.items())]
    atomic_write_text(path, "\n".join(lines) + "\n")


def save_records(records: list[FrameRecord], folder: Path) -> None:
    """frames.jsonl (one FrameRecord a line) and clusters.npz (every cluster's points), atomically."""
    tmp = temporary_sibling(folder)  # records/ gets the permissions of the rest of the run folder
    try:
        points, offsets = [], [0]
        with open(tmp / "frames.jsonl", "w") as f:
            for r in records:
                f.write(json.dumps(r.as_dict()) + "\n")
                for c in r.clusters:
                    if c is not None:
                        points.append(c.points)
                        offsets.append(offsets[-1] + len(c.points))
        np.savez(tmp / "clusters.npz", points=np.concatenate(points) if points else np.zeros((0, 3), np.float32),
                 offsets=np.array(offsets))
        if folder.exists():
            shutil.rmtree(folder)
        os.replace(tmp, folder)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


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
                clusters.append(Cluster(points[offsets[k]:offsets[k + 1]], np.array(c["centroid"]), c["size"], c["candidates"]))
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
                d.get("odometry_failure"), vec(d.get("camera_pose"))))
    return records


@dataclass
class Solution:
    records: list[FrameRecord]  # the front-end's records with associations and online estimates
    trajectory: np.ndarray  # (N,3) smoothed estimate after the last frame
    landmarks: list[Landmark]
    settings: dict = field(default_factory=dict)
    pose_covariances: np.ndarray | None = None  # (N,3,3) marginals of x, y, theta after the last frame
    repairs: list[Repair] = field(default_factory=list)  # what the back-end did about indeterminate systems

    @property
    def odometry(self) -> np.ndarray:
        return np.array([r.odometry for r in self.records])

    @property
    def stamps(self) -> np.ndarray:
        return np.array([r.stamp for r in self.records])


def confident(frontend: FrontEnd, min_confidence: float) -> FrontEnd:
    """The front-end with the observations of detections below `min_confidence` left out."""
    if min_confidence <= 0:
        return frontend
    records = []
    for r in frontend.records:
        kept = [o for o in r.observations if r.detections[o.detection].score >= min_confidence]
        records.append(r if len(kept) == len(r.observations) else replace(r, observations=kept))
    return FrontEnd(records, frontend.settings, frontend.key)


def associate_and_solve(frontend: FrontEnd, associator: Associator, backend: Backend,
                        progress: bool = False) -> Solution:
    """Associate every record's observations and solve: the one loop behind `solve` and `resolve`.

    Frame by frame: the back-end says where the frame is (`predict`); the associator matches its
    observations there against the back-end's landmarks (with their covariances when it gates by
    them); the frame goes into the back-end with its associations, less those a repair took out of
    the graph. Here, and only here, are landmark ids handed out (never one twice), each landmark's
    record (slam.types.Landmark: label, observation count, first frame) made and kept. The records'
    positions, and the associator's view of them (LandmarkMap.of), are refreshed from the back-end
    after a frame that associated something or a repair that removed a landmark of it.
    At the end (`finish`): the trajectory and the landmarks still in the graph; each record keeps
    the associations of those landmarks, and its estimate and landmark positions are the back-end's
    right after the frame where it gives them (iSAM2), else the final ones (the batch). Every
    observation in the records is used (`solve` and `resolve` first leave out the unconfident)."""
    made: dict[int, Landmark] = {}  # every landmark made here, by id in the order made
    landmarks = LandmarkMap()  # the associator's view of those in the back-end's map
    steps: list[tuple[list[Association], np.ndarray | None, dict[int, np.ndarray]]] = []  # per record
    next_id = 0
    for r in tqdm(frontend.records, desc="back-end", unit="frame", disable=not progress):
        pose = backend.predict(r)
        if associator.needs_covariances and landmarks.ids:
            landmarks.covariances = backend.landmark_covariances()
        assocs = associator.associate(r.observations, pose, landmarks, next_id)
        next_id = max((a.landmark + 1 for a in assocs if a.new), default=next_id)
        added = backend.add(r, pose, assocs)
        kept = [a for a in assocs if a.landmark not in added.dropped]
        for a in kept:
            if a.new:
                made[a.landmark] = Landmark(a.landmark, r.observations[a.observation].label, np.full(2, np.nan),
                                            np.full((2, 2), np.nan), 0, r.index)
            made[a.landmark].observations += 1
        if kept or added.removed & set(landmarks.ids):
            ids, positions = backend.landmarks()
            for k, position in zip(ids, positions, strict=True):
                made[k].position = position
            landmarks = LandmarkMap.of([made[k] for k in ids])
        seen = {}
        if added.estimate is not None:
            seen = {a.landmark: made[a.landmark].position.copy() for a in kept}
        steps.append((kept, added.estimate, seen))
    result = backend.finish()
    final = result.landmarks
    out = []
    for i, (r, (assocs, estimate, seen)) in enumerate(zip(frontend.records, steps, strict=True)):
        assocs = [a for a in assocs if a.landmark in final]  # a repair may have removed one since
        if estimate is None:
            estimate, seen = result.trajectory[i], {a.landmark: final[a.landmark] for a in assocs}
        out.append(replace(r, associations=assocs, estimate=estimate,
                           landmarks={k: v for k, v in seen.items() if k in final}))
    kept_landmarks = [lm for k, lm in made.items() if k in final]
    for lm in kept_landmarks:
        lm.position = final[lm.id]
        lm.covariance = result.covariances.get(lm.id, lm.covariance)  # else nan: the back-end gave none
    settings = {"associator": associator.settings_dict(), "backend": backend.settings_dict()}
    return Solution(out, result.trajectory, kept_landmarks, settings, result.pose_covariances, result.repairs)


def solve(frontend: FrontEnd, association: AssociationSettings | None = None,
          backend: BackendSettings | None = None, progress: bool = False) -> Solution:
    """Associate and solve frame by frame with iSAM2 (nearest-neighbour association at the odometry's
    prediction from the last estimate, against iSAM2's landmark estimates and, for Mahalanobis
    gating, their marginal covariances). Each record's estimate is iSAM2's right after the frame."""
    association = association or AssociationSettings()
    return associate_and_solve(confident(frontend, association.min_confidence), NearestNeighbourAssociator(association),
                               ISAM2Backend(backend), progress)


def resolve(frontend: FrontEnd, poses: np.ndarray, association: AssociationSettings | None = None,
            backend: BackendSettings | None = None, covariances: bool = False) -> Solution:
    """Fast re-solve for live tuning: re-associate every frame seen from `poses` (a previous
    solution's trajectory), then solve the whole graph in one batch (`BatchBackend`).

    Landmark positions during association are running means of their observed points. This is an
    approximation of `solve` (which re-associates against iSAM2's estimate as it goes); the tests
    check that both give close ATEs. Each record's `estimate` is the batch pose; `covariances`:
    the landmarks' marginal covariances (else NaN).
    """
    association = association or AssociationSettings()
    frontend = confident(frontend, association.min_confidence)
    if len(poses) != len(frontend.records):
        raise ValueError(f"{len(poses)} poses for {len(frontend.records)} frames")
    return associate_and_solve(frontend, NearestNeighbourAssociator(association),
                               BatchBackend(poses, backend, covariances))
