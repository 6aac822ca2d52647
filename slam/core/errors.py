"""The one exception type for bad user input, and the one way a run warns."""

from __future__ import annotations

import sys


class InputError(Exception):
    """Bad input from the user: the message names the file (and line) and what was expected.

    The command line prints it as one line and exits with code 2.
    """


def warn(message: str) -> str:
    """Print one warning line on stderr and return it (callers also keep it, e.g. in metrics.json).

    Written through tqdm so that a progress bar on the terminal is redrawn below it, not cut."""
    from tqdm import tqdm

    line = " ".join(message.split())
    tqdm.write(f"slamscope: warning: {line}", file=sys.stderr)
    return line
