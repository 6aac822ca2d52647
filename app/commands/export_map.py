"""`slamscope export-map`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT, checked
from slam.limits import VOXEL


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-map", help="a run's map along one of its trajectories: landmarks re-estimated from "
                       "their observations and a voxel-downsampled depth cloud (PLY, JSON)")
    p.add_argument("run", type=Path, help="run folder (what 'slamscope run --out' wrote)")
    p.add_argument("--trajectory", choices=("estimate", "corrected", "odometry", "groundtruth"), default="estimate")
    p.add_argument("--out", type=Path, required=True, help="folder to write map.ply, landmarks.ply and map.json")
    p.add_argument("--voxel", type=checked(VOXEL), default=0.05, help="voxel size of the cloud, metres (default 0.05)")
    p.add_argument("--every", type=COUNT, default=10, help="depth frames for the cloud: every Nth (default 10)")
    p.add_argument("--model", type=Path, help="--trajectory corrected without RUNDIR/corrected.txt: correct "
                   "estimate.txt with this checkpoint (default: the shipped model for --world)")
    p.add_argument("--world", default="paper-room", help="which shipped model: paper-room or pioneer")
    p.add_argument("--force", action="store_true", help="with --model: apply it even to a run of another robot than the "
                   "one it learned (refused otherwise)")
    p.add_argument("--sequence", type=Path, help="where the run's sequence is now, if it has moved")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.exports.map import export_run_map
    from slam.core.progress import SILENT, TERMINAL

    result = export_run_map(args.run, args.trajectory, args.out, args.voxel, args.every, args.model, args.world,
                            args.sequence, SILENT if args.quiet else TERMINAL, args.force)
    if result.note:
        print(result.note)
    observations = sum(lm.observations for lm in result.landmarks)
    print(f"{len(result.landmarks)} landmarks re-estimated along {args.trajectory} from {observations} observations; "
          f"cloud of {result.cloud_points} points from {result.cloud_frames} depth frames (voxel {args.voxel} m)")
    for name, what in (("estimate", "the run's own landmarks"), ("reprojected", f"re-estimated along {args.trajectory}")):
        if name in result.errors:
            e = result.errors[name]
            print(f"landmarks vs true objects, {what}: mean {e['mean']:.3f} m, median {e['median']:.3f} m "
                  f"({e['landmarks_scored']} landmarks seen 3+ times)")
    cloud = result.summary.get("cloud_error")
    if cloud:
        sides = ", ".join(f"{name} {cloud[name]:.3f} m" for name in dict.fromkeys(("estimate", args.trajectory)) if name in cloud)
        print(f"cloud vs the ground truth's cloud of the same {cloud['frames']} depth frames (mean distance): {sides}")
    print(f"wrote {args.out}")
    return 0
