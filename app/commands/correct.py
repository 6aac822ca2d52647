"""`slamscope correct`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from slam.core.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("correct", help="correct a planar trajectory (TUM format) with a trained model")
    p.add_argument("estimate", type=Path, help="a TUM trajectory, or a run folder ('slamscope run --out': its "
                   "estimate.txt, with the run's context for a model that reads some; RUN/corrected.txt is a fine --out)")
    p.add_argument("--odometry", type=Path, help="the wheel odometry as a TUM trajectory at the estimate's stamps, for "
                   "a model that reads it beside a TUM estimate (a run folder brings its own)")
    p.add_argument("--model", type=Path, help="checkpoint (.pt, with its .json beside it) or a shipped model's name; "
                   "default: the shipped model for --world")
    p.add_argument("--world", default="paper-room", help="which shipped model: paper-room or pioneer")
    p.add_argument("--bf16", action="store_true", help="run a windowed network in bfloat16 (faster on CPUs with AMX; ~mm "
                   "changes); models that integrate their motions (the shipped ones) run in float32")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from model.shipped import model_path
    from model.train import load_checkpoint
    from slam.core.geometry import yaw_poses, yaw_quat
    from slam.core.trajectory import TumTrajectory
    from slam.io.formats import CORRECTED_HEADER, format_tum_trajectory, read_tum_trajectory
    from slam.io.outputs import check_output, write_output_text

    args.model = model_path(args.model or args.world)
    run_folder = args.estimate.is_dir()
    source = args.estimate / "estimate.txt" if run_folder else args.estimate
    # A run folder's files, not the folder: its corrected.txt (what export-map reads) is an output.
    read = [source, args.estimate / "odometry.txt", args.estimate / "records"] if run_folder else [source, args.odometry]
    inputs = [*read, args.model, args.model.with_suffix(".json")]
    check_output(args.out, "corrected", inputs)
    trained = load_checkpoint(args.model)
    settings = trained.settings
    if run_folder:
        from slam.io.runfolder import open_run

        run = open_run(args.estimate)
        est = run.trajectory("estimate")
    else:
        est = read_tum_trajectory(args.estimate)
    context = None
    if settings.context:
        context = _context(args, est.stamps, run if run_folder else None)
    planar = yaw_poses(est.xyz, est.quat)
    try:
        fixed = trained.correct(planar, bf16=args.bf16, context=context)
    except InputError as e:
        hint = "" if run_folder or args.odometry else " (pass a run folder, or --odometry)"
        raise InputError(f"{source}: {e}{hint}") from None
    xyz = np.column_stack([fixed[:, :2], est.xyz[:, 2]])
    header = f"{CORRECTED_HEADER}{args.model.name} ({trained.describe()})"
    write_output_text(args.out, "corrected", format_tum_trajectory(TumTrajectory(est.stamps, xyz, yaw_quat(fixed[:, 2])),
                                                                   header), inputs)
    print(f"corrected {max(0, len(fixed) - trained.first_corrected)} of {len(fixed)} poses; wrote {args.out}")
    if settings.gain < 1.0:
        tail = "; so it leaves the poses as they are)" if settings.gain == 0 else ")"
        print(f"note: {args.model.name} applies {settings.gain:.0%} of its network's correction (the share that "
              f"did best on its validation trajectories{tail}")
    return 0


def _context(args: argparse.Namespace, stamps, run) -> dict:
    """The run's context at the estimate's poses: a run folder's (model.dataset.run_folder_context), or
    the odometry of --odometry."""
    import numpy as np

    from slam.io.formats import read_tum_trajectory
    from slam.io.runfolder import poses_at_frames

    if run is not None:
        from model.dataset import run_folder_context

        return run_folder_context(run, len(stamps))
    if args.odometry is None:
        return {}
    odometry = poses_at_frames(read_tum_trajectory(args.odometry), stamps)
    missing = int(np.isnan(odometry).any(axis=1).sum())
    if missing:
        raise InputError(f"--odometry {args.odometry}: no pose within a millisecond of {missing} of the estimate's "
                         f"{len(stamps)} stamps; expected the odometry at every stamp of {args.estimate}")
    return {"odometry": odometry}
