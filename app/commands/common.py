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


def override(settings: object, args: argparse.Namespace, flags: dict[str, str | tuple[str, ...]]) -> None:
    """Each flag given (not None) sets the settings' attribute at its dotted path (or paths), after a
    preset: flags override single values of it."""
    for flag, paths in flags.items():
        value = getattr(args, flag)
        if value is None:
            continue
        for path in (paths,) if isinstance(paths, str) else paths:
            *parents, name = path.split(".")
            target = settings
            for parent in parents:
                target = getattr(target, parent)
            setattr(target, name, value)
