"""`slamscope correct`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from slam.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("correct", help="correct a planar trajectory (TUM format) with a trained model")
    p.add_argument("estimate", type=Path)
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
    from slam.fileio import (
        CORRECTED_HEADER,
        TumTrajectory,
        check_output,
        format_tum_trajectory,
        read_tum_trajectory,
        write_output_text,
    )
    from slam.geometry import yaw_poses, yaw_quat

    args.model = model_path(args.model or args.world)
    inputs = [args.estimate, args.model, args.model.with_suffix(".json")]
    check_output(args.out, "corrected", inputs)
    trained = load_checkpoint(args.model)
    settings = trained.settings
    est = read_tum_trajectory(args.estimate)
    planar = yaw_poses(est.xyz, est.quat)
    try:
        fixed = trained.correct(planar, bf16=args.bf16)
    except InputError as e:
        raise InputError(f"{args.estimate}: {e}") from None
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
