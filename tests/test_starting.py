"""The app's start, frame by frame (app.starting, app.demo): the frames made so far step while the
front-end, the solve and (for the demo) the simulation go on, their numbers a preview; the start ends on
`slamscope run`'s solution with the front-end cached and the live front-end's inputs kept, and the demo
folder is what `slamscope simulate` writes."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, free_port
from test_exact import same

from app.demo import DemoSimulation, demo_settings
from app.starting import Start
from app.viewer.frame_view import FrameView
from app.viewer.panels import ate_summary, status_line
from slam.backend.solve import solve
from slam.core.progress import SILENT
from slam.frontend.segment import BoxPoints
from slam.io.sources import open_sequence
from slam.live import LiveFrontEnd
from slam.pipeline import RunSettings, frontend_for
from slam.sim.simulate import simulate

CHROMIUM = Path("/usr/bin/chromium")


def _inputs_equal(a, b) -> None:
    assert a.shape == b.shape and (a.visible is None) == (b.visible is None)
    assert a.points.keys() == b.points.keys()
    for box, p in a.points.items():
        q = b.points[box]
        assert type(p) is type(q)  # points, or why there are none (slam.frontend.segment.Unclustered)
        assert np.array_equal(p.points, q.points) if isinstance(p, BoxPoints) else p == q
    if a.windows is not None:
        assert a.windows.rects == b.windows.rects
        assert all(np.array_equal(x, y) for x, y in zip(a.windows.pixels, b.windows.pixels, strict=True))


def test_a_start_steps_the_frames_so_far_and_ends_on_the_runs_solution(drift_sequence: Path, tmp_path: Path) -> None:
    sequence, settings = open_sequence(drift_sequence), RunSettings()
    start = Start(sequence, settings, tmp_path / "cache", every_s=0.0).start()
    state = start.first_state()
    assert 1 <= state.frames and not state.exact
    assert "preview" in ate_summary(state) and "preview" in status_line(FrameView(state, 0))
    start.done.wait(600)
    assert start.error is None and state.complete and state.exact and "preview" not in ate_summary(state)
    fresh = frontend_for(sequence, settings, None)  # the front-end computed, no cache
    same(state.solution, solve(fresh, settings.association, settings.backend))
    cached = frontend_for(sequence, settings, tmp_path / "cache")  # what the start put in the cache
    assert cached.key == state.frontend.key
    same(state.solution, solve(cached, settings.association, settings.backend))
    # What front-end changes re-run from was kept as the frames went: the pass a viewer would make.
    assert state.live is not None and state.live.inputs is not None
    made = LiveFrontEnd(sequence, settings, state.frontend)
    made.prepare()
    for k in (0, 100, len(sequence) - 1):
        _inputs_equal(state.live.inputs[k], made.inputs[k])


def test_the_demo_steps_as_its_own_process_simulates_it(tmp_path: Path) -> None:
    settings = demo_settings(frames=40, seed=3)
    simulation = DemoSimulation(settings, tmp_path / "demo")
    start = Start(simulation.sequence(), RunSettings(), tmp_path / "cache", simulation.frames(), simulation.final,
                  every_s=0.0).start()
    state = start.first_state()
    assert not state.complete and state.sequence.path != tmp_path / "demo"  # the folder being written
    start.done.wait(600)
    assert start.error is None and state.exact and state.sequence.path == tmp_path / "demo"
    written = simulate(settings, tmp_path / "simulated", SILENT)  # what `slamscope simulate` writes
    names = sorted(p.relative_to(written) for p in written.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(tmp_path / "demo") for p in (tmp_path / "demo").rglob("*") if p.is_file())
    for name in names:
        assert (written / name).read_bytes() == (tmp_path / "demo" / name).read_bytes(), name
    fresh = frontend_for(open_sequence(written), RunSettings(), None)
    same(state.solution, solve(fresh))


@pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Debian chromium at {CHROMIUM}")
def test_the_demo_is_steppable_in_the_page_before_its_preparation_ends(tmp_path: Path) -> None:
    """`slamscope app` from an empty cache (the weights aside): a frame is stepped in a real page while the
    simulation still goes, the page calling its numbers a preview; then the demo gets ready."""
    from playwright.sync_api import expect, sync_playwright
    from test_browser import CHROMIUM_ARGS, status

    cache = tmp_path / "cache"
    weights = Path.home() / ".cache" / "slamscope" / "weights"
    if weights.is_dir():
        (cache / "weights").mkdir(parents=True)
        for f in weights.iterdir():
            (cache / "weights" / f.name).symlink_to(f)
    port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "app", "--port", str(port), "--demo-frames", "240"],
                            cwd=REPO, env={**os.environ, "SLAMSCOPE_CACHE": str(cache), "PYTHONUNBUFFERED": "1"},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(line.rstrip() for line in proc.stdout), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 300
        while not any("slamscope app: steppable" in line for line in lines):
            assert proc.poll() is None and time.monotonic() < deadline, "\n".join(lines[-20:])
            time.sleep(0.2)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.set_default_timeout(120_000)
            page.goto(f"http://127.0.0.1:{port}")
            status(page).wait_for()
            page.get_by_role("button", name="next ▶").click()
            expect(status(page)).to_have_text(re.compile(r"^frame 1 / \d+$"))
            stepped_before_ready = not any("slamscope app: ready" in line for line in lines)
            assert page.get_by_text("frames made so far").count() >= 1
            browser.close()
        assert stepped_before_ready, "the preparation had ended before the frame was stepped"
        deadline = time.monotonic() + 900
        while not any("slamscope app: ready" in line for line in lines):
            assert proc.poll() is None and time.monotonic() < deadline, "\n".join(lines[-20:])
            time.sleep(0.5)
        assert any("240 frames" in line for line in lines if "slamscope app: ready" in line)
        assert (cache / "demo" / "paper-room-loop-seed7-240" / "simulation.json").exists()
    finally:
        os.killpg(proc.pid, signal.SIGINT)
        proc.wait(60)
