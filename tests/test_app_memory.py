"""Stepping through many frames does not grow the server's memory (the viser scene and GUI keep only the
latest message of each node, labels are removed as they go, nothing is kept per frame drawn)."""

from __future__ import annotations

import tracemalloc
from pathlib import Path

from conftest import free_port

from app.state import AppState

WARM_UP, STEPS = 100, 500
BOUND_MB = 20.0


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * 4096 / 2**20


def test_stepping_does_not_grow_memory(short_sequence: Path, tmp_path: Path) -> None:
    from app.viewer import serve

    state = AppState.open(short_sequence, cache_dir=tmp_path / "cache")
    viewer = serve(state, "seq", "127.0.0.1", free_port())
    n = state.frames
    try:
        state.live_frontend().prepare()  # the pass the viewer began on opening is done: it keeps what it keeps
        for i in range(WARM_UP):
            viewer.show(i % n, force=True)
        rss_before = rss_mb()
        tracemalloc.start()
        try:
            base = tracemalloc.get_traced_memory()[0]
            halfway = 0.0
            for k in range(STEPS):
                viewer.show((7 * k) % n, force=True)  # jumps as well as steps, every frame many times
                if k == STEPS // 2:
                    halfway = (tracemalloc.get_traced_memory()[0] - base) / 2**20
            grown = (tracemalloc.get_traced_memory()[0] - base) / 2**20
        finally:
            tracemalloc.stop()
        rss_grown = rss_mb() - rss_before
        report = (f"after {WARM_UP} warm-up steps, {STEPS} more: traced memory +{grown:.2f} MB "
                  f"(+{halfway:.2f} MB at half-way), RSS +{rss_grown:.1f} MB")
        print(report)
        assert viewer.redraws >= WARM_UP + STEPS
        assert grown < BOUND_MB, report
        assert rss_grown < 3 * BOUND_MB, report  # RSS also holds tracemalloc's own records; looser
    finally:
        viewer.close()
