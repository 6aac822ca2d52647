"""Benchmark: the app's front-end changes on a 900-frame simulated sequence: cluster tolerance, the
simulated detector's miss rate and box jitter, each from the change to the re-solved solution
(`AppState.retune`, what the viewer's worker runs; goal <= 2 s).

    .venv/bin/python bench/bench_live.py [--frames 900]
    (cd /tmp/old && PYTHONPATH=/tmp/old /work/main/.venv/bin/python /work/main/bench/bench_live.py)   # an older checkout

The front-end re-runs from what slam.live keeps per frame after one pass over the sequence (the
viewer makes that pass on a thread of its own when it opens; timed here on its own), clustering in
this process and a helper process; the changes are timed again with SLAMSCOPE_LIVE_HELPER=0 (this
process only). No cache: every change is computed, none read from an earlier one. On a checkout
without slam.live, each change runs the whole front-end again (what the app did before). The
sequence is the one bench/bench_pipeline.py simulates once into ~/.cache/slamscope/bench.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_pipeline import sequence  # noqa: E402

from app.state import AppState  # noqa: E402
from slam.core.progress import Progress  # noqa: E402
from slam.pipeline import RunSettings

CHANGES = [("cluster tolerance", "cluster_tolerance", 0.1), ("cluster tolerance", "cluster_tolerance", 0.06),
           ("miss rate", "miss_rate", 0.1), ("miss rate", "miss_rate", 0.12),
           ("box jitter", "box_jitter", 4.0), ("box jitter", "box_jitter", 2.0)]


def prepared(state: AppState, what: str) -> None:
    """The pass that front-end changes re-run from (slam.live), made now and timed."""
    t0 = time.perf_counter()
    live = state.live_frontend()
    live.prepare()
    print(f"{what}: {time.perf_counter() - t0:.1f} s, keeping {live.nbytes / 1e6:.0f} MB")


def changes(state: AppState) -> str:
    """Each change in CHANGES, then the opening values again (not timed); the times in seconds."""
    base, shown = state.tuning, []
    for name, field, value in CHANGES:
        heard: list[float] = []
        listener = Progress(lambda _, share, heard=heard: heard.append(share))
        change = state.retune(replace(state.tuning, **{field: value}), listener)
        shown.append(f"{name} {value:g}: {change.seconds:.2f} s" + (f" ({len(heard)} progress reports)" if heard else ""))
    state.retune(base)
    return ", ".join(shown)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=900)
    args = parser.parse_args()

    seq = sequence(args.frames, seed=7)
    t0 = time.perf_counter()
    state = AppState(seq, RunSettings(), None)
    print(f"{state.frames} frames: app state (front-end + iSAM2) in {time.perf_counter() - t0:.1f} s")
    if not hasattr(state, "live_frontend"):
        print(f"front-end changes, each the whole front-end again and the solve (goal <= 2 s):\n  {changes(state)}")
        return
    prepared(state, "the pass front-end changes re-run from (the viewer's, on a thread when it opens)")
    print("front-end changes, change -> re-solved (goal <= 2 s):")
    print(f"  clustering here and in a helper process: {changes(state)}")
    os.environ["SLAMSCOPE_LIVE_HELPER"] = "0"
    print(f"  in this process only: {changes(state)}")


if __name__ == "__main__":
    main()
