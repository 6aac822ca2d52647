"""`slamscope sweep`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT
from slam.core.errors import InputError
from slam.limits import SWEEP_PARAMETERS
from slam.presets import PRESETS


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="one live value swept (e.g. --assoc-threshold 0.1:3.0:0.1): the exact solve at "
                       "each value, its ATE, landmark error and association scores as curves (CSV, JSON, PNG)")
    p.add_argument("target", type=Path, help="a sequence (TUM folder, .tgz, ROS bag) or a run folder (its settings)")
    values = p.add_argument_group("the value to sweep (one of), as START:STOP:STEP or a list a,b,c")
    for flag in SWEEP_PARAMETERS:
        values.add_argument(f"--{flag}", metavar="RANGE")
    p.add_argument("--out", type=Path, required=True, help="folder for sweep.csv, sweep.json and sweep.png")
    p.add_argument("--preset", choices=PRESETS, help="a sequence's run settings start from this preset")
    p.add_argument("--workers", type=COUNT, help="processes solving in parallel (default: every core)")
    p.add_argument("--address", help="solve the values as tasks on an existing Ray cluster (e.g. auto or "
                   "ray://host:10001; slamscope installed on its nodes)")
    p.add_argument("--cache-dir", type=Path, help="front-end cache (default ~/.cache/slamscope)")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.exports.sweep import sweep_to
    from slam.core.progress import SILENT, TERMINAL
    from slam.io.cache import default_cache_dir
    from slam.sweep import parse_range

    given = [flag for flag in SWEEP_PARAMETERS if getattr(args, flag.replace("-", "_")) is not None]
    if len(given) != 1:
        names = ", ".join(f"--{f}" for f in SWEEP_PARAMETERS)
        raise InputError(f"sweep: expected exactly one value to sweep ({names}), found {len(given) or 'none'}")
    flag = given[0]
    values = parse_range(getattr(args, flag.replace("-", "_")), flag)
    result = sweep_to(args.target, flag, values, args.out, args.preset, args.cache_dir or default_cache_dir(),
                      args.workers, args.address, SILENT if args.quiet else TERMINAL)
    for row in result.rows:
        print("  ".join(f"{k} {'-' if v is None else f'{v:.4g}'}" for k, v in row.as_dict().items()))
    best = ", ".join(f"{k.replace('_', ' ')} at {v:g}" for k, v in result.best().items())
    print(f"best: {best}" + (f"\n({result.missing})" if result.missing else ""))
    print(f"wrote {args.out}")
    return 0
