"""What several commands' parsers share."""

from __future__ import annotations

import argparse

from model.windows import ENCODINGS


def add_encoding(p: argparse.ArgumentParser) -> None:
    """--encoding, as experiment and search take it."""
    p.add_argument("--encoding", choices=ENCODINGS, default="increments",
                   help="increments (default: a zero-initialised correction of the last motion, the poses integrated "
                   "from the first), residual (one of the last pose), relative, or absolute (the paper's output, the "
                   "reference); the stream methods always use increments")
