"""`slamscope export-map`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT, POSITIVE
from slam.core.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-map", help="a run's map along one of its trajectories: landmarks re-estimated from "
                       "their observations and a voxel-downsampled depth cloud (PLY, JSON)")
    p.add_argument("run", type=Path, help="run folder (what 'slamscope run --out' wrote)")
    p.add_argument("--trajectory", choices=("estimate", "corrected", "odometry", "groundtruth"), default="estimate")
    p.add_argument("--out", type=Path, required=True, help="folder to write map.ply, landmarks.ply and map.json")
    p.add_argument("--voxel", type=POSITIVE, default=0.05, help="voxel size of the cloud, metres (default 0.05)")
    p.add_argument("--every", type=COUNT, default=10, help="depth frames for the cloud: every Nth (default 10)")
    p.add_argument("--model", type=Path, help="--trajectory corrected without RUNDIR/corrected.txt: correct "
                   "estimate.txt with this checkpoint (default: the shipped model for --world)")
    p.add_argument("--world", default="paper-room", help="which shipped model: paper-room or pioneer")
    p.add_argument("--sequence", type=Path, help="where the run's sequence is now, if it has moved")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _corrected_poses(run, args: argparse.Namespace) -> tuple:
    """The run's estimate corrected by a model, at its frames, and where they came from."""
    import numpy as np

    from model.shipped import model_path
    from model.train import load_checkpoint
    from slam.core.geometry import yaw_poses, yaw_quat
    from slam.core.trajectory import TumTrajectory
    from slam.io.runfolder import poses_at_frames

    try:
        args.model = model_path(args.model or args.world)
    except InputError as e:
        raise InputError(f"{run.path}: no corrected.txt to map along, and {e} (or write corrected.txt with "
                         "'slamscope correct')") from None
    trained = load_checkpoint(args.model)
    est = run.trajectory("estimate")
    context = None
    if trained.settings.context:
        from model.dataset import run_folder_context

        context = run_folder_context(run, len(est.stamps))
    try:
        fixed = trained.correct(yaw_poses(est.xyz, est.quat), context=context)
    except InputError as e:
        raise InputError(f"{run.path / 'estimate.txt'}: {e}") from None
    traj = TumTrajectory(est.stamps, np.column_stack([fixed[:, :2], np.zeros(len(fixed))]), yaw_quat(fixed[:, 2]))
    return poses_at_frames(traj, run.stamps), f"estimate.txt corrected by {args.model}"


def run(args: argparse.Namespace) -> int:
    from slam.io.outputs import check_output
    from slam.io.runfolder import open_run
    from slam.mapping import export_map

    check_output(args.out, "map", [args.run, args.sequence])
    run = open_run(args.run)
    poses, source = None, None
    if args.trajectory == "corrected" and not run.has("corrected"):
        poses, source = _corrected_poses(run, args)
    result = export_map(run, args.trajectory, args.out, args.voxel, args.every, poses, source, args.sequence,
                        progress=not args.quiet)
    observations = sum(lm.observations for lm in result.landmarks)
    print(f"{len(result.landmarks)} landmarks re-estimated along {args.trajectory} from {observations} observations; "
          f"cloud of {result.cloud_points} points from {result.cloud_frames} depth frames (voxel {args.voxel} m)")
    for name, what in (("estimate", "the run's own landmarks"), ("reprojected", f"re-estimated along {args.trajectory}")):
        if name in result.errors:
            e = result.errors[name]
            print(f"landmarks vs true objects, {what}: mean {e['mean']:.3f} m, median {e['median']:.3f} m "
                  f"({e['landmarks_scored']} landmarks seen 3+ times)")
    print(f"wrote {args.out}")
    return 0
