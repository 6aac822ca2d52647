"""`slamscope demo`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

import app.commands.run as run_command
from app.argtypes import COUNT, ZERO_OR_MORE


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="simulate the built-in paper-room demo (cached), run SLAM on it, print the ATE")
    p.add_argument("--frames", type=COUNT, default=900)
    p.add_argument("--seed", type=ZERO_OR_MORE, default=7)
    p.add_argument("--out", type=Path, help="run folder (default: in the cache)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """`slamscope run SEQUENCE --out OUT` on the demo sequence: the run command's own parser (so its
    defaults) and function, called directly (the command line's error handling is the caller's)."""
    from app.demo import demo_sequence

    sequence = demo_sequence(args.frames, args.seed)
    out = args.out or sequence.parent / f"run-seed{args.seed}-{args.frames}"
    parser = argparse.ArgumentParser(prog="slamscope")
    run_command.add_parser(parser.add_subparsers())
    run_args = parser.parse_args(["run", str(sequence), "--out", str(out)])
    return run_command.run(run_args)
