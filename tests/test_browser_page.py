"""Issue 18 in a real page (headless Debian chromium, Playwright, as tests/test_browser.py): playback
that keeps real time and says what it reached, the view presets, a landmark picked in the room, an
export with its progress, and a session whose title and description are edited, saved and reopened.
"""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port
from test_browser import CHROMIUM_ARGS, TIMEOUT_MS, browser, open_page, row, shots, type_number, wait_frame, wait_until

from app.state import AppState
from app.viewer.views import follow, top_down

pytestmark = pytest.mark.skipif(not Path("/usr/bin/chromium").exists(), reason="no Debian chromium at /usr/bin/chromium")
__all__ = ["CHROMIUM_ARGS", "browser", "shots"]  # the fixtures, shared with tests/test_browser.py

# Counts, in the page, the distinct frames it drew: on every animation frame, the status line's number.
COUNTER = """() => {
    const seen = window.__frames = new Set();
    const re = /^frame (\\d+) \\/ \\d+$/;
    function tick() {
        for (const s of document.getElementsByTagName('strong')) {
            const m = re.exec(s.textContent.trim());
            if (m) { seen.add(+m[1]); break; }
        }
        requestAnimationFrame(tick);
    }
    requestAnimationFrame(tick);
}"""


@pytest.fixture(scope="module")
def state(short_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> AppState:
    return AppState.open(short_sequence, cache_dir=tmp_path_factory.mktemp("pagecache"))


@pytest.fixture(scope="module")
def viewer(state: AppState, short_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> Iterator:
    from app.viewer import serve
    from app.viewer.reach import Reach

    # The page may write under the tests' temporary folders (app.viewer.reach: else only the working folder).
    v = serve(state, str(short_sequence), "127.0.0.1", free_port(), reach=Reach.of(tmp_path_factory.getbasetemp()))
    yield v
    v.close()


def the_page_client(viewer):
    """The server's handle of the newest page (the one the test opened last)."""
    clients = viewer.server.get_clients()
    return clients[max(clients)]


def test_playback_keeps_real_time_and_the_page_shows_the_rate_reached(browser, viewer, state: AppState, shots) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        type_number(page, "frame", 0)
        wait_frame(page, 0)
        type_number(page, "speed (fps)", 20)
        wait_until(lambda: viewer.gui.speed.value == 20, "the speed at 20")
        page.evaluate(COUNTER)
        box = row(page, "play").locator("input[type=checkbox]")
        box.check()
        wait_until(lambda: viewer.player.playing, "the server playing")
        print(f"playing from frame {state.frame}")
        # Real time, sampled on the server while it plays: the frame number moves 20 a second (a frame that
        # takes long to draw makes the player skip frames, not fall behind).
        time.sleep(1.0)
        t_a, f_a = time.perf_counter(), state.frame
        time.sleep(2.0)
        t_b, f_b = time.perf_counter(), state.frame
        page.get_by_text(re.compile(r"play(ing|ed) at 20 fps: [\d.]+ frames/s shown")).wait_for()
        # Stopped as the page's tick does (a click here can race the player's own untick at the last frame).
        viewer.gui.play.value = False
        viewer.set_playing(False)
        line = page.get_by_text(re.compile(r"played at 20 fps: [\d.]+ frames/s shown"))
        line.wait_for()
        reached = float(re.search(r"([\d.]+) frames/s", line.inner_text()).group(1))
        drawn = page.evaluate("() => window.__frames.size")
        print(
            f"at 20 fps the frame number moved {f_b - f_a} in {t_b - t_a:.2f} s; the player reached {reached} "
            f"frames/s; the page drew {drawn} distinct frames"
        )
        assert 0.5 * 20 * (t_b - t_a) <= f_b - f_a <= 20 * (t_b - t_a) + 2
        assert reached == pytest.approx(viewer.player.rate.shown, abs=0.05) and reached > 0
        assert drawn >= 4  # the page drew frames along the way, not only the last one
        shots(page, "p1-played")
        assert errors == []
    finally:
        page.close()


def test_the_view_presets_move_the_pages_camera(browser, viewer, state: AppState, shots) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        client = the_page_client(viewer)
        type_number(page, "frame", 40)
        wait_frame(page, 40)
        page.get_by_role("button", name="top-down").click()
        above = top_down(viewer.scene.centre, viewer.scene.size)
        wait_until(lambda: np.allclose(client.camera.position, above.position, atol=0.05), "the page looking down")
        shots(page, "p2-top-down")
        page.get_by_role("button", name="follow").click()
        page.get_by_role("button", name="next ▶").click()
        wait_frame(page, 41)
        behind = follow(state.aligned(state.solution.trajectory)[41])
        wait_until(lambda: np.allclose(client.camera.position, behind.position, atol=0.05), "the page behind the robot")
        shots(page, "p3-follow")
        page.get_by_role("button", name="free").click()
        wait_until(lambda: viewer.view == "free", "the free view")
        page.get_by_role("button", name="next ▶").click()
        wait_frame(page, 42)
        time.sleep(0.5)
        assert np.allclose(client.camera.position, behind.position, atol=0.05)  # free: the camera stays where it was
        assert errors == []
    finally:
        viewer.set_view("free")
        page.close()


def project(client, point: np.ndarray, width: float, height: float) -> tuple[float, float]:
    """Where a world point lands in the page's 3-D canvas, by the camera the page reported (viser's
    camera frame: x right, y down, z forward)."""
    w, x, y, z = client.camera.wxyz
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    p = r.T @ (point - np.asarray(client.camera.position))
    f = height / 2 / np.tan(client.camera.fov / 2)
    return width / 2 + f * p[0] / p[2], height / 2 + f * p[1] / p[2]


def test_a_click_on_a_landmark_shows_every_observation_of_it(browser, viewer, state: AppState, shots) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        last = state.frames - 1
        type_number(page, "frame", last)
        wait_frame(page, last)
        client = the_page_client(viewer)
        page.get_by_role("button", name="top-down").click()
        above = top_down(viewer.scene.centre, viewer.scene.size)
        wait_until(lambda: np.allclose(client.camera.position, above.position, atol=0.05), "the page looking down")
        lm = max(state.solution.landmarks, key=lambda x: x.observations)
        canvas = page.locator("canvas").first.bounding_box()
        u, v = project(client, np.array([*lm.position, 0.02]), canvas["width"], canvas["height"])
        page.mouse.click(canvas["x"] + u, canvas["y"] + v)
        wait_until(lambda: viewer.selection.id is not None, "a landmark selected by the click")
        chosen = next(x for x in state.solution.landmarks if x.id == viewer.selection.id)
        assert np.hypot(*(chosen.position - lm.position)) < 0.5  # the one clicked (or one beside it)
        page.get_by_text("Landmark", exact=True).click()
        page.get_by_text(re.compile(rf"{chosen.label} #{chosen.id}: {chosen.observations} observations")).wait_for()
        assert viewer.scene.nodes["selected"][0].visible
        shots(page, "p4-landmark")
        assert errors == []
    finally:
        viewer.set_view("free")
        viewer.select_landmark(None)
        page.close()


def test_a_title_and_description_typed_in_the_page_are_saved_and_reopened(browser, viewer, tmp_path: Path, shots) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        page.get_by_text("Session and exports", exact=True).click()
        row(page, "title").locator("input").fill("A walk round the island")
        row(page, "description").locator("textarea").fill("Watch the bottles behind the island.")
        wait_until(
            lambda: viewer.title == "A walk round the island" and viewer.description.startswith("Watch"),
            "the server to hear the title and the description",
        )
        page.get_by_text("A walk round the island", exact=True).wait_for()  # shown at the top of the page
        path = tmp_path / "walk.json"
        row(page, "session file").locator("input").fill(str(path))
        wait_until(lambda: viewer.gui.session_path.value == str(path), "the session path")
        page.get_by_role("button", name="Save session").click()
        wait_until(path.exists, "the saved session")
        saved = json.loads(path.read_text())
        assert saved["title"] == "A walk round the island" and saved["description"] == "Watch the bottles behind the island."
        row(page, "title").locator("input").fill("something else")
        wait_until(lambda: viewer.title == "something else", "the edit")
        page.get_by_role("button", name="Open session").click()
        page.get_by_text(f"opened {path}").wait_for(timeout=TIMEOUT_MS)
        page.get_by_text("A walk round the island", exact=True).wait_for()
        assert row(page, "title").locator("input").input_value() == "A walk round the island"
        assert viewer.description == "Watch the bottles behind the island."
        shots(page, "p5-session")
        assert errors == []
    finally:
        viewer.set_meta("", "")
        page.close()


def test_an_export_shows_its_progress_and_the_page_steps_meanwhile(browser, viewer, tmp_path: Path) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        type_number(page, "frame", 5)
        wait_frame(page, 5)
        page.get_by_text("Session and exports", exact=True).click()
        out = tmp_path / "page.rrd"
        row(page, "rerun file").locator("input").fill(str(out))
        wait_until(lambda: viewer.gui.export_path.value == str(out), "the export path")
        page.get_by_role("button", name="Export rerun recording").click()
        page.get_by_text(re.compile(r"writing the rerun recording .*: \d+ %")).wait_for()
        assert page.get_by_role("button", name="Cancel export").is_visible()
        page.get_by_role("button", name="next ▶").click()  # the page answers while it exports
        wait_frame(page, 6)
        page.get_by_text(re.compile(rf"wrote {re.escape(str(out))} \(\d+ frames")).wait_for(timeout=120_000)
        assert out.is_file() and not page.get_by_role("button", name="Cancel export").is_visible()
        assert errors == []
    finally:
        page.close()
