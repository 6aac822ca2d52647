"""Correcting with a trained model, in one place: a model by name (load_model), planar poses
(correct_poses), a TUM trajectory (correct_trajectory: z kept, the heading's quaternion from the
corrected yaw), the app's solution and a run folder with their own context (correct_solution,
correct_run), and the corrected trajectory as a file (CORRECTED, write_corrected; correct_file, the
`correct` command's whole job)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from model.checkpoint import load_checkpoint
from model.dataset import run_context, run_folder_context
from model.robot import robot_check, run_folder_robot
from model.settings import Trained
from model.shipped import model_path
from model.stream import correct_stream
from model.windowed import correct_windowed
from slam.core.errors import InputError, warn
from slam.core.geometry import yaw_poses, yaw_quat
from slam.core.trajectory import TumTrajectory, ground_robot_problem
from slam.core.types import Solution
from slam.io.formats import format_tum_trajectory, read_tum_trajectory
from slam.io.outputs import OutputKind, check_output, register_output, starts_with, write_output_text
from slam.io.runfolder import Run, open_run, poses_at_frames

CORRECTED_HEADER = "corrected by "
# A corrected trajectory is a TUM file whose first comment says what corrected it.
CORRECTED = register_output(OutputKind("corrected", "a corrected trajectory",
                                       recognise=starts_with(f"# {CORRECTED_HEADER}".encode()), is_file=True))


def load_model(name: str) -> Trained | None:
    """A correction model by name: "none" (None), a shipped model's name, or a checkpoint path
    (model.shipped.model_path), loaded now, so that a missing or damaged one is one InputError before
    anything uses it."""
    return None if name == "none" else load_checkpoint(model_path(name))


def correct_poses(trained: Trained, poses: np.ndarray, context: dict | None = None, bf16: bool = False, *,
                  gain: float | None = None) -> np.ndarray:
    """Planar (N,3) poses corrected by the model, with its fitted gain unless `gain` is given;
    `context`: the run's (model.dataset.CONTEXT), for a model that reads some; `bf16`: a windowed
    network run in bfloat16."""
    settings = trained.settings if gain is None else replace(trained.settings, gain=gain)
    if bf16 and settings.encoding == "increments":
        raise InputError("bfloat16 is for models that correct each pose on its own: this one integrates its corrected "
                         "motions, so bfloat16's rounding adds up to centimetres within a few hundred poses; run it in "
                         "float32 (drop --bf16)")
    correct = correct_stream if settings.form == "stream" else correct_windowed
    return correct(trained.model, settings, trained.normaliser, poses, bf16=bf16, context=context)


def correct_trajectory(trained: Trained, est: TumTrajectory, context: dict | None = None,
                       bf16: bool = False) -> TumTrajectory:
    """A base-frame TUM trajectory corrected in the plane: z kept from `est`, the quaternion the
    corrected yaw's."""
    problem = ground_robot_problem(est.stamps, est.xyz[:, :2])
    if problem:
        raise InputError(problem)
    fixed = correct_poses(trained, yaw_poses(est.xyz, est.quat), context, bf16)
    if not np.isfinite(fixed).all():  # never written: a trajectory of nan rows is no correction
        k = int(np.argmax(~np.isfinite(fixed).all(axis=1)))
        raise InputError(f"the model's correction is not finite at pose {k} (t = {est.stamps[k]:.6f})")
    return TumTrajectory(est.stamps, np.column_stack([fixed[:, :2], est.xyz[:, 2]]), yaw_quat(fixed[:, 2]))


def correct_solution(trained: Trained, solution: Solution) -> np.ndarray:
    """A solution's trajectory corrected, with the run's own context (its records and pose
    covariances) for a model that reads some."""
    context = run_context(solution.records, solution.pose_covariances) if trained.settings.context else None
    return correct_poses(trained, solution.trajectory, context)


def correct_run(trained: Trained, run: Run, bf16: bool = False) -> TumTrajectory:
    """A run folder's estimate.txt corrected, with the run folder's context for a model that reads
    some; what goes wrong is one InputError naming estimate.txt."""
    est = run.trajectory("estimate")
    context = run_folder_context(run, len(est.stamps)) if trained.settings.context else None
    if context and "odometry" in context:
        problem = ground_robot_problem(run.stamps, context["odometry"][:, :2])
        if problem:
            raise InputError(f"{run.path / 'records'}: its wheel odometry's {problem}")
    try:
        return correct_trajectory(trained, est, context, bf16)
    except InputError as e:
        raise InputError(f"{run.path / 'estimate.txt'}: {e}") from None


def corrected_header(model_name: str, trained: Trained) -> str:
    """A corrected trajectory's first comment: what corrected it (CORRECTED recognises it)."""
    return f"{CORRECTED_HEADER}{model_name} ({trained.describe()})"


def write_corrected(path: str | Path, traj: TumTrajectory, header: str, inputs) -> None:
    """A corrected trajectory as a TUM file, by the safe writer (never over an input or a file of
    another kind); `header` from corrected_header."""
    write_output_text(path, CORRECTED, format_tum_trajectory(traj, header), inputs)


@dataclass
class CorrectedFile:
    """What correct_file wrote: the trajectory, and the checkpoint and model that corrected it."""

    trajectory: TumTrajectory
    checkpoint: Path
    trained: Trained
    note: str | None = None  # model.robot.robot_check's line: the run's robot unknown, or forced

    @property
    def corrected(self) -> int:
        """How many of the poses the model changed (those before its first corrected one stay)."""
        return max(0, len(self.trajectory) - self.trained.first_corrected)


def run_robot_check(name: str, trained: Trained, run: Run, force: bool = False,
                    sequence: Path | None = None) -> str | None:
    """model.robot.robot_check of a model against a run folder's robot (its settings.json's sequence,
    or `sequence` where it has moved, and preset): refused where the robot differs (unless `force`),
    else the line to say, if any."""
    robot, unknown = run_folder_robot(run.settings, sequence)
    return robot_check(name, trained.metadata, robot, run.where, unknown, force)


def correct_file(estimate: Path, out: Path, model: str | Path, odometry: Path | None = None,
                 bf16: bool = False, force: bool = False) -> CorrectedFile:
    """`slamscope correct`: a TUM estimate (with the wheel odometry of `odometry`, for a model that
    reads it) or a run folder's (with the run's context) corrected by `model` (a shipped model's name
    or a checkpoint) into the file `out`, checked before the model is loaded; the model is refused
    for a run of another robot than the one it learned, unless `force` (model.robot)."""
    checkpoint = model_path(model)
    run_folder = estimate.is_dir()
    if run_folder and odometry is not None:  # never left unread without a word
        raise InputError(f"--odometry {odometry}: a run folder brings its own wheel odometry (its records); drop "
                         f"--odometry, or correct {estimate / 'estimate.txt'} with it")
    # A run folder's files, not the folder: its corrected.txt (what export-map reads) is an output.
    read = [estimate / "estimate.txt", estimate / "odometry.txt", estimate / "records"] if run_folder else [estimate, odometry]
    inputs = [*read, checkpoint, checkpoint.with_suffix(".json")]
    check_output(out, CORRECTED, inputs)
    trained = load_checkpoint(checkpoint)
    label = str(model) if checkpoint.name != Path(str(model)).name else checkpoint.name  # a shipped one by its name
    if run_folder:
        run = open_run(estimate)
        note = run_robot_check(label, trained, run, force)
        traj = correct_run(trained, run, bf16)
    else:
        note = robot_check(label, trained.metadata, None, str(estimate),
                           "a TUM trajectory does not say which robot made it", force)
        est = read_tum_trajectory(estimate)
        problem = ground_robot_problem(est.stamps, est.xyz[:, :2])
        if problem:
            raise InputError(f"{estimate}: {problem}")
        context = _odometry_context(odometry, est.stamps, estimate) if trained.settings.context else None
        if odometry is not None and not context:
            warn(f"--odometry {odometry}: not used: {checkpoint.name} reads no odometry, only the estimate")
        try:
            traj = correct_trajectory(trained, est, context, bf16)
        except InputError as e:
            hint = "" if odometry else " (pass a run folder, or --odometry)"
            raise InputError(f"{estimate}: {e}{hint}") from None
    write_corrected(out, traj, corrected_header(checkpoint.name, trained), inputs)
    return CorrectedFile(traj, checkpoint, trained, note)


def _odometry_context(odometry: Path | None, stamps: np.ndarray, estimate: Path) -> dict:
    """The context of a TUM estimate: the wheel odometry of the file `odometry` at its stamps (none
    without one)."""
    if odometry is None:
        return {}
    poses = poses_at_frames(read_tum_trajectory(odometry), stamps)
    missing = int(np.isnan(poses).any(axis=1).sum())
    if missing:
        raise InputError(f"--odometry {odometry}: no pose within a millisecond of {missing} of the estimate's "
                         f"{len(stamps)} stamps; expected the odometry at every stamp of {estimate}")
    problem = ground_robot_problem(stamps, poses[:, :2])
    if problem:
        raise InputError(f"--odometry {odometry}: {problem}")
    return {"odometry": poses}
