"""`slamscope correct`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import file_path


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
    p.add_argument("--force", action="store_true", help="apply the model even to a run of another robot than the one it "
                   "learned (its JSON records it; without --force such a run is refused)")
    p.add_argument("--out", type=file_path, required=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from model.correction import correct_file

    done = correct_file(args.estimate, args.out, args.model or args.world, args.odometry, args.bf16, args.force)
    name, gain = done.checkpoint.name, done.trained.settings.gain
    if done.note:
        print(done.note)
    print(f"corrected {done.corrected} of {len(done.trajectory)} poses; wrote {args.out}")
    if gain < 1.0:
        tail = "; so it leaves the poses as they are)" if gain == 0 else ")"
        print(f"note: {name} applies {gain:.0%} of its network's correction (the share that "
              f"did best on its validation trajectories{tail}")
    return 0
