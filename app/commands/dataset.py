"""`slamscope dataset`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT, SYSTEMATIC_ERROR, ZERO_OR_MORE, integer
from app.commands.common import add_error_sources, error_sources
from slam.core.errors import InputError
from slam.presets import PRESETS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("dataset", help="simulate trajectories and run SLAM on them: (estimate, ground truth) pairs")
    p.add_argument("--world", default="paper-room")
    p.add_argument("--trajectory", default="mixed", help="loop, random or mixed (both in turn)")
    p.add_argument("--trajectory-from", action="append", default=[], metavar="FILE",
                   help="real ground truths to drive along, in turn (repeatable; use with --world around)")
    p.add_argument("--count", type=COUNT, default=18)
    p.add_argument("--frames", type=integer(2), default=1200)
    p.add_argument("--seed", type=ZERO_OR_MORE, default=100)
    p.add_argument("--workers", type=COUNT, default=2)
    p.add_argument("--wheelbase-error", type=SYSTEMATIC_ERROR, help="systematic odometry error (default 0.03)")
    p.add_argument("--wheel-radius-error", type=SYSTEMATIC_ERROR, help="systematic odometry error (default 0.01)")
    p.add_argument("--preset", choices=PRESETS, help="simulate and run each trajectory with this preset (see simulate, run)")
    add_error_sources(p)
    p.add_argument("--self-calibrate", action="store_true", help="SLAM with the wheels' self-calibration "
                   "(run --self-calibrate) on every trajectory")
    p.add_argument("--plain-out", type=Path, help="with --self-calibrate: also write the plain SLAM of the same "
                   "simulations and front-ends (without self-calibration) as a dataset here")
    p.add_argument("--cache-dir", type=Path, help="keep each trajectory's front-end in this cache (as run's), so that a "
                   "dataset of the same simulations with other back-end settings re-solves without re-rendering")
    p.add_argument("--full-render", action="store_true", help="a ray per pixel, as simulate renders (about 10x the CPU time); "
                   "default: a ray per 3 x 3 pixels, which keeps the observations' errors (README)")
    p.add_argument("--address", help="make the trajectories as tasks on an existing Ray cluster (e.g. auto or "
                   "ray://host:10001; slamscope must be installed on its nodes); default: --workers processes here")
    p.add_argument("--tum", nargs=2, action="append", default=[], metavar=("ESTIMATE", "GROUND_TRUTH"),
                   help="instead of simulating: another system's real trajectory and its ground truth, TUM format "
                   "(repeatable); the estimate is anchored at its first pose")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from model.dataset import build_dataset, summary

    if args.tum:
        from model.realdata import write_tum_dataset

        print(summary(write_tum_dataset(args.out, args.tum)))
        print(f"wrote {args.out}")
        return 0
    if args.count < 1:
        raise InputError(f"--count must be at least 1, found {args.count}")
    if args.plain_out is not None and not args.self_calibrate:
        raise InputError("--plain-out is the plain SLAM beside --self-calibrate's; give --self-calibrate too")
    pairs = build_dataset(args.out, args.world, args.count, args.frames, args.seed, args.trajectory, args.workers,
                          trajectory_from=args.trajectory_from or None,
                          odometry_errors=(args.wheelbase_error, args.wheel_radius_error), preset=args.preset,
                          render_step=1 if args.full_render else None, address=args.address,
                          self_calibrate=args.self_calibrate, plain_out=args.plain_out, cache_dir=args.cache_dir,
                          error_sources=error_sources(args))
    print(summary(pairs))
    print(f"wrote {args.out}")
    return 0
