"""The page explains what it shows (issue: failures explained, association truth in the page, a sweep):
the run's warnings, the odometry's error beside SLAM's under the same alignment, why each detection has
no cluster, the true objects and the wrong decisions in the frame table, a "before" column after a
change, the largest step error, and the sweep in the page and on the command line giving the same rows."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import free_port

import app.viewer.drawing as drawing
import app.viewer.panels as panels
from app.navigator import next_frame
from app.state import AppState
from app.viewer.frame_view import FrameView
from slam.core.geometry import matrix_to_quat, quat_to_matrix
from slam.core.progress import SILENT
from slam.core.trajectory import TumTrajectory
from slam.io.formats import format_tum_trajectory, read_tum_trajectory
from slam.pipeline import RunSettings, run
from slam.sim.simulate import SimulationSettings, simulate


def slamscope(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, cwd=cwd)


@pytest.fixture(scope="module")
def office(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The office world's close objects: at 0.05 m the associator splits objects, at 1 m it mostly does not."""
    return simulate(SimulationSettings(world="office", trajectory="loop", frames=120, seed=3),
                    tmp_path_factory.mktemp("seq") / "office", progress=SILENT)


@pytest.fixture(scope="module")
def state(office: Path, tmp_path_factory: pytest.TempPathFactory) -> AppState:
    return AppState.open(office, cache_dir=tmp_path_factory.mktemp("cache"))


@pytest.fixture(scope="module")
def bobbing(office: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sequence as a handheld camera's: no wheel odometry (visual odometry, an SE(2)-aligned run),
    and a ground truth that bobs 0.4 m and pitches 30 degrees (the planarity warning)."""
    seq = tmp_path_factory.mktemp("hand") / "bobbing"
    shutil.copytree(office, seq)
    (seq / "slamscope-output.json").unlink()
    (seq / "odometry.txt").unlink()
    gt = read_tum_trajectory(seq / "groundtruth.txt")
    t = np.linspace(0, 2 * np.pi, len(gt))
    tilt = np.array([[[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]] for a in np.radians(30) * np.sin(t)])
    xyz = gt.xyz + np.column_stack([np.zeros((len(gt), 2)), 0.4 * np.sin(t)])
    (seq / "groundtruth.txt").write_text(format_tum_trajectory(TumTrajectory(gt.stamps, xyz,
                                                                             matrix_to_quat(quat_to_matrix(gt.quat) @ tilt))))
    return seq


def test_the_page_shows_the_runs_warnings_and_the_odometry_beside_slam(bobbing: Path, tmp_path: Path) -> None:
    metrics, _ = run(bobbing, tmp_path / "run", RunSettings(), cache_dir=tmp_path / "cache", progress=SILENT)
    s = AppState.open(bobbing, cache_dir=tmp_path / "cache")
    assert s.alignment == metrics["alignment"] == "se2"
    found = s.findings()
    assert found.warnings == metrics["warnings"]  # what `slamscope run` printed, word for word
    assert any("not on a planar robot" in w for w in found.warnings)
    assert "not on a planar robot" in panels.warnings_text(s)
    # The odometry's own SE(2) alignment, as metrics.json's: its mean error is that ATE, and it is drawn.
    assert np.nanmean(found.odometry_errors) == pytest.approx(metrics["odometry"]["ate_mean"], abs=1e-6)
    assert FrameView(s, 10).poses["odometry"] is not None
    assert "odometry (visual" in panels.ate_summary(s)
    data = panels.plot_data(s)
    assert np.isfinite(data[-2]).any() and len(data) == len(panels.plot_series())  # its curve, B's the last


def test_every_detection_without_an_observation_says_why(state: AppState) -> None:
    unobserved = 0
    for r in state.solution.records:
        observed = {o.detection for o in r.observations}
        for k in range(len(r.detections)):
            if k not in observed:
                unobserved += 1
                assert r.misses.get(k), (r.index, k)
    assert unobserved > 0
    r = next(r for r in state.solution.records if any(c is None for c in r.clusters))
    k = next(k for k, c in enumerate(r.clusters) if c is None)
    assert f"none: {r.misses[k]}" in drawing.frame_table(r)


def test_the_frame_table_shows_true_objects_and_marks_the_wrong_decisions(state: AppState) -> None:
    state.retune(replace(state.tuning, threshold=0.05))  # too tight: objects seen again get new landmarks
    found = state.findings()
    assert found.score is not None and found.score.splits > 0
    frame = next_frame("wrong-association", state.solution.records, -1, wrong=found.wrong_frames)
    assert frame == found.wrong_frames[0]
    view = FrameView(state, frame)
    assert view.wrong and all(view.decided[k].wrong for k in view.wrong)
    before, changed = view.before
    table = drawing.frame_table(view.record, None, set(), before, changed, view.decided)
    assert "| true object |" in table.splitlines()[0] and "| truth |" in table.splitlines()[0]
    assert f"{drawing.WRONG_MARK} split" in table and "object " in table
    assert "before the change" in table.splitlines()[0]
    # The before/after totals of the change.
    assert "before the change:" in panels.association_line(state)


def test_a_changed_association_shows_what_it_was(state: AppState) -> None:
    state.retune(replace(state.tuning, threshold=1.0))
    state.retune(replace(state.tuning, threshold=3.0))
    changes = state.changed_associations()
    assert changes
    frame, detections = next(iter(sorted(changes.items())))
    view = FrameView(state, frame)
    before, changed = view.before
    assert changed == detections
    table = drawing.frame_table(view.record, None, set(), before, changed, view.decided)
    assert table.count("**changed** from") == len(detections)


def test_a_bookmark_highlights_the_detection_its_note_names(state: AppState) -> None:
    from app.state import Bookmark

    r = next(r for r in state.solution.records if any(c is not None and c.instance > 0 for c in r.clusters))
    k, cluster = next((k, c) for k, c in enumerate(r.clusters) if c is not None and c.instance > 0)
    state.bookmarks = [Bookmark(r.index, f"{r.detections[k].label} (object {cluster.instance}): its cluster")]
    try:
        view = FrameView(state, r.index)
        assert k in view.highlight
        row = drawing.frame_table(view.record, highlight=view.highlight).splitlines()[2 + k]
        assert row.startswith(f"| **{k}** |")
    finally:
        state.bookmarks = []


def test_the_largest_error_is_where_the_error_grows(state: AppState) -> None:
    steps = state.findings().step_errors
    assert np.isnan(steps[0]) and np.isfinite(steps[1:]).all()
    assert next_frame("largest-error", state.solution.records, 0, errors=steps) == int(np.nanargmax(steps))


def test_sweep_on_the_command_line(office: Path, tmp_path: Path) -> None:
    r = slamscope("sweep", str(office), "--assoc-threshold", "0.05,1.0,4.0", "--out", str(tmp_path / "sw"), "--quiet",
                  "--cache-dir", str(tmp_path / "cache"))
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader((tmp_path / "sw" / "sweep.csv").open()))
    assert [float(row["value"]) for row in rows] == [0.05, 1.0, 4.0]
    assert int(rows[0]["splits"]) > int(rows[1]["splits"]) and int(rows[2]["merges"]) > int(rows[1]["merges"])
    summary = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert summary["setting"] == "association.threshold" and summary["missing"] is None
    assert (tmp_path / "sw" / "sweep.png").stat().st_size > 10_000
    # The row at 1 m is what `slamscope run` writes at 1 m.
    metrics, _ = run(office, tmp_path / "run", RunSettings(), cache_dir=tmp_path / "cache", progress=SILENT)
    assert float(rows[1]["slam_ate_mean"]) == pytest.approx(metrics["slam"]["ate_mean"], abs=1e-9)
    assert float(rows[1]["association_precision"]) == pytest.approx(metrics["association"]["precision"], abs=1e-9)


@pytest.mark.parametrize("workers", [1, 2])
def test_a_threshold_sweep_resumed_gives_each_values_own_solve(office: Path, tmp_path: Path, workers: int) -> None:
    """A threshold sweep resumes each value from the one its worker solved before (slam.backend.solver);
    every row is still that value's own solve from frame 0, whatever order the values come in."""
    from slam.eval.report import alignment_for
    from slam.io.sources import open_sequence
    from slam.pipeline import frontend_for
    from slam.sweep import lean, settings_at, solved_row, sweep_over

    sequence, base = open_sequence(office), RunSettings()
    frontend = frontend_for(sequence, base, tmp_path / "cache")
    values = [0.3, 0.05, 1.0, 1.5, 1.52, 2.0, 3.0, 4.0, 0.5]
    swept = sweep_over(frontend, sequence, base, "assoc-threshold", values, workers=workers)
    align = alignment_for(sequence, base.align, frontend.odometry_source)
    own = [replace(solved_row(settings_at(base, "assoc-threshold", v), lean(frontend), align, sequence.world), value=v)
           for v in values]
    assert [r.as_dict() for r in swept.rows] == [r.as_dict() for r in own]
    assert len({r.landmarks for r in own}) >= 3  # the values decide differently: the resumes are tested


@pytest.mark.parametrize("workers", [1, 2])
def test_a_cancelled_threshold_sweep_keeps_the_rows_it_solved(office: Path, tmp_path: Path, workers: int) -> None:
    """The page's "Cancel": set after the first value is solved, the sweep stops with fewer rows than
    values, each the row of its own value."""
    import threading

    from slam.core.progress import Progress
    from slam.io.sources import open_sequence
    from slam.pipeline import frontend_for
    from slam.sweep import sweep_over

    sequence, base = open_sequence(office), RunSettings()
    frontend = frontend_for(sequence, base, tmp_path / "cache")
    values = [0.05, 0.3, 1.0, 1.5, 2.0, 3.0, 4.0]
    full = {r.value: r.as_dict() for r in sweep_over(frontend, sequence, base, "assoc-threshold", values, workers=1).rows}
    cancel = threading.Event()

    def heard(step: str, share: float) -> None:
        if step == "sweep" and share > 0:
            cancel.set()

    rows = sweep_over(frontend, sequence, base, "assoc-threshold", values, workers=workers, progress=Progress(heard),
                      cancel=cancel).rows
    assert 1 <= len(rows) < len(values)
    assert all(r.as_dict() == full[r.value] for r in rows)


@pytest.mark.parametrize(("args", "needle"), [
    (["--assoc-threshold", "3:1:0.1"], "STOP >= START"),
    (["--assoc-threshold", "0.1:3:0"], "STEP > 0"),
    (["--assoc-threshold=-1,2"], "within"),
    (["--assoc-threshold", "0.5", "--odometry-scale", "2"], "exactly one"),
    ([], "exactly one"),
    (["--miss-rate", "0:5:1"], "within 0-1"),
])
def test_sweep_refuses_a_bad_range_in_one_line(office: Path, tmp_path: Path, args: list[str], needle: str) -> None:
    r = slamscope("sweep", str(office), *args, "--out", str(tmp_path / "sw"))
    assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and not (tmp_path / "sw").exists()


def test_sweep_without_truth_says_why_the_truths_curves_are_missing(office: Path, tmp_path: Path) -> None:
    """A real recording (here: no world, no instance images, so YOLO and no true objects)."""
    seq = tmp_path / "real"
    shutil.copytree(office, seq)
    for name in ("slamscope-output.json", "world.json", "simulation.json"):
        (seq / name).unlink()
    shutil.rmtree(seq / "instances")
    r = slamscope("sweep", str(seq), "--odometry-scale", "0.5,2", "--out", str(tmp_path / "sw"), "--quiet")
    if r.returncode != 0 and "weights" in r.stderr:
        pytest.skip("YOLO weights not fetched")
    assert r.returncode == 0, r.stderr
    summary = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    assert "real recording" in summary["missing"]
    assert all(row["association_precision"] is None and row["slam_ate_mean"] is not None for row in summary["rows"])


def test_the_pages_sweep_gives_the_commands_rows_and_applies_a_value(office: Path, tmp_path: Path) -> None:
    from app.viewer import Viewer

    s = AppState.open(office, cache_dir=tmp_path / "cache")
    viewer = Viewer(s, str(office), "127.0.0.1", free_port())
    try:
        panel = viewer.sweep
        panel.range.value = "0.05,1.0,4.0"
        panel.start()
        panel.thread.join(timeout=600)
        assert panel.result is not None and [r.value for r in panel.result.rows] == [0.05, 1.0, 4.0]
        r = slamscope("sweep", str(office), "--assoc-threshold", "0.05,1.0,4.0", "--out", str(tmp_path / "sw"), "--quiet",
                      "--cache-dir", str(tmp_path / "cache"))
        assert r.returncode == 0, r.stderr
        rows = json.loads((tmp_path / "sw" / "sweep.json").read_text())["rows"]
        assert [row.as_dict() for row in panel.result.rows] == rows  # the page's sweep is the command's
        panel.pick.value = 2
        panel._use(best=False)
        viewer.tuner.wait_idle(timeout=600)
        assert s.tuning.threshold == 4.0 and viewer.gui.sliders["threshold"].value == 4.0
    finally:
        viewer.close()
