"""Where slamscope keeps what it can make again (front-ends, detections, the demo, the detector's weights)."""

from __future__ import annotations

import os
from pathlib import Path


def default_cache_dir() -> Path:
    base = os.environ.get("SLAMSCOPE_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "slamscope")
    return Path(base)
