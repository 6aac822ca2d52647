"""`slamscope evaluate`: its parser and what it runs."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from app.argtypes import COUNT, NON_NEGATIVE
from slam.core.errors import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="ATE and RPE of an estimate against ground truth (TUM files)")
    p.add_argument("ground_truth", type=Path)
    p.add_argument("estimate", type=Path)
    p.add_argument("--align", choices=("none", "se2", "se3"), default="none")
    p.add_argument("--t-max-diff", type=NON_NEGATIVE, default=0.02, help="seconds for timestamp association")
    p.add_argument("--rpe-delta", type=COUNT, default=1, help="frames between the poses of an RPE pair")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from slam.eval.metrics import ate, rpe
    from slam.io.formats import read_tum_trajectory

    gt, est = read_tum_trajectory(args.ground_truth), read_tum_trajectory(args.estimate)
    try:
        # Positions so large that their squares overflow give numpy's warnings and inf or nan statistics:
        # one line instead.
        with np.errstate(over="raise", invalid="raise"):
            a = ate(gt.stamps, gt.xyz, est.stamps, est.xyz, args.align, args.t_max_diff)
            r = rpe(gt.stamps, gt.xyz, gt.quat, est.stamps, est.xyz, est.quat, args.rpe_delta, args.t_max_diff)
    except FloatingPointError as e:
        raise InputError(f"{args.ground_truth} vs {args.estimate}: positions too large to compute with ({e}); "
                         "expected metres") from None
    except (ValueError, np.linalg.LinAlgError) as e:
        raise InputError(f"{args.ground_truth} vs {args.estimate}: {e}") from None
    if args.json:
        print(json.dumps({"ate": a.summary(), "rpe": {"delta_frames": args.rpe_delta, **r.summary()},
                          "t_max_diff": args.t_max_diff}, indent=1))
    else:
        print(f"{a.pairs} pose pairs matched within {args.t_max_diff} s\n\n{a.table()}\n")
        print(f"{r.table()}\n(delta {args.rpe_delta} frame)")
    return 0
