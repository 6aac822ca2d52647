"""The app's state, navigator, sessions and the viser server, driven through their own APIs."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_error, free_port, refused, slamscope, wait_until

from app.navigator import changed_association_frames, next_frame, unclustered_frames
from app.session import open_session, read_session, session_of, write_session
from app.state import AppState, Bookmark
from app.viewer.reach import Reach
from slam.core.errors import InputError
from slam.core.progress import SILENT


@pytest.fixture(scope="module")
def opened_state(drift_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> AppState:
    return AppState.open(drift_sequence, cache_dir=tmp_path_factory.mktemp("appcache"))


@pytest.fixture()
def state(opened_state: AppState) -> Iterator[AppState]:
    """The module's state (its front-end runs once), put back as it was after each test, so that
    no test depends on what another tuned before it."""
    s = opened_state
    tuning, frame, bookmarks, model = s.tuning, s.frame, list(s.bookmarks), s.model_name
    yield s
    if s.tuning != tuning:
        s.retune(tuning)
    s.frame, s.bookmarks = frame, bookmarks
    s.set_model(model or "none")


def test_retune_re_solves_and_keeps_the_previous_solution(state: AppState) -> None:
    base = state.tuning
    loose = state.retune(replace(base, threshold=3.0))
    before = state.solution
    tight = state.retune(replace(base, threshold=0.05))
    assert state.previous is before
    assert tight.landmarks_after > loose.landmarks_after  # a tight gate makes more landmarks
    assert tight.ate_before == pytest.approx(loose.ate_after)
    assert not np.allclose(state.solution.trajectory, before.trajectory)
    changed = changed_association_frames(before.records, state.solution.records)
    assert changed and all(0 <= f < state.frames for f in changed)
    # The same parameters give the same trajectory whatever was tried before.
    again = state.retune(replace(base, threshold=3.0))
    assert again.ate_after == pytest.approx(loose.ate_after)
    assert np.allclose(state.solution.trajectory, before.trajectory)
    state.retune(base)


def test_the_before_and_after_of_a_change_are_exact_solutions(opened_state: AppState, drift_sequence: Path) -> None:
    """The app opens on the exact solution (`slamscope run`'s), and the table's before and after of a
    change are exact solutions too: going back gives the opening solution's figures."""
    from slam.backend.solve import solve

    fresh = AppState.open(drift_sequence, cache_dir=opened_state.cache_dir)
    opening = fresh.solution
    assert fresh.exact and np.array_equal(opening.trajectory, solve(fresh.frontend).trajectory)
    change = fresh.retune(replace(fresh.tuning, threshold=0.5))
    assert change.exact and change.ate_before == pytest.approx(fresh.mean_ate(opening.trajectory), abs=1e-12)
    assert change.landmarks_before == len(opening.landmarks)
    assert fresh.previous is opening  # what the navigator compares with is the solution shown before
    back = fresh.retune(replace(fresh.tuning, threshold=opening.settings["associator"]["threshold"]))
    assert np.array_equal(fresh.solution.trajectory, opening.trajectory)
    assert back.ate_before == pytest.approx(change.ate_after, abs=1e-12)
    assert back.ate_after == pytest.approx(change.ate_before, abs=1e-12) and back.landmarks_after == len(opening.landmarks)


def test_confidence_filter_drops_observations(state: AppState) -> None:
    base = state.tuning
    n_before = sum(len(r.observations) for r in state.solution.records)
    state.retune(replace(base, min_confidence=0.99))
    n_after = sum(len(r.observations) for r in state.solution.records)
    assert n_after < n_before
    state.retune(base)


def test_navigator_finds_the_frames_it_names(state: AppState) -> None:
    records = state.solution.records
    errors = state.errors(state.solution.trajectory)
    assert next_frame("largest-error", records, 0, errors=errors) == int(np.nanargmax(errors))
    new = next_frame("new-landmark", records, 0)
    assert new is not None and any(a.new for a in records[new].associations)
    assert next_frame("new-landmark", records, new) != new or len([r for r in records if any(a.new for a in r.associations)]) == 1
    for f in unclustered_frames(records):
        assert any(c is None for c in records[f].clusters)
    assert next_frame("bookmark", records, 50, bookmarks=[10, 60]) == 60
    assert next_frame("bookmark", records, 70, bookmarks=[10, 60]) == 10  # wraps
    assert next_frame("association-change", records, 0, previous=None) is None


def test_session_round_trip_and_refusals(state: AppState, drift_sequence: Path, tmp_path: Path) -> None:
    state.bookmarks = [Bookmark(12, "box cut by the edge")]
    state.frame = 40
    state.retune(replace(state.tuning, threshold=0.7))
    path = tmp_path / "s.json"
    write_session(session_of(state, str(drift_sequence)), path)
    data = json.loads(path.read_text())
    # Each value once, in its home: no "tuning" beside the settings (schema 2).
    assert data["kind"] == "slamscope-session" and data["schema"] == 2 and "tuning" not in data
    assert data["settings"]["association"]["threshold"] == 0.7
    reopened, session = open_session(path, cache_dir=state.cache_dir)
    assert reopened.frame == 40 and reopened.tuning.threshold == 0.7
    # Shows what was saved (the cached front-end keeps 6 decimals, hence the tolerance).
    assert np.allclose(reopened.solution.trajectory, state.solution.trajectory, atol=1e-4)
    assert [(b.frame, b.note) for b in reopened.bookmarks] == [(12, "box cut by the edge")]
    # A damaged file gives one line and is never overwritten.
    damaged = tmp_path / "damaged.json"
    damaged.write_text('{"kind": "slamscope-session", "schema": 1,\n "sequence": ')
    with pytest.raises(InputError, match="line 2"):
        read_session(damaged)
    with pytest.raises(InputError):
        write_session(session, damaged)
    assert damaged.read_text().endswith('"sequence": ')
    newer = tmp_path / "newer.json"
    newer.write_text(json.dumps({**session.as_dict(), "schema": 99}))
    with pytest.raises(InputError, match="newer"):
        read_session(newer)
    with pytest.raises(InputError):
        write_session(session, newer)
    assert json.loads(newer.read_text())["schema"] == 99


def test_viewer_steps_tunes_and_saves(state: AppState, drift_sequence: Path, tmp_path: Path) -> None:
    from app.viewer import serve

    viewer = serve(state, str(drift_sequence), "127.0.0.1", free_port(), reach=Reach.of(tmp_path))
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        first = viewer.gui.rgb_image.image.copy()
        viewer.gui.frame_slider.value = 60  # as a browser would: the slider's update handler steps
        deadline = time.monotonic() + 5
        while state.frame != 60 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert state.frame == 60 and "frame 60" in viewer.gui.status.content
        assert not np.array_equal(first, viewer.gui.rgb_image.image)
        before = state.solution.trajectory.copy()
        viewer.gui.sliders["threshold"].value = 0.05
        # Done when the re-solved solution is drawn and its before/after summary shown.
        assert wait_until(lambda: state.tuning.threshold == pytest.approx(0.05) and state.exact
                          and "re-solved in" in viewer.gui.tuning_status.content
                          and not np.allclose(before, state.solution.trajectory), timeout=20)
        assert "before" in viewer.gui.tuning_status.content
        target = viewer.navigate("largest-error")
        assert target == state.frame
        viewer.add_bookmark("look here")
        assert any(b.note == "look here" for b in state.bookmarks)
        saved = viewer.save_session(tmp_path / "from-viewer.json")
        assert saved is not None and read_session(tmp_path / "from-viewer.json").frame == state.frame
        saved_frame = state.frame
        viewer.show(3)
        assert viewer.open_session(tmp_path / "from-viewer.json") is not None  # reopened in the same server
        assert viewer.state is not state and viewer.state.frame == saved_frame
        assert viewer.state.tuning.threshold == pytest.approx(0.05)
        assert float(viewer.gui.sliders["threshold"].value) == pytest.approx(0.05)
        assert any(b.note == "look here" for b in viewer.state.bookmarks)
        assert f"frame {saved_frame}" in viewer.gui.status.content
        assert viewer.open_session(tmp_path / "missing.json") is None and "not opened" in viewer.gui.file_status.content
        state = viewer.state
        # Drawing from several threads at once (several tabs, the player) neither deadlocks nor fails.
        threads = [threading.Thread(target=lambda k=k: [viewer.show(k * 10 + j) for j in range(5)]) for k in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(30)
        assert not any(t.is_alive() for t in threads)
    finally:
        viewer.close()


def test_app_command_errors_are_one_line(tmp_path: Path) -> None:
    assert_clean_error(slamscope("app", str(tmp_path / "missing")), "missing")
    bad = tmp_path / "bad.json"
    bad.write_text("{")
    assert_clean_error(slamscope("app", str(bad)), "bad.json")


def test_the_app_exports_its_current_run_to_rerun(state: AppState, tmp_path: Path) -> None:
    from app.viewer.exporting import export_state_rerun

    out = tmp_path / "app.rrd"
    info = export_state_rerun(state, out, every=40)
    assert out.is_file() and out.stat().st_size == info["bytes"] > 0
    every_40th = len(range(0, state.frames, 40))
    assert info["frames"] == state.frames and every_40th <= info["frames_logged"] <= every_40th + 1  # and the last


def test_a_run_folder_opens_with_its_sequence_and_settings(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    rundir, metrics = drift_run
    opened = AppState.open(rundir, cache_dir=tmp_path)
    assert opened.frames == metrics["frames"]
    assert opened.mean_ate(opened.solution.trajectory) == pytest.approx(metrics["slam"]["ate_mean"], abs=1e-6)


def test_the_grid_covers_the_room_and_layers_toggle_by_visibility(state: AppState, drift_sequence: Path) -> None:
    from app.viewer import Viewer

    viewer = Viewer(state, str(drift_sequence), "127.0.0.1", free_port())
    try:
        # The room's bounds reach the grid (once the check for them was never true, and the grid took
        # the area the robot drove instead).
        x0, y0, x1, y1 = state.sequence.world["bounds"]
        grid = viewer.scene.grid
        assert (grid.width, grid.height) == pytest.approx((x1 - x0, y1 - y0))
        assert tuple(grid.position) == pytest.approx(((x0 + x1) / 2, (y0 + y1) / 2, 0.0))
        # A layer is turned off and on through its nodes' .visible, without redrawing the frame; the
        # ellipses go with the landmarks.
        redraws = viewer.redraws
        for layer, with_it in (("point_cloud", ()), ("true_objects", ()), ("landmarks", ("ellipses",))):
            viewer.set_layer(layer, False)
            assert not any(n.visible for k in (layer, *with_it) for n in viewer.scene.nodes[k]), layer
            viewer.set_layer(layer, True)
            assert viewer.scene.nodes[layer] and all(n.visible for n in viewer.scene.nodes[layer]), layer
        assert viewer.redraws == redraws
        state.live_frontend().prepare()  # the pass the viewer began on opening, done before it closes
    finally:
        viewer.close()


def test_the_shipped_lstm_session_shows_a_correction_closer_to_the_truth(tmp_path: Path) -> None:
    """sessions/lstm-correction.json: a paper-preset drive no model saw, opened as a user would (its
    demo sequence simulated on first use); the shipped model's corrected trajectory is the one the
    ATE plot's second curve draws, and it is much closer to the ground truth than iSAM2's."""
    from app.session import open_session

    path = Path(__file__).parents[1] / "sessions" / "lstm-correction.json"
    state, session = open_session(path)
    assert session.model == "paper-room" and session.sequence["demo"]["preset"] == "paper"
    assert state.settings.backend.robust == "none"  # the preset's back-end, from the session
    slam, corrected = state.mean_ate(state.solution.trajectory), state.mean_ate(state.correct())
    assert slam > 0.17 and corrected < 0.5 * slam, (slam, corrected)  # the paper's band, and issue 9's bar
    assert f"iSAM2 {slam:.3f} m" in session.description and f"model ({state.model.describe()}" in session.description


# -- A/B: a pinned solution (B) beside the current one (A) -------------------------------------
@pytest.fixture(scope="module")
def short_run(short_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A run folder of another sequence than the drift one (and the cache its front-end is in)."""
    from slam.pipeline import RunSettings, run

    out, cache = tmp_path_factory.mktemp("run") / "short", tmp_path_factory.mktemp("shortcache")
    run(short_sequence, out, RunSettings(), cache_dir=cache, progress=SILENT)
    return out, cache


def test_a_pinned_solution_stays_while_the_sliders_change_a(state: AppState) -> None:
    import app.viewer.drawing as drawing
    import app.viewer.panels as viewer_panels

    base = state.tuning
    try:
        pinned = state.pin()
        b, trajectory = pinned.solution, pinned.solution.trajectory.copy()
        assert state.ab_differences() == {}  # A is B
        state.retune(replace(base, threshold=0.05))
        assert state.pinned is pinned and pinned.solution is b and np.array_equal(b.trajectory, trajectory)
        assert pinned.tuning.threshold == base.threshold and state.tuning.threshold == 0.05
        diffs = state.ab_differences()
        assert diffs and all(diffs.values())
        assert sorted(diffs) == changed_association_frames(b.records, state.solution.records)  # the navigator's comparison
        # Up to the first difference both made the same map, so there a tighter gate can only have made a
        # new landmark of a detection that B matched to an old one.
        first = min(diffs)
        a_new = {state.solution.records[first].observations[a.observation].detection: a.new
                 for a in state.solution.records[first].associations}
        b_new = {b.records[first].observations[a.observation].detection: a.new for a in b.records[first].associations}
        assert any(a_new.get(d) and b_new.get(d) is False for d in diffs[first]), (a_new, b_new, diffs[first])
        # The navigator steps through them and wraps; the frame table marks each differing detection.
        frames = sorted(diffs)
        assert next_frame("ab-difference", state.solution.records, first, pinned=b.records) == (frames + [first])[1]
        assert next_frame("ab-difference", state.solution.records, frames[-1], pinned=b.records) == first
        table = drawing.frame_table(state.solution.records[first], b.records[first], diffs[first])
        assert table.count(drawing.AB_MARK) == len(diffs[first])
        assert drawing.AB_MARK not in drawing.frame_table(state.solution.records[first])
        # B's curve in the ATE plot, and its summary says how it differs.
        data = viewer_panels.plot_data(state)
        assert len(data) == len(viewer_panels.plot_series())
        assert np.array_equal(data[-1], pinned.errors, equal_nan=True)
        assert not np.array_equal(data[1], data[-1], equal_nan=True)
        assert "threshold 1 (A 0.05)" in viewer_panels.ab_summary(state)
        assert f"differ in **{len(diffs)}** of {state.frames}" in viewer_panels.ab_summary(state)
        state.unpin()
        assert state.pinned is None and state.ab_differences() == {}
        assert next_frame("ab-difference", state.solution.records, 0, pinned=None) is None
        assert np.isnan(viewer_panels.plot_data(state)[-1]).all()
    finally:
        state.unpin()


def test_a_session_keeps_the_pin_and_reopens_the_same_b(state: AppState, drift_sequence: Path, tmp_path: Path) -> None:
    base = state.tuning
    try:
        # B with another front-end too (cluster tolerance): reopening re-runs segmentation for it.
        state.retune(replace(base, threshold=0.7, cluster_tolerance=0.1))
        state.pin()
        state.retune(replace(base, threshold=0.05))
        path = tmp_path / "ab.json"
        write_session(session_of(state, str(drift_sequence)), path)
        data = json.loads(path.read_text())
        assert data["schema"] == 2 and data["pin"]["settings"]["association"]["threshold"] == 0.7
        assert data["pin"]["settings"]["segmentation"]["cluster_tolerance"] == 0.1
        reopened, _ = open_session(path, cache_dir=state.cache_dir)
        assert reopened.tuning.threshold == 0.05 and reopened.tuning.cluster_tolerance == base.cluster_tolerance
        assert reopened.pinned.tuning.threshold == 0.7 and reopened.pinned.tuning.cluster_tolerance == 0.1
        assert np.allclose(reopened.pinned.solution.trajectory, state.pinned.solution.trajectory, atol=1e-4)
        assert len(reopened.pinned.solution.landmarks) == len(state.pinned.solution.landmarks)
        assert sorted(reopened.ab_differences()) == sorted(state.ab_differences())
        # A session without a pin (every one written before it) opens with nothing pinned.
        del data["pin"]
        old = tmp_path / "old.json"
        old.write_text(json.dumps(data))
        assert open_session(old, cache_dir=state.cache_dir)[0].pinned is None
        # A bad pin is one line naming the key.
        for pin, needle in ((3, '"pin"'), ({"settings": {"association": {"threshold": -1.0}}}, "pin.settings.association"),
                            ({"run": ""}, '"pin.run"'), ({"settings": {}, "run": "x"}, '"pin"')):
            bad = tmp_path / "bad-pin.json"
            bad.write_text(json.dumps({**data, "pin": pin}))
            with pytest.raises(InputError, match=re.escape(needle)):
                read_session(bad)
    finally:
        state.unpin()


def test_a_compare_run_is_b_as_written_and_a_session_reopens_it(opened_state: AppState, drift_run: tuple[Path, dict],
                                                               drift_sequence: Path, short_run: tuple[Path, Path],
                                                               tmp_path: Path) -> None:
    from slam.io.runfolder import open_run

    rundir, metrics = drift_run
    state = AppState.open(drift_sequence, cache_dir=opened_state.cache_dir)  # opened as the run was made
    assert state.exact  # A: the exact solve at the run's own settings
    pinned = state.compare_run(rundir)
    assert pinned.run == rundir.resolve() and pinned.label == f"run {rundir.name}"
    assert np.allclose(pinned.solution.trajectory, open_run(rundir).poses("estimate"))
    assert np.nanmean(pinned.errors) == pytest.approx(metrics["slam"]["ate_mean"], abs=1e-5)
    assert state.ab_differences() == {}  # the same solve as A
    state.retune(replace(state.tuning, threshold=0.05))
    assert state.ab_differences() and state.pinned is pinned
    path = tmp_path / "compare.json"
    write_session(session_of(state, str(drift_sequence)), path)
    assert json.loads(path.read_text())["pin"] == {"run": str(rundir.resolve())}
    reopened, _ = open_session(path, cache_dir=state.cache_dir)
    assert reopened.pinned.run == pinned.run
    assert np.array_equal(reopened.pinned.solution.trajectory, pinned.solution.trajectory, equal_nan=True)
    assert sorted(reopened.ab_differences()) == sorted(state.ab_differences())
    # Refused, with B unchanged: a folder that is not a run, a run of another sequence.
    with pytest.raises(InputError, match="not a run folder"):
        state.compare_run(tmp_path)
    with pytest.raises(InputError, match="does not match the run"):
        state.compare_run(short_run[0])
    assert state.pinned is pinned


def test_app_compare_refuses_a_non_run_folder_and_another_sequence(short_run: tuple[Path, Path],
                                                                   drift_run: tuple[Path, dict], tmp_path: Path,
                                                                   capfd: pytest.CaptureFixture,
                                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    rundir, cache = short_run
    monkeypatch.setenv("SLAMSCOPE_CACHE", str(cache))  # A's front-end from the run's cache: no progress bar
    refused(capfd, ["app", str(rundir), "--compare", str(tmp_path)], "--compare", str(tmp_path), "not a run folder")
    refused(capfd, ["app", str(rundir), "--compare", str(drift_run[0])], "--compare", str(drift_run[0]),
            "does not match the run")


def test_the_viewer_pins_compares_and_unpins(state: AppState, drift_sequence: Path, drift_run: tuple[Path, dict],
                                             tmp_path: Path) -> None:
    from app.viewer import serve

    viewer = serve(state, str(drift_sequence), "127.0.0.1", free_port(), reach=Reach.of(tmp_path, drift_run[0]))
    try:
        assert not viewer.scene.nodes["pinned"][0].visible and "nothing pinned" in viewer.gui.ab_status.content
        assert not viewer.compare_run("") and "give a run folder" in viewer.gui.ab_status.content
        assert not viewer.compare_run(tmp_path) and "not a run folder" in viewer.gui.ab_status.content
        assert state.pinned is None
        viewer.gui.compare_path.value = str(drift_run[0])  # as typed into the field; the button hands it on
        assert viewer.compare_run(viewer.gui.compare_path.value)
        assert state.pinned.run == drift_run[0].resolve() and f"B: run {drift_run[0].name}" in viewer.gui.ab_status.content
        assert "B (run" in viewer.gui.ate_text.content
        viewer.show(state.frames - 1)
        assert all(n.visible for n in viewer.scene.nodes["pinned"])
        assert len(viewer.scene.nodes["pinned"][0].points) == state.frames - 1  # B's path up to the frame
        assert "| B (pinned) |" in viewer.gui.table.content
        viewer.pin()  # the current solution replaces the run as B
        assert state.pinned.run is None and state.pinned.solution is state.solution
        viewer.unpin()
        assert state.pinned is None and not viewer.scene.nodes["pinned"][0].visible
        assert "| B (pinned) |" not in viewer.gui.table.content
    finally:
        state.unpin()
        viewer.close()


def test_the_map_along_the_truth_beats_the_map_along_a_bent_trajectory(state: AppState) -> None:
    """The corrected map's logic (what the app's corrected-map layer draws): landmarks re-estimated along
    the ground truth sit closer to their true objects than the SLAM map's, and closer than along the
    truth bent by a random walk; the SLAM map's side is the run's own landmark error."""
    from slam.eval.metrics import landmark_position_errors

    truth = state.ground_truth
    assert state.alignment == "none"  # simulated wheel odometry: the solution is in the world's frame
    rng = np.random.default_rng(0)
    walk = np.cumsum(rng.normal(0.0, 0.01, (len(truth), 2)), axis=0)  # ~0.2 m off by the end
    bent = truth + np.column_stack([walk, np.zeros(len(truth))])
    along_truth, along_bent = state.map_along(truth), state.map_along(bent)
    assert len(along_truth.scored) >= 5 and along_truth.scored == along_bent.scored
    assert along_truth.mean("after") < along_bent.mean("after")
    assert along_truth.mean("after") < along_truth.mean("before")
    own = landmark_position_errors(state.solution.landmarks, state.sequence.world)
    assert own["landmarks_scored"] == len(along_truth.scored)
    assert along_truth.mean("before") == pytest.approx(own["mean"])
    assert {lm.id for lm in along_truth.landmarks} == {lm.id for lm in state.solution.landmarks}


def test_the_corrected_map_follows_the_model_and_says_when_there_is_none(state: AppState) -> None:
    from app.viewer.panels import ate_summary, corrected_map_table

    state.set_model("none")
    assert state.corrected_map() is None
    assert "no correction model" in corrected_map_table(state) and "landmark error" not in ate_summary(state)
    state.set_model("paper-room")
    along = state.corrected_map()
    assert along is not None and state.corrected_map() is along  # once per correction
    assert along.landmarks and along.scored
    shifted = [np.linalg.norm(a.position - b.position) for a, b in zip(along.landmarks, state.solution.landmarks,
                                                                        strict=True)]
    assert max(shifted) > 1e-3  # re-estimated, not the SLAM map again
    summary = ate_summary(state)
    assert f"SLAM map {along.mean('before'):.3f} m, corrected map **{along.mean('after'):.3f} m**" in summary
    table = corrected_map_table(state)
    assert table.count("\n| ") == len(along.scored) + 2  # header, the landmarks, the mean
    state.retune(replace(state.tuning, threshold=0.6))  # a new solution: a new correction, a new map
    assert state.corrected_map() is not along


def test_a_frames_errors_are_kept_per_solution_and_made_again_after_a_change(state: AppState) -> None:
    """AppState keeps a frame's errors and the odometry's poses while the solution is the current one
    (read-only: a caller cannot change what the next frame reads), and makes them again for another."""
    first = state.errors(state.solution.trajectory)
    assert first is state.errors(state.solution.trajectory) and not first.flags.writeable
    with pytest.raises(ValueError):
        first[0] = 0.0
    from app.viewer.frame_view import FrameView

    odometry = FrameView(state, 3).poses["odometry"]
    assert odometry is FrameView(state, 4).poses["odometry"] and np.array_equal(odometry, state.solution.odometry)
    base = state.tuning
    state.retune(replace(base, threshold=0.3))
    again = state.errors(state.solution.trajectory)
    assert again is not first
    from slam.eval.metrics import position_errors

    assert np.array_equal(again, position_errors(state.aligned(state.solution.trajectory)[:, :2], state.ground_truth[:, :2]),
                          equal_nan=True)
    state.retune(base)
