"""`slamscope search`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT, NON_NEGATIVE, POSITIVE, ZERO_OR_MORE
from app.commands.common import add_encoding


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("search", help="the paper's architecture search (units, window, LSTM kind, dense head) with Ray Tune")
    p.add_argument("dataset", type=Path)
    p.add_argument("--out", type=Path, required=True, help="folder for search.md/.csv/.json and Ray's trial folders")
    p.add_argument("--grid", choices=("paper", "tiny"), default="paper",
                   help="paper: units 32-512, windows 10-90, 4 LSTM kinds, 1-3 dense layers, 5 activations (2,700 "
                   "trials); tiny: 2 trials, for smoke tests")
    p.add_argument("--units", help="LSTM units, comma-separated (replaces the grid's), e.g. 32,64")
    p.add_argument("--windows", help="window lengths, e.g. 10,20")
    p.add_argument("--kinds", help="some of vanilla,stacked2,stacked3,bidirectional")
    p.add_argument("--heads", help="dense layers before the output, 0-3, e.g. 1,2")
    p.add_argument("--activations", help="some of sigmoid,swish,tanh,relu,linear")
    add_encoding(p)
    p.add_argument("--stride", type=COUNT, default=1, help="poses between training windows")
    p.add_argument("--epochs", type=COUNT, default=1000)
    p.add_argument("--patience", type=COUNT, default=20)
    p.add_argument("--minutes", type=POSITIVE, help="wall-clock training budget per trial")
    p.add_argument("--seed", type=ZERO_OR_MORE, default=0, help="of the split by trajectory and of training")
    p.add_argument("--cpus-per-trial", type=POSITIVE, default=1.0)
    p.add_argument("--gpus-per-trial", type=NON_NEGATIVE, default=0.0)
    p.add_argument("--address", help="an existing Ray cluster (e.g. auto or ray://host:10001; slamscope must be "
                   "installed on its nodes); default: a local Ray on this machine's CPUs")
    p.add_argument("--quiet", action="store_true", help="no Ray Tune progress reports")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from model.search import SearchSettings, make_grid, run_search

    grid = make_grid(args.grid, args.units, args.windows, args.kinds, args.heads, args.activations)
    settings = SearchSettings(encoding=args.encoding, stride=args.stride, epochs=args.epochs, patience=args.patience,
                              minutes=args.minutes, seed=args.seed, cpus_per_trial=args.cpus_per_trial,
                              gpus_per_trial=args.gpus_per_trial)
    results = run_search(args.dataset, args.out, grid, settings, address=args.address, verbose=0 if args.quiet else 1)
    print((args.out / "search.md").read_text())
    print(f"wrote {args.out}")
    return 0 if not results["failed"] else 1
