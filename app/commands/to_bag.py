"""`slamscope to-bag`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import file_path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("to-bag", help="write a sequence folder as a ROS1 bag laid out like the TUM ones")
    p.add_argument("sequence", type=Path)
    p.add_argument("out", type=file_path)
    p.add_argument("--depth-encoding", choices=("32FC1", "16UC1"), default="32FC1")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from slam.io.bag_writer import to_bag

    to_bag(args.sequence, args.out, args.depth_encoding)
    print(f"wrote {args.out}")
    return 0
