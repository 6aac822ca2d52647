"""The run folder (what `slamscope run --out` writes), read and written in one place: estimate.txt,
odometry.txt, groundtruth.txt (robot base, TUM format), landmarks.json, records/ (slam.io.records),
pose_covariances.npy, settings.json and metrics.json."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from slam.core.errors import InputError
from slam.core.geometry import wrap_angle, yaw_poses
from slam.core.sequence import Sequence
from slam.core.trajectory import TumTrajectory, ground_truth_tum, planar_tum
from slam.core.types import FrameRecord, Landmark, Solution
from slam.io.formats import format_tum_trajectory, match_stamps, read_json, read_tum_trajectory, to_json
from slam.io.outputs import OutputKind, atomic_directory, register_output
from slam.io.records import load_records, save_records

RUN = register_output(OutputKind("run", "a run folder", ("settings.json", "metrics.json", "estimate.txt")))
TRAJECTORIES = {"estimate": "estimate.txt", "odometry": "odometry.txt", "groundtruth": "groundtruth.txt",
                "corrected": "corrected.txt"}
STAMP_MATCH = 1e-3  # seconds: the run's files write stamps to the microsecond
# Metres and radians: a run's records hold the sequence's poses rounded to 1e-6; odometry noise and other
# trajectories differ by far more.
POSE_MATCH = 1e-4


# The trajectory files' headers (what each holds).
HEADERS = {"estimate": "slamscope iSAM2 estimate: robot base in the world", "odometry": "odometry used by the run: robot base",
           "groundtruth": "ground truth at the frames: robot base in the world"}


@dataclass
class Run:
    """A finished run: its records (one per frame), settings, metrics, final landmarks and trajectories
    (robot base, TUM format). Read back from its folder (`open_run`: the trajectories from their files,
    on first use), or made in memory from a solution (`Run.of_solution`) as its folder would hold it."""

    path: Path | None  # its folder (None: in memory)
    records: list[FrameRecord]
    settings: dict
    metrics: dict
    landmarks: list[Landmark]  # landmarks.json (the solution's), as written
    trajectories: dict[str, TumTrajectory] = field(default_factory=dict)  # by TRAJECTORIES' names, as read or made

    @classmethod
    def of_solution(cls, solution: Solution, settings: dict, metrics: dict, corrected: np.ndarray | None = None) -> Run:
        """The run `write_run_folder` would write of `solution` (and `corrected`, planar poses a model made)."""
        trajectories = solution_trajectories(solution)
        if corrected is not None:
            trajectories["corrected"] = planar_tum(solution.stamps, corrected)
        return cls(None, solution.records, settings, metrics, solution.landmarks, trajectories)

    @property
    def where(self) -> str:
        return str(self.path) if self.path is not None else "the run"

    @property
    def stamps(self) -> np.ndarray:
        return np.array([r.stamp for r in self.records])

    def has(self, trajectory: str) -> bool:
        return trajectory in self.trajectories or (self.path is not None and (self.path / TRAJECTORIES[trajectory]).is_file())

    def trajectory(self, name: str) -> TumTrajectory:
        """One of the run's trajectories (base frame) as written."""
        if name not in TRAJECTORIES:
            raise InputError(f"unknown trajectory {name!r}; expected one of {', '.join(TRAJECTORIES)}")
        if name not in self.trajectories:
            if not self.has(name):
                raise InputError(f"{self.where}: no {TRAJECTORIES[name]}; the run has no {name} trajectory")
            assert self.path is not None
            self.trajectories[name] = read_tum_trajectory(self.path / TRAJECTORIES[name])
        return self.trajectories[name]

    def poses(self, name: str) -> np.ndarray:
        """(N,3) planar base poses of a trajectory at the run's frames, nan where it has none."""
        return poses_at_frames(self.trajectory(name), self.stamps)

    @property
    def in_world_frame(self) -> bool:
        """Whether the run's own trajectories live in the world frame (a simulated run from its true start)."""
        return self.metrics.get("alignment") == "none"

    def check_sequence(self, sequence: Sequence, where: Path) -> None:
        """Refuse a sequence the run was not made from, by the data itself: at every frame of the run the
        sequence's stamp, wheel odometry and ground truth must be what the run recorded. A moved or
        copied sequence passes; another simulation with the same frame times (every simulated sequence
        starts at t = 0, 30 Hz) differs in its odometry noise and trajectory, and is refused."""
        index = np.array([r.index for r in self.records])

        def refuse(frame: int, what: str) -> InputError:
            return InputError(f"{where}: does not match the run {self.where} (at its frame {frame} {what}); "
                              "expected the sequence the run was made from")

        if len(sequence) <= index.max():
            raise refuse(int(index.max()), f"the sequence has only {len(sequence)} frames")
        stamps = np.asarray(sequence.stamps)[index]
        off = np.abs(stamps - self.stamps) > STAMP_MATCH
        if off.any():
            k = int(np.argmax(off))
            raise refuse(int(index[k]), f"the sequence is at t = {stamps[k]:.6f}, the run at t = {self.stamps[k]:.6f}")
        # The pipeline uses the sequence's wheel odometry whenever it has one (visual odometry otherwise),
        # so a run's odometry is the sequence's, copied, at each frame.
        pairs = []
        if sequence.odometry is not None:
            pairs.append(("odometry", np.array([r.odometry for r in self.records]), np.asarray(sequence.odometry)[index]))
        if sequence.ground_truth is not None:
            ran = [k for k, r in enumerate(self.records) if r.ground_truth is not None]
            pairs.append(("ground truth", np.array([self.records[k].ground_truth for k in ran]).reshape(-1, 3),
                          np.asarray(sequence.ground_truth)[index[ran]]))
        for what, recorded, here in pairs:
            diff = np.abs(recorded - here)
            diff[:, 2] = np.abs(wrap_angle(recorded[:, 2] - here[:, 2]))
            off = ~(diff <= POSE_MATCH).all(axis=1)  # nan (no pose there in the sequence) is a mismatch too
            if off.any():
                k = int(np.argmax(off))
                frame = int(index[k]) if what == "odometry" else int(index[ran[k]])
                raise refuse(frame, f"its {what} is {_pose(here[k])}, the run's {_pose(recorded[k])}")


def _pose(p: np.ndarray) -> str:
    return f"({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f})"


def is_run_folder(path: str | Path) -> bool:
    """Whether `path` looks like a run folder (what the app opens as one; open_run checks the rest)."""
    return (Path(path) / "settings.json").is_file() and (Path(path) / "estimate.txt").is_file()


def open_run(path: str | Path) -> Run:
    path = Path(path)
    if not path.is_dir():
        raise InputError(f"{path}: run folder not found")
    missing = [n for n in ("estimate.txt", "settings.json", "records/frames.jsonl", "records/clusters.npz")
               if not (path / n).is_file()]
    if missing:
        raise InputError(f"{path}: not a run folder (no {', '.join(missing)}); expected what 'slamscope run --out' writes")
    try:
        records = load_records(path / "records")
    except (OSError, ValueError, KeyError) as e:
        raise InputError(f"{path / 'records'}: cannot read the run's records ({type(e).__name__}: {e})") from None
    if not records:
        raise InputError(f"{path / 'records'}: the run has no frames")
    metrics = read_json(path / "metrics.json") if (path / "metrics.json").is_file() else {}
    landmarks = read_landmarks(path / "landmarks.json") if (path / "landmarks.json").is_file() else []
    return Run(path, records, read_json(path / "settings.json"), metrics, landmarks)


def read_landmarks(path: Path) -> list[Landmark]:
    """A run's landmarks.json (what slam.run.write_run writes: Landmark.as_dict of each), or one InputError."""
    try:
        return [Landmark.from_dict(d) for d in read_json(path).get("landmarks", [])]
    except (AttributeError, KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: expected a 'landmarks' list of id, label, position, covariance, observations "
                         f"and first_frame ({type(e).__name__}: {e})") from None


def poses_at_frames(traj: TumTrajectory, stamps: np.ndarray) -> np.ndarray:
    """Planar poses of a base-frame TUM trajectory at `stamps`, nan at the stamps it has no pose for."""
    out = np.full((len(stamps), 3), np.nan)
    i_frame, i_traj = match_stamps(stamps, traj.stamps, STAMP_MATCH)
    out[i_frame] = yaw_poses(traj.xyz[i_traj], traj.quat[i_traj])
    return out


def sequence_location(sequence: Sequence) -> str:
    """What a run folder records as its sequence: where it was read from (absolute, so that the run opens
    from any working folder), else its name."""
    return os.path.abspath(sequence.path) if sequence.path is not None else sequence.name


def stored_path(folder: Path, value: str) -> Path:
    """A path a file in `folder` holds (a run's settings.json, a session): absolute as it is; a relative
    one from `folder` where it is there, else from the working folder (what runs wrote before they
    stored absolute paths: they open from where they were made, as they always did)."""
    path = Path(value).expanduser()
    if path.is_absolute() or not (folder / path).exists():
        return path
    return folder / path


def solution_trajectories(solution: Solution) -> dict[str, TumTrajectory]:
    """The trajectories a run folder holds of a solution: estimate, odometry and, where the records
    have one, the ground truth at the frames."""
    stamps = solution.stamps
    out = {"estimate": planar_tum(stamps, solution.trajectory), "odometry": planar_tum(stamps, solution.odometry)}
    gt = ground_truth_tum(solution.records)
    if gt is not None:
        out["groundtruth"] = gt
    return out


def write_run_folder(out: Path, solution: Solution, sequence: Sequence, settings: dict, metrics: dict) -> None:
    """A run folder of `solution`, atomically (slam.io.outputs): `settings` as settings.json holds them
    (the run settings and the solution's own) beside the sequence's location, `metrics` as metrics.json."""
    with atomic_directory(out, RUN, [sequence.path]) as tmp:
        for name, trajectory in solution_trajectories(solution).items():
            (tmp / TRAJECTORIES[name]).write_text(format_tum_trajectory(trajectory, HEADERS[name]))
        (tmp / "landmarks.json").write_text(to_json({"landmarks": [lm.as_dict() for lm in solution.landmarks]}))
        save_records(solution.records, tmp / "records")
        if solution.pose_covariances is not None:
            np.save(tmp / "pose_covariances.npy", solution.pose_covariances)
        (tmp / "settings.json").write_text(to_json({"sequence": sequence_location(sequence), **settings}))
        (tmp / "metrics.json").write_text(to_json(metrics))
