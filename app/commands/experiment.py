"""`slamscope experiment`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT, POSITIVE, ZERO_OR_MORE, integer
from app.commands.common import add_encoding
from model.splits import SPLITS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("experiment", help="the paper's Tables III and IV on a dataset: every method, plots")
    p.add_argument("dataset", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--methods", default="stacked-stream,stacked,vanilla,bidirectional,shallow,deep,svr",
                   help="comma-separated, each optionally METHOD:MINUTES (its own wall-clock budget): stacked, vanilla, "
                   "bidirectional, shallow (SNN), deep (DNN), svr, and the stream form of the LSTMs, stacked-stream and "
                   "vanilla-stream; a 1-NN lookup and a linear motion calibration always sit beside them. METHOD+CONTEXT "
                   "(e.g. stacked-calibrated+odometry+observed+marginal, calibration+odometry) also reads the run's "
                   "context (the wheel odometry's motions, landmarks observed, iSAM2's marginal sigmas) where the "
                   "dataset recorded it")
    p.add_argument("--split", choices=SPLITS, default="trajectory",
                   help="by whole trajectories (the headline), or the paper's: single windows dealt 70/15/15 at random "
                   "(LEAKY: test windows share poses with training ones; labelled so in every table)")
    add_encoding(p)
    p.add_argument("--window", type=integer(2), default=30)
    p.add_argument("--stride", type=COUNT, default=1, help="poses between training windows")
    p.add_argument("--epochs", type=COUNT, default=1000)
    p.add_argument("--patience", type=COUNT, default=20)
    p.add_argument("--minutes", type=POSITIVE, help="wall-clock budget per network")
    p.add_argument("--seed", type=ZERO_OR_MORE, default=0)
    p.add_argument("--test", help="test on these trajectories (comma-separated names) and validate on the last 20%% "
                   "of each other one, instead of a seeded split")
    p.add_argument("--init", type=Path, help="fine-tune from this checkpoint (its window, encoding and normalisation)")
    p.add_argument("--train-count", type=COUNT, help="train on only the first N trajectories of the split's training "
                   "set (a learning curve; validation and test stay the same)")
    p.add_argument("--paper-table", choices=("III", "V", "none"), default="III",
                   help="which of the paper's tables Table IV puts beside ours: III (simulated room, default) or V "
                   "(pioneer sequences)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from model.experiment import experiment
    from model.settings import TrainSettings

    base = TrainSettings(encoding=args.encoding, window=args.window, stride=args.stride, epochs=args.epochs,
                         patience=args.patience, seed=args.seed, max_minutes=args.minutes,
                         init=str(args.init) if args.init else None)
    results = experiment(args.dataset, args.out, args.methods, base, args.split, args.test, args.train_count,
                         None if args.paper_table == "none" else args.paper_table)
    for name in ("table3", "table4"):
        print((args.out / f"{name}.md").read_text())
    if "theta_pearson_r" in results:
        print(f"theta regression ({results['plotted']}, test set): Pearson R = {results['theta_pearson_r']:.4f}")
    print(f"wrote {args.out}")
    return 0
