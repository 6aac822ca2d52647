"""The app's front-end changes (cluster tolerance, the simulated detector's miss rate and box jitter)
re-run from what slam.live keeps: the same records as a fresh front-end at the new values."""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.state import AppState
from slam.core.progress import Progress
from slam.core.types import FrontEnd
from slam.io.records import load_records
from slam.io.sources import open_sequence
from slam.live import HELPER_ENV, DepthWindows
from slam.pipeline import RunSettings, frontend_for


def assert_same_frontend(a: FrontEnd, b: FrontEnd, exact: bool = True) -> None:
    """Records equal as saved (6 decimals) and, with `exact`, to the last bit in memory."""
    assert a.key == b.key and a.settings == b.settings
    assert len(a.records) == len(b.records)
    for x, y in zip(a.records, b.records, strict=True):
        assert x.as_dict() == y.as_dict(), x.index
        for c, d in zip(x.clusters, y.clusters, strict=True):
            assert (c is None) == (d is None), x.index
            if c is not None:
                assert np.array_equal(c.points, d.points), x.index
                if exact:
                    assert np.array_equal(c.centroid, d.centroid) and c.size == d.size, x.index
        if exact:
            assert x.detections == y.detections and x.observations == y.observations, x.index


@pytest.fixture(scope="module")
def state(short_sequence: Path) -> AppState:
    """No cache: every change below is made from the kept inputs, none read from disk."""
    return AppState(open_sequence(short_sequence), RunSettings(), None)


@pytest.mark.parametrize("change", [
    {"cluster_tolerance": 0.05},
    {"miss_rate": 0.2},  # other detections, so some boxes are read from their depth windows
    {"miss_rate": 0.25},  # most boxes as at 0.2: their clusters kept
    {"box_jitter": 7.0},  # boxes beyond the 12 px windows: those frames decoded again, their windows widened
    {"box_jitter": 6.0, "cluster_tolerance": 0.1},  # inside the widened windows
    {"miss_rate": 0.05, "box_jitter": 3.0, "cluster_tolerance": 0.12},
])
def test_a_front_end_change_gives_a_fresh_front_ends_records(state: AppState, change: dict) -> None:
    heard: list[tuple[str, float]] = []
    state.retune(replace(state.tuning, **change), Progress(lambda what, share: heard.append((what, share))))
    assert_same_frontend(state.frontend, frontend_for(state.sequence, state.settings, None))
    segmenting = [share for what, share in heard if what == "re-segmenting"]  # (the first also reads the frames)
    assert segmenting[-1] == 1.0 and 3 <= len(segmenting) <= 22  # every 5 % or so, for the page
    assert state.solution.records[0].detections == state.frontend.records[0].detections


def test_the_same_without_the_helper_process(state: AppState, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(HELPER_ENV, "0")
    state.retune(replace(state.tuning, cluster_tolerance=0.07, box_jitter=4.0))
    assert_same_frontend(state.frontend, frontend_for(state.sequence, state.settings, None))


def test_changes_go_to_the_cache_and_wait_for_a_pass_on_another_thread(short_sequence: Path, tmp_path: Path) -> None:
    state = AppState(open_sequence(short_sequence), RunSettings(), tmp_path)
    live = state.live_frontend()
    threading.Thread(target=live.prepare).start()  # as the viewer does; the change below waits for it
    state.retune(replace(state.tuning, miss_rate=0.15, cluster_tolerance=0.06))
    made = state.frontend
    fresh = frontend_for(state.sequence, state.settings, None)
    assert_same_frontend(made, fresh)
    live.saved()
    assert_same_frontend(FrontEnd(load_records(tmp_path / f"frontend-{made.key}"), made.settings, made.key), fresh, exact=False)
    # What a later start at these settings reads (detections included): the same, from the cache.
    assert_same_frontend(frontend_for(state.sequence, state.settings, tmp_path), fresh, exact=False)
    assert len(list(tmp_path.glob("detections-*.jsonl"))) == 2  # the opening detector's and this one's


def test_depth_windows_give_back_the_depth_exactly(short_sequence: Path) -> None:
    seq = open_sequence(short_sequence)
    frame = seq.frame(30)
    depth, instances = frame.depth(), frame.instances()
    windows = DepthWindows.around(depth, [(100, 100, 180, 150), (600, 400, 640, 480)], 12, seq.depth_scale, instances)
    assert windows.scale == seq.depth_scale  # the PNG's integer units, exact: half the memory of metres
    for box in [(90, 95, 190, 160), (610, 410, 640, 480), (120, 110, 150, 140)]:
        assert windows.holds(box)
        window, ids = windows.depth(box)
        assert np.array_equal(window, depth[box[1]:box[3], box[0]:box[2]]) and window.dtype == np.float32
        assert np.array_equal(ids, instances[box[1]:box[3], box[0]:box[2]])  # the true objects beside the depth
    assert not windows.holds((80, 100, 180, 150))  # 20 px left of the box: beyond the 12 px margin
    odd = depth + np.float32(1e-4)  # metres no depth PNG unit gives back
    kept = DepthWindows.around(odd, [(100, 100, 180, 150)], 12, seq.depth_scale)
    window, ids = kept.depth((100, 100, 180, 150))
    assert kept.scale is None and np.array_equal(window, odd[100:150, 100:180]) and ids is None
