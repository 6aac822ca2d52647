"""The page as a user meets it (issue 18 §2-4), below the browser: the player keeping real time, the
scene sending only what changed, labels that do not collide, the view presets, the legend, the
landmark looked at closely, bookmarks about a detection, and sessions that keep their title and
description. The real viewer on a real viser server, the real solution of a simulated sequence."""

from __future__ import annotations

import json
import re
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port

import app.style as style
from app.inspection import landmark_history, landmark_of
from app.state import AppState, Bookmark
from app.viewer.views import LABEL_SPACING, MAX_LABELS, follow, labelled, picked, top_down

SESSIONS = Path(__file__).resolve().parents[1] / "sessions"


@pytest.fixture(scope="module")
def state(short_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> AppState:
    return AppState.open(short_sequence, cache_dir=tmp_path_factory.mktemp("pagecache"))


@pytest.fixture()
def viewer(state: AppState, tmp_path_factory: pytest.TempPathFactory) -> Iterator:
    from app.viewer import serve
    from app.viewer.reach import Reach

    # The page may write under the tests' temporary folders (app.viewer.reach: else only the working folder).
    v = serve(state, "seq", "127.0.0.1", free_port(), reach=Reach.of(tmp_path_factory.getbasetemp()))
    yield v
    v.close()
    state.frame = 0


def test_labels_keep_apart_and_the_selected_one_comes_first() -> None:
    rng = np.random.default_rng(0)
    xy = rng.uniform(-3, 3, (60, 2))
    ids = list(range(100, 160))
    shown = labelled(ids, xy, np.zeros(3), observed={105, 106}, selected=150)
    assert 150 in shown and len(shown) <= MAX_LABELS
    at = {k: xy[ids.index(k)] for k in shown}
    assert all(np.hypot(*(at[a] - at[b])) >= LABEL_SPACING for a in shown for b in shown if a != b)
    # Far from the robot and not observed: no label.
    far = labelled([1, 2], np.array([[10.0, 0.0], [0.0, 12.0]]), np.zeros(3), set(), None)
    assert far == set()


def test_a_click_ray_picks_the_landmark_it_passes_and_the_views_look_where_they_say() -> None:
    xy = np.array([[1.0, 1.0], [3.0, 0.0]])
    origin = np.array([0.0, 0.0, 5.0])
    towards = np.array([3.0, 0.0, 0.02]) - origin
    assert picked(origin, towards, [7, 8], xy) == 8
    assert picked(origin, np.array([0.0, 0.0, -1.0]), [7, 8], xy) is None  # straight down at (0, 0): none near
    view = top_down((2.0, 1.0), 10.0)
    assert view.look_at == (2.0, 1.0, 0.0) and view.position[2] > 5 and abs(view.position[0] - 2.0) < 1e-9
    behind = follow(np.array([1.0, 2.0, np.pi / 2]))
    assert behind.position[1] < 2.0 < behind.look_at[1] and behind.position[2] > 1  # behind, above, looking ahead


def test_the_player_keeps_real_time_and_drops_frames_it_cannot_draw(viewer, state: AppState) -> None:
    """At 30 frames a second with a frame that takes over 60 ms to draw, each frame drawn is the one
    real time says (the first frame plus 30 a second since play), whatever the machine's load; the
    frames between are skipped, none drawn twice, and the player says what it reached."""
    shown: list[tuple[float, int]] = []
    drawn = viewer.show

    def slow_show(frame: int, force: bool = False) -> None:
        if frame != state.frame:  # a frame drawn (the frame slider's echo of it is not)
            shown.append((time.perf_counter(), frame))
            time.sleep(0.06)
        drawn(frame, force)

    viewer.show = slow_show
    viewer.gui.speed.value = 30
    t0 = time.perf_counter()
    viewer.player.playing = True
    time.sleep(2.0)
    viewer.player.playing = False
    deadline = time.monotonic() + 30
    while viewer.player.rate.playing and time.monotonic() < deadline:  # it says so once its last frame is drawn
        time.sleep(0.05)
    assert len(shown) >= 2  # (a loaded machine draws few)
    for t, frame in shown:  # the frame real time says at the moment it was chosen (the player polls every 20 ms)
        assert 30 * (t - t0 - 0.05) - 1 <= frame <= 30 * (t - t0) + 1, (t - t0, frame)
    frames = [f for _, f in shown]
    gaps = np.diff(frames)
    assert gaps.min() >= 1 and gaps.mean() > 1.5  # skipped, never shown twice
    rate = viewer.player.rate
    assert not rate.playing and rate.speed == 30 and 0 < rate.shown < 25 and rate.dropped > 3
    assert re.search(r"played at 30 fps: [\d.]+ frames/s shown", viewer.gui.rate.content)


def test_stepping_sends_only_the_layers_that_changed(viewer, state: AppState) -> None:
    made = [lm.first_frame for lm in state.solution.landmarks]
    quiet = next(i for i in range(5, state.frames - 1) if i not in made and i + 1 not in made)
    viewer.show(quiet)
    ellipses, landmarks_at = viewer.scene.drawn["ellipses"], viewer.scene.landmarks_drawn
    cloud = viewer.scene.nodes["point_cloud"][0]
    viewer.show(quiet + 1)
    assert viewer.scene.drawn["ellipses"] is ellipses and viewer.scene.landmarks_drawn is landmarks_at  # no new landmark
    assert viewer.scene.nodes["point_cloud"][0] is cloud  # the same node, its points updated in place
    assert viewer.scene.drawn["point_cloud"][-1] == quiet + 1


def test_true_objects_are_drawn_above_the_landmarks_and_the_legend_names_every_colour(viewer, state: AppState) -> None:
    from app.viewer.panels import legend

    marks = viewer.scene.nodes["true_objects"][0]
    assert len(marks.points) == 2 * len(state.sequence.world["objects"])
    landmarks = viewer.scene.nodes["landmarks"][0]
    assert marks.points[:, :, 2].min() > landmarks.points[:, 2].max()
    text = legend(state)
    colours = {tuple(int(h[k:k + 2], 16) for k in (0, 2, 4)) for h in re.findall(r"color:#([0-9a-f]{6})", text)}
    wanted = {v for v in vars(style).values() if isinstance(v, tuple) and len(v) == 3}
    wanted |= set(style.TRAJECTORY_COLOURS.values()) | set(style.PALETTE)
    wanted |= {style.label_colour(lm.label) for lm in state.solution.landmarks}
    assert wanted <= colours, wanted - colours
    assert viewer.gui.legend.content == text


def test_times_count_from_the_first_frame(viewer, state: AppState) -> None:
    viewer.show(0)
    assert "t = 0.00 s" in viewer.gui.status.content
    viewer.show(30)
    t = state.solution.records[30].stamp - state.solution.records[0].stamp
    assert f"t = {t:.2f} s" in viewer.gui.status.content


def test_a_landmark_looked_at_closely(viewer, state: AppState) -> None:
    """Its every observation as a ray from the pose that saw it, its spread shrinking as observations
    come in, its error against the true object its observations came from; the panel says so."""
    lm = max(state.solution.landmarks, key=lambda x: x.observations)
    h = landmark_history(state, lm.id)
    assert len(h.frames) == lm.observations and np.all(np.diff(h.frames) >= 0)
    assert np.all(np.diff(h.sigma2) <= 1e-12) and h.sigma2[-1] < h.sigma2[0]  # information only adds up
    assert h.true_object is not None and h.true_object["label"] == lm.label and h.seen_as > lm.observations / 2
    assert h.error < 0.5 and np.isfinite(h.errors).sum() > 0
    assert viewer.select_landmark(lm.id)
    rays = viewer.scene.nodes["selected"][0]
    assert rays.visible and len(rays.points) == lm.observations
    assert np.allclose(rays.points[:, 0, :2], h.poses[:, :2]) and np.allclose(rays.points[:, 1, :2], h.points)
    text = viewer.gui.landmark_text.content
    assert f"{lm.label} #{lm.id}" in text and f"{lm.observations} observations" in text and f"{h.error:.3f} m" in text
    assert len(viewer.gui.landmark_plot.data[0]) == lm.observations
    assert not viewer.select_landmark(10_000) and "no landmark #10000" in viewer.gui.landmark_text.content
    assert not viewer.scene.nodes["selected"][0].visible


def test_a_bookmark_highlights_its_detection_and_selects_its_landmark(viewer, state: AppState) -> None:
    frame = next(r.index for r in state.solution.records if r.associations and r.index > 10)
    record = state.solution.records[frame]
    detection = record.observations[record.associations[0].observation].detection
    state.bookmarks = [Bookmark(frame, "this box's cluster", detection)]
    try:
        viewer.show(0)
        assert viewer.navigate("bookmark") == frame
        assert viewer.selection.id == landmark_of(record, detection) is not None
        assert f"detection {detection}" in viewer.gui.nav_status.content and "highlighted" in viewer.gui.nav_status.content
        # The highlight is drawn: the image differs from the same frame without it.
        from app.viewer import drawing

        rgb = state.sequence.frame(frame).rgb()
        assert not np.array_equal(drawing.annotated_rgb(rgb, record, highlight={detection}), drawing.annotated_rgb(rgb, record))
        # A bookmark made in the page takes the detection its note names.
        viewer.add_bookmark(f"detection {detection} is the one")
        assert state.bookmarks[0].detection == detection
    finally:
        state.bookmarks = []


def test_labels_of_the_image_never_cover_another_box() -> None:
    from app.viewer.drawing import _covered, _label_spots

    big, small = (100, 100, 300, 300), (110, 80, 140, 100)  # a small box just above the big one, where its label goes
    spots = _label_spots(big, 90, 18, (480, 640, 3))
    best = min(spots, key=lambda r: _covered(r, [small]))
    assert _covered(best, [small]) == 0 and best != spots[0]


def _kept(shipped: object, saved: object) -> bool:
    """Every value of `shipped` is in `saved` as it was (objects may gain keys: layers the session did not
    name, settings a later slamscope added, each at its default)."""
    if isinstance(shipped, dict):
        return isinstance(saved, dict) and all(k in saved and _kept(v, saved[k]) for k, v in shipped.items())
    return shipped == saved


@pytest.mark.parametrize("name", ["occlusion-demo.json", "threshold-tuning.json", "lstm-correction.json",
                                  "turn-skid-correction.json"])
def test_saving_a_shipped_session_from_the_page_keeps_every_field(name: str, tmp_path: Path) -> None:
    """Issue 18 §4: opened and saved from the page, a shipped session keeps its title, description,
    bookmarks (with their detections), settings, model, frame, layers and pin (before, saving blanked
    the title and the description)."""
    from app.session import open_session
    from app.viewer import serve

    path = SESSIONS / name
    shipped = json.loads(path.read_text())
    state, session = open_session(path)
    from app.viewer.reach import Reach

    viewer = serve(state, session.sequence, "127.0.0.1", free_port(), path, session.layers, reach=Reach.of(tmp_path))
    try:
        assert session.title and viewer.gui.meta.content.startswith(f"### {session.title}")
        assert viewer.gui.title.value == session.title and viewer.gui.description.value == session.description
        out = tmp_path / name
        assert viewer.save_session(out) is not None
        saved = json.loads(out.read_text())
        assert _kept(shipped, saved), (shipped, saved)
        # Edited in the page, kept on save and shown again on reopening.
        viewer.set_meta("My title", "what to look at")
        viewer.save_session(out)
        assert viewer.open_session(out) is not None
        assert viewer.title == "My title" and "what to look at" in viewer.gui.meta.content
    finally:
        viewer.close()


def test_an_export_from_the_page_can_be_cancelled_and_writes_nothing(viewer, tmp_path: Path) -> None:
    """Cancelled at its first progress report, as "Cancel export" would: no recording, no partial file."""
    out = tmp_path / "page.rrd"
    told = viewer.gui.show_export

    def show_export(what: str | None, share: float = 0.0) -> None:
        told(what, share)
        if what is not None and share > 0:
            viewer.cancel_export()

    viewer.gui.show_export = show_export
    viewer.export_rerun(out)
    deadline = time.monotonic() + 120
    while not viewer.gui.file_status.content.startswith("cancelled: ") and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "cancelled: rerun recording" in viewer.gui.file_status.content
    assert list(tmp_path.iterdir()) == [] and not viewer.gui.export_bar.visible
    viewer.gui.show_export = told
    viewer.export_rerun(out)  # and the next one runs to its end
    while not viewer.gui.file_status.content.startswith("wrote ") and time.monotonic() < deadline:
        time.sleep(0.05)
    assert out.is_file(), viewer.gui.file_status.content


def test_the_depth_image_is_turbo_coloured_and_black_without_a_reading() -> None:
    import cv2

    from app.viewer.drawing import coloured_depth

    depth = np.linspace(0.0, 6.0, 48 * 64, dtype=np.float32).reshape(48, 64)[::2, ::2]  # a strided view, as the page's
    depth[3, 4], depth[5, 6] = np.nan, -1.0
    out = coloured_depth(depth)
    assert out.shape == (*depth.shape, 3) and out.dtype == np.uint8 and out.flags.c_contiguous
    scaled = np.clip(np.nan_to_num(depth) / 5.0 * 255, 0, 255).astype(np.uint8)
    turbo = cv2.applyColorMap(scaled, cv2.COLORMAP_TURBO)[:, :, ::-1]
    reading = depth > 0
    assert np.array_equal(out[reading], turbo[reading])
    assert not out[~reading].any() and (~reading).sum() >= 3  # the first pixel (0 m), the nan, the negative
