"""`slamscope export-rerun`: its parser and what it runs."""

from __future__ import annotations

import argparse
from pathlib import Path

from app.argtypes import COUNT, file_path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("export-rerun", help="a finished run as a rerun recording (.rrd): images, boxes, clusters, "
                       "landmarks and trajectories frame by frame")
    p.add_argument("run", type=Path, help="run folder (what 'slamscope run --out' wrote)")
    p.add_argument("--out", type=file_path, required=True, help="recording to write (.rrd)")
    p.add_argument("--every", type=COUNT, default=1, help="log every Nth frame (default 1; the recording is about "
                   "40 KB a frame: JPEG colour, PNG depth)")
    p.add_argument("--sequence", type=Path, help="where the run's sequence is now, if it has moved")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from app.exports.rerun import export_run_recording
    from slam.core.progress import SILENT, TERMINAL

    result = export_run_recording(args.run, args.out, args.every, args.sequence, SILENT if args.quiet else TERMINAL)
    print(f"logged {result['frames_logged']} of {result['frames']} frames ({result['bytes'] / 1e6:.1f} MB); "
          f"wrote {args.out} (open it with: rerun {args.out})")
    return 0
