"""One truth: the page's settled solution is what `slamscope run` writes for the same settings, whatever
was tried before; the exact solver that makes it quick (slam.backend.solver) gives `solve`'s answer bit
for bit, resumed or not; a preview shows first only as a labelled preview."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from app.state import AppState
from app.viewer.panels import tuning_table
from slam.backend.associate import AssociationSettings
from slam.backend.factors import BackendSettings
from slam.backend.solve import solve
from slam.backend.solver import Solver
from slam.core.geometry import compose, compose_one
from slam.core.progress import SILENT
from slam.core.types import Solution
from slam.io.runfolder import open_run
from slam.pipeline import run, write_run
from slam.sim.simulate import simulated_wheels_calibration

THRESHOLDS = (1.0, 1.01, 0.05, 0.3, 2.0, 4.0, 3.0, 1.5)  # in this order: none solved again, resumes up and down


def same(a: Solution, b: Solution) -> None:
    """Bit for bit: trajectories, per-frame estimates and associations, landmarks, pose marginals, repairs."""
    assert np.array_equal(a.trajectory, b.trajectory)
    for ra, rb in zip(a.records, b.records, strict=True):
        assert [(x.observation, x.landmark, x.new) for x in ra.associations] == \
            [(x.observation, x.landmark, x.new) for x in rb.associations]
        assert np.array_equal([x.distance for x in ra.associations], [x.distance for x in rb.associations], equal_nan=True)
        assert np.array_equal(ra.estimate, rb.estimate)
        assert ra.landmarks.keys() == rb.landmarks.keys()
        assert all(np.array_equal(ra.landmarks[k], rb.landmarks[k]) for k in ra.landmarks)
    assert [(lm.id, lm.label, lm.observations, lm.first_frame) for lm in a.landmarks] == \
        [(lm.id, lm.label, lm.observations, lm.first_frame) for lm in b.landmarks]
    assert all(np.array_equal(x.position, y.position) and np.array_equal(x.covariance, y.covariance)
               for x, y in zip(a.landmarks, b.landmarks, strict=True))
    assert (a.pose_covariances is None) == (b.pose_covariances is None)
    assert a.pose_covariances is None or np.array_equal(a.pose_covariances, b.pose_covariances)
    assert [r.message for r in a.repairs] == [r.message for r in b.repairs]
    assert a.settings == b.settings


@pytest.fixture(scope="module")
def drift_state(drift_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> AppState:
    return AppState.open(drift_sequence, cache_dir=tmp_path_factory.mktemp("exact-cache"))


def test_compose_one_is_compose_bit_for_bit() -> None:
    rng = np.random.default_rng(5)
    a = rng.uniform(-20, 20, (2000, 3)) * [1, 1, 0.3]
    b = rng.uniform(-1, 1, (2000, 3)) * [1, 1, 4]
    b[:40, 2] = np.pi - a[:40, 2]  # right at the wrap
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(np.array(compose_one(x, tuple(y))), compose(x, y)[0])


def test_the_solver_gives_solve_bit_for_bit_resumed_or_not(drift_state: AppState) -> None:
    frontend = drift_state.frontend
    solver = Solver(frontend)
    starts = []
    for t in THRESHOLDS:
        got = solver.solve(t)
        starts.append(solver.last.resumed_from)
        same(got, solve(frontend, AssociationSettings(threshold=t)))
        lo, hi = solver.same_range()
        assert lo <= t < hi
    assert 0 < max(s for s in starts if s < solver.frames)  # some solves resumed part-way
    assert starts[1] == solver.frames  # 1.01 decides every frame as 1.0 did: nothing solved again
    # Other back-end values and a confidence filter: a solver of their own, the same rule.
    settings = BackendSettings(odometry_scale=2.0, measurement_scale=0.5)
    association = AssociationSettings(threshold=1.5, min_confidence=0.6)
    other = Solver(frontend, association, settings)
    for t in (1.5, 0.4):
        same(other.solve(t), solve(frontend, replace(association, threshold=t), settings))


def _equals_run(state: AppState, rundir: Path, mine: Path) -> None:
    """The page's state against a run folder made with the same settings: the page's solution written
    by the same writer (`mine`) holds the same associations and the same trajectory, byte for byte
    (estimate.txt's 6 decimals: within 1e-6 m), and the same landmarks and settings."""
    write_run(state.solution, state.sequence, state.settings, mine, {})
    for name in ("estimate.txt", "landmarks.json", "records/frames.jsonl", "settings.json"):
        assert (mine / name).read_bytes() == (rundir / name).read_bytes(), name
    assert np.array_equal(np.load(mine / "pose_covariances.npy"), np.load(rundir / "pose_covariances.npy"))
    written = open_run(rundir)
    assert np.abs(written.poses("estimate")[:, :2] - state.solution.trajectory[:, :2]).max() < 2e-6


@pytest.mark.parametrize("sequence_fixture", ["drift_sequence", "short_sequence"])
def test_the_pages_settled_solution_is_the_runs(sequence_fixture: str, request: pytest.FixtureRequest,
                                                tmp_path: Path) -> None:
    """At thresholds from 0.05 to 4 m and several noise scales, each reached from the one before (as a
    user moves the sliders), the page settles on the run folder's solution at the same settings."""
    sequence = request.getfixturevalue(sequence_fixture)
    cache = tmp_path / "cache"
    state = AppState.open(sequence, cache_dir=cache)
    values = [(t, 1.0, 1.0) for t in (0.05, 0.5, 1.0, 2.0, 3.0, 4.0)] + [(1.0, 2.0, 1.0), (2.5, 0.5, 2.0), (0.3, 1.0, 0.5)]
    for k, (threshold, odometry, measurement) in enumerate(values):
        change = state.retune(replace(state.tuning, threshold=threshold, odometry_noise=odometry,
                                      measurement_noise=measurement))
        assert change.exact and state.exact
        settings = state.settings
        assert (settings.association.threshold, settings.backend.odometry_scale,
                settings.backend.measurement_scale) == (threshold, odometry, measurement)
        run(sequence, tmp_path / f"run-{k}", settings, cache_dir=cache, progress=SILENT)
        _equals_run(state, tmp_path / f"run-{k}", tmp_path / f"page-{k}")


def test_a_preview_shows_first_labelled_then_the_exact_solution(drift_state: AppState,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    from app.viewer.panels import ate_summary, tuning_table

    monkeypatch.setattr("app.state.PREVIEW_AFTER_S", 0.0)  # whatever this machine's speed: a preview first
    state, heard = drift_state, []
    base = state.tuning

    def shown(change) -> None:
        heard.append((change, state.exact, ate_summary(state), tuning_table(change)))

    try:
        final = state.retune(replace(base, odometry_noise=3.0), shown=shown)
        (preview, was_exact, summary, table), (exact, now_exact, summary2, table2) = heard
        assert not preview.exact and not was_exact and "preview" in summary and "preview" in table
        assert exact is final and exact.exact and now_exact and "preview" not in summary2 + table2
        assert "re-solved in" in table2
        assert state.previous is not None and preview.ate_before == exact.ate_before
        same(state.solution, solve(state.frontend, state.settings.association, state.settings.backend))
        # A value solved before is at hand: no preview, the same exact solution.
        state.retune(base, shown=shown)
        first = state.solution
        heard.clear()
        state.retune(replace(base, odometry_noise=3.0), shown=shown)
        state.retune(base, shown=shown)
        assert state.solution is first and len(heard) == 2 and all(change.exact for change, *_ in heard)
    finally:
        state.retune(base)


def test_a_change_given_up_for_a_newer_one_leaves_a_labelled_preview(drift_state: AppState,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The viewer's worker gives a long exact solve up when a newer value waits (Superseded from its
    progress): the page then shows the preview, still called one, until the newer value settles."""
    from slam.core.progress import Progress

    class Given(Exception):
        pass

    monkeypatch.setattr("app.state.PREVIEW_AFTER_S", 0.0)
    state, base = drift_state, drift_state.tuning
    exact_before = state.solution

    def newer(what: str, share: float) -> None:
        if what == "back-end" and share > 0.5:
            raise Given

    try:
        with pytest.raises(Given):
            state.retune(replace(base, measurement_noise=4.0), Progress(newer), shown=lambda change: None)
        assert not state.exact and state.previous is exact_before
        change = state.retune(replace(base, measurement_noise=4.0))
        assert change.exact and state.exact and change.ate_before == pytest.approx(state._mean_ate_of(exact_before))
        same(state.solution, solve(state.frontend, state.settings.association, state.settings.backend))
    finally:
        state.retune(base)


def test_the_pages_self_calibration_is_the_runs(drift_sequence: Path, tmp_path: Path) -> None:
    """The page's "self-calibrate wheels" toggle settles on what `slamscope run --self-calibrate` writes
    (the wheels' calibration solved with the graph: slam.backend.calibration), on and off again."""
    cache = tmp_path / "cache"
    state = AppState.open(drift_sequence, cache_dir=cache)
    for k, (on, threshold) in enumerate([(True, 1.0), (True, 2.0), (False, 2.0)]):
        change = state.retune(replace(state.tuning, self_calibrate=on, threshold=threshold))
        assert change.exact and state.exact and state.settings.backend.self_calibrate is on
        run(drift_sequence, tmp_path / f"run-{k}", state.settings, cache_dir=cache, progress=SILENT)
        _equals_run(state, tmp_path / f"run-{k}", tmp_path / f"page-{k}")
        assert ("calibration_estimate" in state.solution.settings["backend"]) is on
        # Beside the estimate, the simulator's true scales of its wheels (8 % wheelbase, 3 % radius): in the
        # run's metrics.json and on the page alike, and neither without self-calibration.
        truth = json.loads((tmp_path / f"run-{k}" / "metrics.json").read_text()).get("calibration_truth")
        if on:
            assert truth == simulated_wheels_calibration(state.sequence)  # what the page's tuning table is given
            assert truth == pytest.approx({"distance_scale": 1 / 1.03, "turn_scale": 1.08 / 1.03})
            assert "(the simulator's: x 0.9709, x 1.0485)" in tuning_table(change, truth)
        else:
            assert truth is None and change.calibration is None
