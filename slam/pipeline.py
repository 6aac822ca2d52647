"""The pipeline: a front-end pass (detect, segment, observe) that is cached per sequence and
settings, and a back-end pass (associate, iSAM2) that re-solves cheaply from that cache."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from contextlib import closing
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from slam.associate import AssociationSettings, LandmarkMap, NearestNeighbourAssociator, observation_covariance
from slam.backend import BackendSettings, ISAM2Backend, Repair, batch_solve
from slam.detect import Detector
from slam.fileio import temporary_sibling
from slam.geometry import between, compose, matrix_to_quat
from slam.segment import ObservationSettings, Segmenter, observe, plausible_range
from slam.sources import Sequence, frames_ahead
from slam.types import Association, Cluster, Detection, FrameRecord, Observation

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
                 cache_dir: Path | None = None, progress: bool = True) -> FrontEnd:
    """Detect, segment and observe every frame, or load the cached result of an identical pass."""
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
class Landmark:
    id: int
    label: str
    position: np.ndarray
    covariance: np.ndarray
    observations: int
    first_frame: int

    def as_dict(self) -> dict:
        return {"id": self.id, "label": self.label, "position": [round(float(v), 6) for v in self.position],
                "covariance": [[round(float(v), 9) for v in row] for row in self.covariance],
                "observations": self.observations, "first_frame": self.first_frame}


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


def solve(frontend: FrontEnd, association: AssociationSettings | None = None,
          backend: BackendSettings | None = None, progress: bool = False) -> Solution:
    """Associate and solve frame by frame with iSAM2 over the front-end's records."""
    frontend = confident(frontend, (association or AssociationSettings()).min_confidence)
    associator = NearestNeighbourAssociator(association)
    isam = ISAM2Backend(backend)
    landmarks = LandmarkMap()
    counts: dict[int, int] = {}
    first: dict[int, int] = {}
    out: list[FrameRecord] = []
    estimate = None
    next_id = 0
    for r in tqdm(frontend.records, desc="back-end", unit="frame", disable=not progress):
        if estimate is None:
            delta, guess = None, r.odometry
        else:
            delta = between(out[-1].odometry, r.odometry)[0]
            guess = compose(estimate, delta)[0]
        if associator.settings.mahalanobis and landmarks.ids:
            landmarks.covariances = isam.landmark_covariances()
        assocs = associator.associate(r.observations, guess, landmarks, next_id)
        estimate = isam.add_frame(delta, guess, r.observations, assocs, weak=r.odometry_failure is not None)
        if isam.dropped:  # a repair took these observations out of the graph: they are not associated either
            assocs = [a for a in assocs if a.landmark not in isam.dropped]
        if isam.removed & set(landmarks.ids):  # ... and left these landmarks with no observation at all
            keep = [j for j, k in enumerate(landmarks.ids) if k not in isam.removed]
            landmarks.ids, landmarks.labels = [landmarks.ids[j] for j in keep], [landmarks.labels[j] for j in keep]
            landmarks.positions = isam.landmark_positions()
        for a in assocs:
            counts[a.landmark] = counts.get(a.landmark, 0) + 1
            if a.new:
                first[a.landmark] = r.index
                landmarks.ids.append(a.landmark)
                landmarks.labels.append(r.observations[a.observation].label)
                next_id = a.landmark + 1
        seen: dict[int, np.ndarray] = {}
        if assocs:
            landmarks.positions = isam.landmark_positions()
            index = {k: j for j, k in enumerate(landmarks.ids)}
            seen = {a.landmark: landmarks.positions[index[a.landmark]].copy() for a in assocs}
        out.append(replace(r, associations=assocs, estimate=estimate, landmarks=seen))
    positions, covs = isam.landmark_positions(), isam.landmark_covariances()
    final = [Landmark(k, landmarks.labels[j], positions[j], covs[j], counts[k], first[k]) for j, k in enumerate(landmarks.ids)]
    settings = {"associator": associator.settings_dict(), "backend": isam.settings_dict()}
    return Solution(out, isam.trajectory(), final, settings, isam.pose_covariances(), isam.repairs)


def resolve(frontend: FrontEnd, poses: np.ndarray, association: AssociationSettings | None = None,
            backend: BackendSettings | None = None, covariances: bool = False) -> Solution:
    """Fast re-solve for live tuning: re-associate every frame seen from `poses` (a previous
    solution's trajectory), then solve the whole graph in one batch.

    Landmark positions during association are running means of their observed points. This is an
    approximation of `solve` (which re-associates against iSAM2's estimate as it goes); the tests
    check that both give close ATEs. Each record's `estimate` is the batch pose.
    """
    association = association or AssociationSettings()
    settings = backend or BackendSettings()
    frontend = confident(frontend, association.min_confidence)
    associator = NearestNeighbourAssociator(association)
    records = frontend.records
    odometry = np.array([r.odometry for r in records])
    landmarks = LandmarkMap()
    # Running sums of each landmark's observed points, one row per landmark in the order made, and (for
    # Mahalanobis gating) of their covariances: the mean of n points has (sum of covariances) / n^2.
    sums, counts = np.zeros((64, 2)), np.zeros(64)
    gating = association.mahalanobis
    cov_sums = np.zeros((64, 2, 2))
    scale2 = settings.measurement_scale ** 2
    row: dict[int, int] = {}
    first: dict[int, int] = {}
    all_assocs: list[list] = []
    next_id = 0
    for r, pose in zip(records, poses, strict=True):
        assocs = associator.associate(r.observations, pose, landmarks, next_id)
        for a in assocs:
            point = r.observations[a.observation].point_in(pose)
            if a.new:
                if len(row) == len(counts):
                    sums, counts = np.vstack([sums, np.zeros_like(sums)]), np.concatenate([counts, np.zeros_like(counts)])
                    cov_sums = np.concatenate([cov_sums, np.zeros_like(cov_sums)])
                row[a.landmark] = len(row)
                landmarks.ids.append(a.landmark)
                landmarks.labels.append(r.observations[a.observation].label)
                first[a.landmark] = r.index
                next_id = a.landmark + 1
            sums[row[a.landmark]] += point
            counts[row[a.landmark]] += 1
            if gating:
                cov_sums[row[a.landmark]] += scale2 * observation_covariance(r.observations[a.observation], pose)
        if assocs:
            n = len(row)
            landmarks.positions = sums[:n] / counts[:n, None]
            if gating:
                landmarks.covariances = cov_sums[:n] / (counts[:n] ** 2)[:, None, None]
        all_assocs.append(assocs)
    counts = {k: int(counts[row[k]]) for k in landmarks.ids}
    sums = {k: sums[row[k]] for k in landmarks.ids}
    guess = {k: sums[k] / counts[k] for k in landmarks.ids}
    weak = np.array([r.odometry_failure is not None for r in records[1:]], dtype=bool)
    batch = batch_solve(between(odometry[:-1], odometry[1:]), odometry[0], poses, [r.observations for r in records],
                        all_assocs, guess, settings, covariances=covariances, weak=weak)
    trajectory, positions, covs = batch.poses, batch.landmarks, batch.covariances
    # A landmark a repair left unobserved is gone from the map, and so are its associations.
    out = [replace(r, associations=[x for x in a if x.landmark in positions], estimate=trajectory[i],
                   landmarks={x.landmark: positions[x.landmark] for x in a if x.landmark in positions})
           for i, (r, a) in enumerate(zip(records, all_assocs, strict=True))]
    nan = np.full((2, 2), np.nan)
    final = [Landmark(k, landmarks.labels[j], positions[k], covs.get(k, nan), counts[k], first[k])
             for j, k in enumerate(landmarks.ids) if k in positions]
    return Solution(out, trajectory, final, {"associator": associator.settings_dict(),
                                             "backend": {"name": "batch-lm", **asdict(settings)}}, repairs=batch.repairs)
