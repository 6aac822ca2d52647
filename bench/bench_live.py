"""Benchmark: the app's front-end changes on a 900-frame simulated sequence: cluster tolerance, the
simulated detector's miss rate and box jitter, each from the change to the re-solved solution
(`AppState.retune`, what the viewer's worker runs; goal <= 2 s).

    .venv/bin/python bench/bench_live.py [--frames 900]
    (cd /tmp/old && PYTHONPATH=/tmp/old /work/main/.venv/bin/python /work/main/bench/bench_live.py)   # an older checkout

First, the first change as a user meets it (goal <= 3 s on 900 frames): the app started on the sequence
with its front-end not yet cached (app.starting: the frames step as the front-end goes, and what the
changes re-run from is kept on the way), then the cluster tolerance changed as soon as every frame is in,
timed to the exact solution, with the progress reports it made on the way.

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

CHANGES = [
    ("cluster tolerance", "cluster_tolerance", 0.1),
    ("cluster tolerance", "cluster_tolerance", 0.06),
    ("miss rate", "miss_rate", 0.1),
    ("miss rate", "miss_rate", 0.12),
    ("box jitter", "box_jitter", 4.0),
    ("box jitter", "box_jitter", 2.0),
]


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


def first_change(seq) -> None:
    """The app started on `seq` from an empty front-end cache, then its first cluster-tolerance change."""
    import tempfile

    from bench_dataset import machine

    from app.starting import Start

    with tempfile.TemporaryDirectory(prefix="bench-live-") as cache:
        t0 = time.perf_counter()
        start = Start(seq, RunSettings(), Path(cache)).start()
        state = start.first_state()
        steppable = time.perf_counter() - t0
        start.done.wait()
        ready = time.perf_counter() - t0
        heard: list[float] = []
        t1 = time.perf_counter()
        change = state.retune(replace(state.tuning, cluster_tolerance=0.1), Progress(lambda _, share: heard.append(share)))
        took = time.perf_counter() - t1
        first_heard = f"; {len(heard)} progress reports" if heard else "; no progress report"
    print(
        f"the first change as a user meets it ({machine()}):\n  the app started on {len(seq)} frames, front-end not "
        f"cached: steppable after {steppable:.1f} s, every frame in after {ready:.1f} s; then cluster tolerance 0.1: "
        f"{took:.2f} s to the exact solution (goal <= 3 s){first_heard}, exact {change.exact}"
    )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=900)
    args = parser.parse_args()

    seq = sequence(args.frames, seed=7)
    first_change(seq)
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
