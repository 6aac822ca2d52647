"""The debugger in a real page: headless Debian chromium (Playwright) against a Viewer served in-process.

Widgets are found by their label text, the way a person finds them. Viser's sliders are Mantine widgets whose
<label for=...> points at a <div>, so they have no accessible name; `row(page, label)` takes the GUI row that
holds the label instead, and its number input (typed into, Enter) or slider thumb.

Screenshots go to a pytest tmp folder, and also to $SLAMSCOPE_SCREENSHOTS when that is set.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO, free_port, slamscope

from app.state import AppState
from app.style import TRAJECTORY_COLOURS

CHROMIUM = Path("/usr/bin/chromium")
pytestmark = pytest.mark.skipif(not CHROMIUM.exists(), reason=f"no Debian chromium at {CHROMIUM} (apt-get install chromium)")

# Software GL, nothing fetched from the network; never a Playwright-downloaded browser.
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]
TIMEOUT_MS = 60_000  # the test machine is slow; every wait is on a condition, so this only bounds a failure
STATUS = re.compile(r"^frame (\d+) / (\d+)$")


# -- fixtures -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def app_state(short_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> AppState:
    return AppState.open(short_sequence, cache_dir=tmp_path_factory.mktemp("browsercache"))


@pytest.fixture(scope="module")
def viewer(app_state: AppState) -> Iterator:
    from app.viewer import serve

    v = serve(app_state, "seq", "127.0.0.1", free_port())
    yield v
    v.close()


@pytest.fixture(scope="module")
def browser() -> Iterator:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def shots(tmp_path_factory: pytest.TempPathFactory) -> Callable:
    folder = tmp_path_factory.mktemp("screenshots")
    extra = os.environ.get("SLAMSCOPE_SCREENSHOTS")

    def snap(page, name: str) -> Path:
        path = folder / f"{name}.png"
        page.screenshot(path=str(path))
        if extra:
            Path(extra).mkdir(parents=True, exist_ok=True)
            shutil.copy(path, Path(extra) / path.name)
        return path

    return snap


# -- helpers --------------------------------------------------------------------------------
def open_page(browser, viewer, errors: list | None = None):
    """A new tab on the viewer, once its status line has arrived."""
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.set_default_timeout(TIMEOUT_MS)
    if errors is not None:
        page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(viewer.url)
    status(page).wait_for()
    return page


def status(page):
    """The bold "frame i / N" of the status markdown."""
    return page.locator("strong").filter(has_text=STATUS).first


def shown_frame(page) -> int:
    return int(STATUS.match(status(page).inner_text().strip()).group(1))


def wait_frame(page, frame: int) -> None:
    from playwright.sync_api import expect

    expect(status(page)).to_have_text(re.compile(rf"^frame {frame} / \d+$"), timeout=TIMEOUT_MS)


def row(page, label: str):
    """The GUI row whose label reads `label` (slider + number input, checkbox, text field)."""
    return page.locator(f"xpath=//label[normalize-space()='{label}']/ancestor::div[contains(@class,'mantine-Flex-root')][1]")


def type_number(page, label: str, value: float | int) -> None:
    box = row(page, label).locator("input.mantine-NumberInput-input")
    box.fill(str(value))
    box.press("Enter")


def rgb_digest(page) -> str:
    """A hash of the bytes behind the "RGB + detections" <img> (its blob URL fetched in the page)."""
    img = page.locator("xpath=//p[normalize-space()='RGB + detections']/following-sibling::div//img")
    img.wait_for()
    for _ in range(20):  # the src is a blob URL that is revoked when the next frame arrives
        digest = img.evaluate("""async (el) => {
            try {
                const bytes = new Uint8Array(await (await fetch(el.src)).arrayBuffer());
                let h = 2166136261;
                for (const b of bytes) h = Math.imul(h ^ b, 16777619) >>> 0;
                return `${bytes.length}:${h}`;
            } catch (e) { return null; }
        }""")
        if digest:
            return digest
        time.sleep(0.1)
    raise AssertionError("could not read the RGB image's data")


# The ATE plot's uPlot chart: the one with a SLAM curve (the Sweep panel's and the landmark's plots have none).
ATE_CHART = ("Object.values(window.__viserTestpoints.uplots).map(u => u.chart)"
             ".find(c => c.series.some(s => s.label === 'SLAM'))")


def wait_until(condition: Callable[[], bool], what: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(0.05)


def tuning_done(viewer, state: AppState, redraws: int, **values: float) -> bool:
    """The server has settled on the exact solution at these values, drawn the before/after table and
    redrawn the frame (a preview first is not done)."""
    ok = all(getattr(state.tuning, k) == pytest.approx(v) for k, v in values.items()) and state.exact
    return ok and "re-solved in" in viewer.gui.tuning_status.content and viewer.redraws > redraws


# -- tests ----------------------------------------------------------------------------------
def test_page_loads_with_status_and_canvas(browser, viewer, app_state: AppState, shots) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        assert app_state.frame == 0
        wait_frame(page, 0)
        assert status(page).inner_text().strip() == f"frame 0 / {app_state.frames - 1}"
        assert page.locator("canvas").count() >= 1
        page.locator("canvas").first.wait_for(state="visible")
        for label in ("frame", "step", "play", "association threshold (m)"):
            assert row(page, label).count() == 1, label
        path = shots(page, "01-loaded")
        assert path.stat().st_size > 10_000
        assert errors == []
    finally:
        page.close()


def test_frame_number_input_buttons_and_hotkey_step(browser, viewer, app_state: AppState, shots) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        before = rgb_digest(page)
        type_number(page, "frame", 37)
        wait_frame(page, 37)
        wait_until(lambda: app_state.frame == 37, "the server at frame 37")
        wait_until(lambda: rgb_digest(page) != before, "a new RGB image in the page", timeout=30)
        thumb = row(page, "frame").locator("[role=slider]")
        assert thumb.get_attribute("aria-valuenow") == "37"
        # The step buttons.
        page.get_by_role("button", name="next ▶").click()
        wait_frame(page, 38)
        page.get_by_role("button", name="◀ prev").click()
        page.get_by_role("button", name="◀ prev").click()
        wait_frame(page, 36)
        wait_until(lambda: app_state.frame == 36, "the server at frame 36")
        # The N hotkey, with nothing focused (hotkeys are ignored while typing in a field).
        page.evaluate("document.activeElement && document.activeElement.blur()")
        for _ in range(4):
            page.keyboard.press("n")
        wait_frame(page, 40)
        wait_until(lambda: app_state.frame == 40, "the server at frame 40")
        assert thumb.get_attribute("aria-valuenow") == "40"
        shots(page, "02-frame-40")
        assert errors == []
    finally:
        page.close()


def test_arrow_key_on_the_focused_slider_steps_one_frame(browser, viewer, app_state: AppState) -> None:
    page = open_page(browser, viewer)
    try:
        type_number(page, "frame", 10)
        wait_frame(page, 10)
        thumb = row(page, "frame").locator("[role=slider]")
        thumb.focus()
        thumb.press("ArrowRight")
        wait_until(lambda: app_state.frame != 10, "the server to step")
        time.sleep(1.0)  # a second step, if any, arrives within this
        assert app_state.frame == 11 and shown_frame(page) == 11
    finally:
        page.close()


def test_ate_plot_has_a_y_range(browser, viewer) -> None:
    page = open_page(browser, viewer)
    try:
        page.get_by_text("position error (m)").wait_for()
        wait_until(lambda: page.evaluate("() => Object.keys(window.__viserTestpoints?.uplots ?? {}).length") > 0,
                   "the uPlot chart")
        y = page.evaluate(f"() => {{ const c = {ATE_CHART}; "
                          "return [c.scales.y.min, c.scales.y.max]; }")
        assert all(v is not None and np.isfinite(v) for v in y), y
    finally:
        page.close()


def test_threshold_number_input_re_solves(browser, viewer, app_state: AppState, shots) -> None:
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        trajectory = app_state.solution.trajectory.copy()
        landmarks = len(app_state.solution.landmarks)
        assert app_state.tuning.threshold != pytest.approx(0.05)
        redraws = viewer.redraws
        type_number(page, "association threshold (m)", 0.05)
        wait_until(lambda: tuning_done(viewer, app_state, redraws, threshold=0.05), "the re-solve at 0.05 m")
        # The page's answer is slamscope run's at 0.05 m (on this short loop the same associations as 1 m's).
        from slam.backend.solve import solve

        at = replace(app_state.settings.association, threshold=0.05)
        assert np.allclose(solve(app_state.frontend, at, app_state.settings.backend).trajectory,
                           app_state.solution.trajectory, atol=1e-6, rtol=0)
        assert trajectory.shape == app_state.solution.trajectory.shape
        table = page.locator("table").filter(has_text="mean ATE")
        table.wait_for()
        text = table.inner_text()
        assert "before" in text and "after" in text
        assert re.search(rf"landmarks\s+{landmarks}\s+{len(app_state.solution.landmarks)}", text), text
        thumb = row(page, "association threshold (m)").locator("[role=slider]")
        assert float(thumb.get_attribute("aria-valuenow")) == pytest.approx(0.05)
        page.get_by_text("re-solved in").scroll_into_view_if_needed()
        shots(page, "03-tuned")
        assert errors == []
    finally:
        page.close()


def test_two_tabs_and_a_tab_closed_mid_update(browser, viewer, app_state: AppState, shots) -> None:
    errors: list[str] = []
    one, two = open_page(browser, viewer, errors), open_page(browser, viewer, errors)
    try:
        type_number(one, "frame", 55)
        wait_frame(one, 55)
        wait_frame(two, 55)
        two.get_by_role("button", name="next ▶").click()
        wait_frame(two, 56)
        wait_frame(one, 56)
        # A change that re-runs segmentation (seconds), and the tab that asked goes away at once.
        redraws = viewer.redraws
        type_number(one, "cluster tolerance (m)", 0.12)
        wait_until(lambda: viewer.gui.sliders["cluster_tolerance"].value == pytest.approx(0.12), "the server to get 0.12 m")
        busy = app_state.tuning.cluster_tolerance != pytest.approx(0.12)
        one.close()
        wait_until(lambda: tuning_done(viewer, app_state, redraws, cluster_tolerance=0.12), "the re-solve at 0.12 m", 120)
        assert "failed" not in viewer.gui.tuning_status.content
        print(f"tab closed {'while' if busy else 'after'} the re-solve ran")
        # The other tab still follows, and a fresh one still loads.
        type_number(two, "frame", 70)
        wait_frame(two, 70)
        wait_until(lambda: app_state.frame == 70, "the server at frame 70")
        assert "after" in two.locator("table").filter(has_text="mean ATE").inner_text()
        three = open_page(browser, viewer, errors)
        wait_frame(three, 70)
        three.get_by_role("button", name="next ▶").click()
        wait_frame(three, 71)
        wait_frame(two, 71)
        shots(three, "04-fresh-tab")
        three.close()
        assert errors == []
    finally:
        for page in (one, two):
            if not page.is_closed():
                page.close()


# -- A/B: two solutions at once ----------------------------------------------------------------
GHOST = np.array(TRAJECTORY_COLOURS["pinned"])  # B's ghost


@pytest.fixture(scope="module")
def ab_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """100 frames of the office world, whose close objects make the association threshold matter (at
    0.05 m about half of the frames associate differently from 1 m); the short paper-room sequence
    associates the same at every threshold."""
    from slam.core.progress import SILENT
    from slam.sim.simulate import SimulationSettings, simulate

    settings = SimulationSettings(world="office", trajectory="loop", frames=100, seed=3)
    settings.odometry_noise.wheelbase_error = 0.08
    return simulate(settings, tmp_path_factory.mktemp("seq") / "office-ab", progress=SILENT)


def ghost_pixels(page) -> int:
    """Pixels of B's ghost colour in the 3-D view (the page left of the GUI panel, whose plot draws B's
    curve in the same colour)."""
    import cv2

    canvas = page.locator("canvas").first.bounding_box()
    panel = page.get_by_text("A/B: two solutions").bounding_box()
    png = np.frombuffer(page.screenshot(clip={"x": canvas["x"], "y": canvas["y"], "height": canvas["height"],
                                              "width": min(canvas["width"], panel["x"] - canvas["x"] - 20)}), np.uint8)
    rgb = cv2.imdecode(png, cv2.IMREAD_COLOR)[:, :, ::-1].astype(int)
    return int((np.abs(rgb - GHOST).max(axis=2) < 40).sum())


def frame_table(page):
    """The "This frame" table (detections, clusters, landmarks, and B's)."""
    return page.locator("table").filter(has_text="range, bearing")


def click_nav(page, label: str) -> None:
    page.get_by_role("button", name=label).click()


def test_pin_move_the_threshold_see_the_ghost_and_a_marked_difference(browser, ab_sequence: Path, tmp_path: Path,
                                                                       shots) -> None:
    from playwright.sync_api import expect

    from app.viewer import serve

    state = AppState.open(ab_sequence, cache_dir=tmp_path / "cache")
    viewer = serve(state, str(ab_sequence), "127.0.0.1", free_port())
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        last = state.frames - 1  # the whole path drawn
        type_number(page, "frame", last)
        wait_frame(page, last)
        page.get_by_text("nothing pinned").wait_for()
        time.sleep(1.0)  # the scene settles
        before = ghost_pixels(page)
        assert not viewer.scene.nodes["pinned"][0].visible
        page.get_by_role("button", name="Pin this solution as B").click()
        wait_until(lambda: viewer.state.pinned is not None and "B: pinned" in viewer.gui.ab_status.content, "the pin")
        pinned = viewer.state.pinned.solution
        page.get_by_text("B: pinned").wait_for()
        # Move A's threshold: B stays, and the associations now differ.
        redraws = viewer.redraws
        type_number(page, "association threshold (m)", 0.05)
        wait_until(lambda: tuning_done(viewer, state, redraws, threshold=0.05), "the re-solve at 0.05 m")
        assert viewer.state.pinned.solution is pinned and viewer.state.pinned.tuning.threshold == pytest.approx(1.0)
        diffs = state.ab_differences()
        assert diffs, "a 0.05 m threshold associates the office sequence differently from 1 m"
        expect(page.get_by_text(re.compile(rf"associations differ in {len(diffs)} of {state.frames} frames"))).to_be_visible()
        # The ghost: B's trajectory and landmarks drawn, in its colour, in the page's 3-D view.
        ghost, landmarks = viewer.scene.nodes["pinned"]
        assert ghost.visible and len(ghost.points) == last and landmarks.visible and len(landmarks.points) > 0
        wait_until(lambda: ghost_pixels(page) > before + 200, "B's ghost in the 3-D view", timeout=30)
        # The ATE plot has B's curve beside A's.
        labels = page.evaluate(f"() => {ATE_CHART}.series.map(s => s.label)")
        assert "SLAM" in labels and "B (pinned)" in labels, labels
        # The navigator jumps to the next A/B difference; the frame table marks its rows.
        click_nav(page, "Next A/B difference")
        later = [f for f in sorted(diffs) if f > last]
        target = later[0] if later else min(diffs)  # the navigator wraps
        wait_frame(page, target)
        marked = frame_table(page).locator("tr").filter(has_text="≠")
        expect(marked).to_have_count(len(diffs[target]))
        # The README's picture (docs/ab.png): the last difference; the plot, the table and B's summary in the panel.
        # (Moved by the server: the first number typed into the page after a navigator jump is dropped.)
        late = max(diffs)
        viewer.show(late)
        wait_frame(page, late)
        expect(marked).to_have_count(len(diffs[late]))
        page.set_viewport_size({"width": 1400, "height": 1200})
        for folder in ("Images", "Navigate", "Live tuning"):
            page.get_by_text(folder, exact=True).click()
        if page.locator(".mantine-Notification-closeButton").count():
            page.locator(".mantine-Notification-closeButton").first.click()
        page.get_by_text("ATE along the sequence").evaluate("e => e.scrollIntoView({block: 'start'})")
        time.sleep(1.0)  # the folders' folding drawn
        shots(page, "ab")
        # Unpin: B and its marks go.
        page.get_by_role("button", name="Unpin").click()
        page.get_by_text("nothing pinned").wait_for()
        expect(frame_table(page).locator("tr").filter(has_text="≠")).to_have_count(0)
        assert viewer.state.pinned is None and not viewer.scene.nodes["pinned"][0].visible
        assert errors == []
    finally:
        page.close()
        viewer.close()


def test_app_compare_opens_two_run_folders_as_a_and_b(browser, ab_sequence: Path, tmp_path: Path, shots) -> None:
    from types import SimpleNamespace

    from playwright.sync_api import expect

    cache = tmp_path / "cache"
    for name, threshold in (("a", "1.0"), ("b", "0.05")):
        made = slamscope("run", str(ab_sequence), "--out", str(tmp_path / name), "--assoc-threshold", threshold,
                         "--quiet", cache=cache)
        assert made.returncode == 0, made.stderr
    port = free_port()
    app = subprocess.Popen([sys.executable, "-m", "app.cli", "app", str(tmp_path / "a"), "--compare", str(tmp_path / "b"),
                            "--port", str(port), "--exit-after", "300"], cwd=REPO, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, env={**os.environ, "SLAMSCOPE_CACHE": str(cache)})
    errors: list[str] = []
    page = None
    try:
        line = ""
        while "open http" not in line:
            line = app.stdout.readline()
            assert line or app.poll() is None, "the app exited before serving"
        page = open_page(browser, SimpleNamespace(url=f"http://127.0.0.1:{port}"), errors)
        page.get_by_text("B: run b").wait_for()
        summary = page.get_by_text(re.compile(r"associations differ in \d+ of 100 frames"))
        expect(summary).to_be_visible()
        count = int(re.search(r"differ in (\d+) of", summary.inner_text()).group(1))
        assert count > 0, "runs at 1 m and 0.05 m associate differently"
        expect(page.get_by_text(re.compile(r"threshold 0\.05 \(A 1\)"))).to_be_visible()
        click_nav(page, "Next A/B difference")
        page.get_by_text(re.compile(r"Next A/B difference: frame \d+")).wait_for()
        expect(frame_table(page).locator("tr").filter(has_text="≠").first).to_be_visible()
        type_number(page, "frame", 99)
        wait_frame(page, 99)
        wait_until(lambda: ghost_pixels(page) > 200, "B's ghost in the 3-D view", timeout=30)
        shots(page, "ab-compare")
        assert errors == []
    finally:
        if page is not None:
            page.close()
        app.terminate()
        app.wait(30)


def scene_node(page, name: str) -> dict | None:
    """What the page's own scene tree holds of node `name`: whether it is shown, its type, and its label
    text or its number of points (viser's E2E hook, window.__viserSceneTree); None where it has none."""
    return page.evaluate("""(name) => {
        const node = window.__viserSceneTree?.getState()[name];
        if (!node) return null;
        const props = node.message.props ?? {};
        const points = props.points;
        return {visible: node.effectiveVisibility ?? node.visibility ?? true, type: node.message.type,
                text: props.text ?? null, bytes: points ? (points.byteLength ?? points.length) : 0};
    }""", name)


def test_the_corrected_map_layer_toggles_on_and_shows_its_error_summary(browser, viewer, app_state: AppState,
                                                                        shots) -> None:
    """Issue 12.3 in the page: the corrected-map layer, off at first, says in the room that there is no
    correction model; with the shipped model chosen in the page it draws the re-estimated landmarks,
    and the summary and the panel give the landmarks' error against the true objects before and after."""
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        type_number(page, "frame", app_state.frames - 1)  # every landmark made
        wait_frame(page, app_state.frames - 1)
        page.get_by_text("Layers", exact=True).click()
        box = row(page, "corrected map").locator("input[type=checkbox]")
        assert not box.is_checked()
        box.check()
        wait_until(lambda: (scene_node(page, "/map/corrected/none") or {}).get("visible") is True,
                   "the no-model note in the page's scene")
        assert "no correction model" in scene_node(page, "/map/corrected/none")["text"]
        page.get_by_text("Corrected map", exact=True).click()
        page.get_by_text("No corrected map: no correction model").wait_for()
        # The shipped paper-room model, chosen in the page's dropdown.
        page.get_by_role("combobox", name="model").click()
        page.get_by_role("option", name="paper-room", exact=True).click()  # not paper-room-turn-skid
        summary = page.get_by_text(re.compile(r"landmark error, \d+ landmarks vs true objects: SLAM map [\d.]+ m, "
                                              r"corrected map [\d.]+ m"))
        summary.wait_for()
        along = app_state.corrected_map()
        assert along is not None and along.scored
        assert f"corrected map {along.mean('after'):.3f} m" in summary.inner_text()
        wait_until(lambda: (scene_node(page, "/map/corrected/landmarks") or {}).get("visible") is True,
                   "the corrected landmarks in the page's scene")
        assert scene_node(page, "/map/corrected/none")["visible"] is False  # the note gone with the model chosen
        drawn = scene_node(page, "/map/corrected/landmarks")
        assert drawn["type"] == "PointCloudMessage" and drawn["bytes"] >= 3 * 2 * len(along.landmarks)  # x, y, z each
        table = page.locator("table").filter(has_text="SLAM map")
        table.wait_for()
        assert f"{along.mean('before'):.3f}" in table.inner_text() and f"{along.mean('after'):.3f}" in table.inner_text()
        shots(page, "05-corrected-map")
        box.uncheck()
        wait_until(lambda: scene_node(page, "/map/corrected/landmarks")["visible"] is False, "the layer hidden")
        assert errors == []
    finally:
        viewer.choose_model("none")  # the module's other tests see the viewer as it was
        viewer.set_layer("corrected_map", False)
        page.close()


def test_the_demo_page_answers_at_once_and_shows_its_preparation(browser, tmp_path: Path, shots) -> None:
    """Issue 12.4: `slamscope app` on the demo from an empty cache. The page answers before the demo
    sequence exists and shows the simulation's progress, frame by frame; the same tab becomes the
    debugger when it is ready, with no reload."""
    import signal
    import subprocess
    import sys
    import urllib.request

    from playwright.sync_api import expect

    frames, port, cache = 90, free_port(), tmp_path / "cache"
    url = f"http://127.0.0.1:{port}"
    made = cache / "demo" / f"paper-room-loop-seed7-{frames}" / "simulation.json"
    proc = subprocess.Popen([sys.executable, "-m", "app.cli", "app", "--demo-frames", str(frames), "--port", str(port)],
                            cwd=Path(__file__).parents[1], env={**os.environ, "SLAMSCOPE_CACHE": str(cache)},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)

    def answers() -> bool:
        try:
            with urllib.request.urlopen(url, timeout=1) as r:
                return r.status == 200
        except OSError:
            return False

    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.set_default_timeout(TIMEOUT_MS)
    try:
        wait_until(answers, "the page to answer", timeout=60)
        assert not made.exists()  # it answers before the sequence is there
        page.goto(url)
        # Its progress, frame by frame: the preparation's line while the first frames are made, then (the
        # progressive start: issue 18) the viewer's own status line over the frames made so far. A fast
        # machine may be past the first by the time the page loads.
        progress = rf"simulating the demo sequence.*frame (\d+) / {frames}|the (\d+) frames made so far of {frames}"

        def made_so_far() -> int | None:
            k = re.search(progress, page.locator("body").inner_text())
            return None if k is None else int(k.group(1) or k.group(2))

        seen: list[int | None] = []  # read once: the page may be ready by a second read, and show no progress
        wait_until(lambda: seen.append(made_so_far()) or seen[-1] is not None, "the start's progress shown", timeout=120)
        first = seen[-1]
        assert first is not None and first < frames  # shown while the simulation was under way
        shots(page, "06-preparing")

        def moved_on() -> bool:  # a later frame of the simulation, or the start complete
            now = made_so_far()
            return now is None or now > first

        wait_until(moved_on, "the simulation's progress to move on", timeout=120)
        # The same tab turns into the debugger.
        expect(status(page)).to_have_text(f"frame 0 / {frames - 1}", timeout=240_000)
        assert made.exists()
        expect(page.get_by_text("slamscope is preparing")).to_have_count(0)  # gone once the viewer is up
        assert row(page, "association threshold (m)").count() == 1
        shots(page, "07-prepared")
    finally:
        page.close()
        os.killpg(proc.pid, signal.SIGINT)
        out = proc.communicate(timeout=60)[0]
    assert f"slamscope app: open {url}" in out and f"slamscope app: ready at {url} ({frames} frames" in out, out[-2000:]


def test_the_sweep_panel_sweeps_in_the_page_and_sets_the_slider(browser, ab_sequence: Path, tmp_path: Path, shots) -> None:
    """The page's Sweep panel: run from its button, the curves drawn with the best value named, the best
    applied to the live slider (which re-solves); its picture is the README's (docs/sweep.png)."""
    from playwright.sync_api import expect

    from app.viewer import serve

    state = AppState.open(ab_sequence, cache_dir=tmp_path / "cache")
    viewer = serve(state, str(ab_sequence), "127.0.0.1", free_port())
    errors: list[str] = []
    page = open_page(browser, viewer, errors)
    try:
        page.set_viewport_size({"width": 1400, "height": 1300})
        for folder in ("Images", "This frame", "Navigate"):
            page.get_by_text(folder, exact=True).click()  # folded: the Sweep panel in view
        page.get_by_text("Sweep", exact=True).click()
        box = row(page, "range").locator("input")
        box.fill("0.05,0.3,1.0,2.0,4.0")
        box.press("Enter")
        wait_until(lambda: viewer.sweep.range.value == "0.05,0.3,1.0,2.0,4.0", "the range typed")
        page.get_by_role("button", name="Run sweep").click()
        wait_until(lambda: viewer.sweep.result is not None and len(viewer.sweep.result.rows) == 5, "the sweep", timeout=600)
        expect(page.get_by_text(re.compile(r"best: .*association f1"))).to_be_visible()
        assert viewer.sweep.result.rows[0].splits > viewer.sweep.result.rows[2].splits  # 0.05 m splits objects
        page.get_by_text("Sweep", exact=True).scroll_into_view_if_needed()
        time.sleep(1.0)  # the plots drawn
        shots(page, "sweep")
        best = viewer.sweep.result.best()["association_f1"]
        redraws = viewer.redraws
        page.get_by_role("button", name="Use the best").click()
        wait_until(lambda: tuning_done(viewer, state, redraws, threshold=best), "the best value applied", timeout=120)
        assert errors == []
    finally:
        page.close()
        viewer.close()
