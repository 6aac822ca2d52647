"""`slamscope score`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from slam.core.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("score", help="trained models on a dataset none of them trained on (mean ATE per trajectory)")
    p.add_argument("dataset", type=Path)
    p.add_argument("--model", action="append", required=True, metavar="NAME=CKPT",
                   help="a checkpoint, optionally named (repeatable)")
    p.add_argument("--force", action="store_true", help="score a model even on trajectories of another robot than the "
                   "one it learned (refused otherwise)")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from model.scoring import score_dataset

    checkpoints = {}
    for item in args.model:
        name, _, path = item.rpartition("=")
        if not path:
            raise InputError(f"--model {item!r}: expected NAME=CKPT or CKPT, a checkpoint path")
        checkpoints[name or Path(path).stem] = Path(path)
    scores = score_dataset(args.dataset, checkpoints, args.out, args.force)
    for note in scores.notes:
        print(note)
    print((args.out / "scores.md").read_text())
    if scores.paired:
        print((args.out / "paired.md").read_text())
    print(f"wrote {args.out}")
    return 0
