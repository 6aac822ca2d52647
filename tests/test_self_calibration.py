"""Self-calibration of the wheels from the landmarks (slam.backend.calibration, issue 19): the
calibrated odometry factor's derivatives, the scales it recovers with iSAM2 and the batch, and
nothing changed where it is off."""

from __future__ import annotations

from dataclasses import asdict, replace
from pathlib import Path

import gtsam
import numpy as np
import pytest
from conftest import numerical_jacobian
from gtsam.symbol_shorthand import X

from slam.backend.calibration import CALIBRATION, calibrated_odometry_factor, calibration_estimate, chi_square_threshold
from slam.backend.factors import SELF_CALIBRATION, BackendSettings, measurement_noise, settings_record
from slam.backend.solve import resolve, solve
from slam.backend.solver import Solver
from slam.core.geometry import between as between_poses
from slam.core.progress import SILENT
from slam.core.types import Observation
from slam.eval.metrics import position_errors
from slam.io.sources import open_sequence
from slam.pipeline import RunSettings, apply_run_preset, frontend_for
from slam.presets import PAPER_BACKEND
from slam.sim.simulate import SimulationSettings, apply_simulation_preset, simulate


def test_the_calibrated_factor_has_the_derivatives_of_its_error() -> None:
    rng = np.random.default_rng(0)
    keys = ((X(0), 3), (X(1), 3), (CALIBRATION, 2))
    for _ in range(5):
        factor = calibrated_odometry_factor(1, np.array([0.03, 0.004, 0.05]) * rng.uniform(-2, 2, 3),
                                            gtsam.noiseModel.Unit.Create(3))
        values = gtsam.Values()
        a = rng.normal(size=3)
        values.insert(X(0), gtsam.Pose2(*a))
        values.insert(X(1), gtsam.Pose2(*(a + rng.normal(0, 0.1, 3))))
        values.insert(CALIBRATION, gtsam.Point2(*rng.uniform(0.9, 1.1, 2)))
        analytic, _ = factor.linearize(values).jacobian()
        assert np.abs(analytic - numerical_jacobian(factor, values, keys)).max() < 1e-6


def test_with_no_correction_it_is_the_between_factor_to_first_order() -> None:
    factor = calibrated_odometry_factor(1, np.array([0.03, 0.004, 0.05]), gtsam.noiseModel.Unit.Create(3))
    between = gtsam.BetweenFactorPose2(X(0), X(1), gtsam.Pose2(0.03, 0.004, 0.05), gtsam.noiseModel.Unit.Create(3))
    values = gtsam.Values()
    values.insert(X(0), gtsam.Pose2(1.0, 2.0, 0.3))
    values.insert(X(1), gtsam.Pose2(1.0, 2.0, 0.3).compose(gtsam.Pose2(0.031, 0.0035, 0.051)))
    values.insert(CALIBRATION, gtsam.Point2(1.0, 1.0))
    assert np.allclose(factor.unwhitenedError(values), between.unwhitenedError(values), atol=1e-6)


@pytest.fixture(scope="module")
def drift_frontend(drift_sequence: Path, tmp_path_factory: pytest.TempPathFactory):
    """The drift sequence's front-end (8 % wheelbase, 3 % radius errors) with the paper preset's
    back-end, which believes its wheels: the regime where the drift stays in SLAM's estimate."""
    settings = apply_run_preset(RunSettings(), "paper")
    sequence = open_sequence(drift_sequence)
    return sequence, frontend_for(sequence, settings, tmp_path_factory.mktemp("cache")), settings


def test_self_calibration_takes_the_wheels_drift_out_of_slam(drift_frontend) -> None:
    sequence, frontend, settings = drift_frontend
    truth = sequence.ground_truth

    def ate(solution) -> float:
        return float(position_errors(solution.trajectory[:, :2], truth[:, :2]).mean())

    plain = solve(frontend, settings.association, settings.backend)
    calibrated = solve(frontend, settings.association, replace(settings.backend, self_calibrate=True))
    assert ate(calibrated) < 0.5 * ate(plain), (ate(plain), ate(calibrated))
    # The scales it solved for undo the simulated wheels: distances / 1.03, turns x 1.08 / 1.03.
    k = calibrated.settings["backend"]["calibration_estimate"]
    assert k["distance_scale"] == pytest.approx(1 / 1.03, abs=0.02) and k["turn_scale"] == pytest.approx(1.08 / 1.03, abs=0.02)
    # The batch back-end solves the same graph: from the plain iSAM2 trajectory it lands there too.
    batch = resolve(frontend, plain.trajectory, settings.association, replace(settings.backend, self_calibrate=True))
    assert ate(batch) < 0.5 * ate(plain) and batch.settings["backend"]["calibration_estimate"]["turn_scale"] > 1.02
    # Both back-ends hold it to the test with the tolerance: one as large as the wheels' error (8 %) keeps plain SLAM's.
    tolerant = replace(settings.backend, self_calibrate=True, calibration_tolerance=0.08)
    incremental = solve(frontend, settings.association, tolerant)
    for kept in (incremental, resolve(frontend, plain.trajectory, settings.association, tolerant)):
        found = kept.settings["backend"]["calibration_estimate"]
        assert not found["applied"] and found["tolerance"] == 0.08
        assert found["distance_scale"] == pytest.approx(1 / 1.03, abs=0.02)  # found as before, not applied
    assert np.array_equal(incremental.trajectory, plain.trajectory)


def test_off_it_changes_nothing(short_sequence: Path, tmp_path: Path) -> None:
    settings = RunSettings()
    frontend = frontend_for(open_sequence(short_sequence), settings, tmp_path)
    default = solve(frontend, settings.association, BackendSettings())
    off = solve(frontend, settings.association, BackendSettings(self_calibrate=False))
    assert np.array_equal(default.trajectory, off.trajectory)
    # A run without it records the back-end as it always has: no self-calibration keys.
    assert "self_calibrate" not in default.settings["backend"] and "calibration_estimate" not in default.settings["backend"]
    assert settings_record(BackendSettings()) == {k: v for k, v in asdict(BackendSettings()).items()
                                                  if k not in SELF_CALIBRATION}
    on = BackendSettings(self_calibrate=True, **PAPER_BACKEND)
    assert settings_record(on)["self_calibrate"] is True



def test_the_self_calibration_table_states_its_goals_as_they_come_out() -> None:
    import importlib.util

    path = Path(__file__).resolve().parent.parent / "scripts" / "self_calibration_table.py"
    spec = importlib.util.spec_from_file_location("self_calibration_table", path)
    table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(table)
    made = lambda robot, slam, selfcal: {"robot": robot, "trajectory": f"t{slam}", **dict.fromkeys(table.METHODS, 0.2),  # noqa: E731
                                         table.SLAM: slam, table.SELF: selfcal}
    rows = [made("bad wheels", 0.4, 0.1), made("bad wheels", 0.2, 0.15), made("good wheels", 0.1, 0.12)]
    summary = table.summarise(rows)
    assert [s["robot"] for s in summary] == ["bad wheels", "good wheels"]
    assert summary[0]["self-calibrated SLAM (m)"] == pytest.approx(0.125)
    assert summary[0]["self-calibrated SLAM / SLAM"] == pytest.approx(0.125 / 0.3)
    assert summary[1]["self-calibrated SLAM: worse than SLAM"] == "1 of 1"
    lines = table.goals(rows, {"bad wheels"})
    assert lines[0].startswith("- Never worse than SLAM: NOT met: worse on 1 of 3") and "good wheels" in lines[0]
    assert "met on the mean, not on every trajectory" in lines[1] and "above 0.5 x on 1 of 2" in lines[1]


def test_the_calibration_is_held_to_a_chi_square_test_with_two_degrees_of_freedom() -> None:
    assert chi_square_threshold(0.99) == pytest.approx(9.2103, abs=1e-4)  # the 99 % quantile of chi-square(2)
    assert chi_square_threshold(0.95) == pytest.approx(5.9915, abs=1e-4)
    # Three sigmas off on the distance scale alone: 9 is below the 99 % threshold and above the 95 % one.
    cov = np.diag([0.01**2, 0.004**2])
    at_99, at_95 = (calibration_estimate(np.array([1.03, 1.0]), cov, p, 0.0) for p in (0.99, 0.95))
    assert at_99["statistic"] == pytest.approx(9.0) and not at_99["applied"] and at_95["applied"]
    assert at_99["distance_scale_sigma"] == pytest.approx(0.01) and at_99["turn_scale_sigma"] == pytest.approx(0.004)
    # The covariance counts: the same offset on the better-known turn scale is far beyond chance.
    assert calibration_estimate(np.array([1.0, 1.03]), cov, 0.99, 0.0)["applied"]
    assert calibration_estimate(np.array([1.0, 1.0]), cov, 0.0, 0.0)["statistic"] == 0.0
    # The tolerance widens the covariance by its square on each scale: 0.03^2 / (0.01^2 + 0.0025^2) = 8.47, and a
    # tolerance as large as the offset takes a far-beyond-chance turn scale under the threshold.
    assert calibration_estimate(np.array([1.03, 1.0]), cov, 0.95, 0.0025)["statistic"] == pytest.approx(8.471, abs=1e-3)
    assert not calibration_estimate(np.array([1.0, 1.03]), cov, 0.99, 0.03)["applied"]
    assert BackendSettings().calibration_tolerance == 0.0025  # run's default, as chosen on the dev seeds


def test_with_self_calibration_the_landmark_factors_take_cauchys_kernel() -> None:
    observation = Observation(0, "bottle", 2.0, 0.1, 0.1, 0.01)
    plain, calibrated = (measurement_noise(s, observation) for s in (BackendSettings(), BackendSettings(self_calibrate=True)))
    assert isinstance(plain.robust(), gtsam.noiseModel.mEstimator.Huber)
    assert isinstance(calibrated.robust(), gtsam.noiseModel.mEstimator.Cauchy)
    huber = measurement_noise(BackendSettings(self_calibrate=True, calibration_kernel="huber"), observation)
    assert isinstance(huber.robust(), gtsam.noiseModel.mEstimator.Huber)


@pytest.fixture(scope="module")
def true_wheels_frontend(tmp_path_factory: pytest.TempPathFactory):
    """A paper-preset drive whose wheels have no systematic error: nothing for self-calibration to find."""
    settings = SimulationSettings(world="paper-room", trajectory="loop", frames=300, seed=10300)
    apply_simulation_preset(settings, "paper")
    settings.odometry_noise.wheelbase_error = settings.odometry_noise.wheel_radius_error = 0.0
    sequence = simulate(settings, tmp_path_factory.mktemp("seq") / "true-wheels", progress=SILENT)
    run_settings = apply_run_preset(RunSettings(), "paper")
    return frontend_for(open_sequence(sequence), run_settings, tmp_path_factory.mktemp("cache")), run_settings, sequence


def test_with_correct_wheels_the_answer_is_plain_slams_and_the_page_gives_it_too(true_wheels_frontend) -> None:
    frontend, settings, _ = true_wheels_frontend
    on = replace(settings.backend, self_calibrate=True)
    plain, calibrated = solve(frontend, settings.association, settings.backend), solve(frontend, settings.association, on)
    k = calibrated.settings["backend"]["calibration_estimate"]
    assert not k["applied"] and k["statistic"] <= k["threshold"] == pytest.approx(9.21, abs=0.01)
    assert np.array_equal(calibrated.trajectory, plain.trajectory)  # plain SLAM's answer, bit for bit
    assert calibrated.settings["backend"]["self_calibrate"] is True  # and the record says what was asked and found
    # Applied always (significance 0), the landmarks' noise moves the trajectory: the guard is what keeps it.
    always = solve(frontend, settings.association, replace(on, calibration_significance=0.0))
    assert always.settings["backend"]["calibration_estimate"]["applied"]
    assert not np.array_equal(always.trajectory, plain.trajectory)
    # The page's Solver gives solve's answer at each threshold, its poses' marginals plain SLAM's.
    solver = Solver(frontend, settings.association, on)
    for threshold in (settings.association.threshold, 2.0, settings.association.threshold):
        page = solver.solve(threshold)
        run = solve(frontend, replace(settings.association, threshold=threshold), on)
        assert np.array_equal(page.trajectory, run.trajectory) and page.settings == run.settings
        assert page.pose_covariances is not None and np.allclose(page.pose_covariances, run.pose_covariances)


def test_the_apps_start_guards_the_calibration_as_the_run_does(true_wheels_frontend, tmp_path: Path) -> None:
    """The page opened on a self-calibrated run's settings (its start: the one loop, frame by frame) ends
    on `solve`'s answer, here plain SLAM's with the calibration's record."""
    from test_exact import same

    from app.starting import Start

    frontend, settings, sequence = true_wheels_frontend
    on = replace(settings, backend=replace(settings.backend, self_calibrate=True))
    start = Start(open_sequence(sequence), on, tmp_path / "cache").start()
    start.done.wait(600)
    state = start.first_state()
    assert start.error is None and state.complete and state.exact
    same(state.solution, solve(frontend, on.association, on.backend))
    assert not state.solution.settings["backend"]["calibration_estimate"]["applied"]


def test_nothing_to_solve_from_is_no_calibration_to_guard_and_the_page_says_what_run_says() -> None:
    from app.tuning import Change
    from app.viewer.panels import tuning_table
    from slam.backend.calibration import calibration_summary
    from slam.core.types import FrontEnd

    empty = solve(FrontEnd([], {}, ""), None, BackendSettings(self_calibrate=True))  # was a KeyError
    assert len(empty.trajectory) == 0 and "calibration_estimate" not in empty.settings["backend"]
    k = calibration_estimate(np.array([1.03, 1.0]), np.diag([0.01**2, 0.004**2]), 0.99, 0.0)
    line = calibration_summary(k)
    assert line.endswith("not applied, the answer is plain SLAM's") and "test 9.0 <= 9.21" in line
    assert line in tuning_table(Change(0.1, 0.1, 1.0, False, 3, 3, True, k))


def test_a_run_self_calibrated_before_the_tolerance_reopens_with_the_test_it_was_made_with() -> None:
    from slam.pipeline import run_settings_from_dict

    made = asdict(RunSettings(backend=BackendSettings(self_calibrate=True)))
    assert run_settings_from_dict(made).backend.calibration_tolerance == 0.0025  # today's record: kept as written
    del made["backend"]["calibration_tolerance"]  # a settings.json or session written before the tolerance existed
    assert run_settings_from_dict(made).backend.calibration_tolerance == 0.0
    plain = asdict(RunSettings())
    del plain["backend"]["calibration_tolerance"]
    assert run_settings_from_dict(plain).backend.calibration_tolerance == 0.0025  # off, nothing to keep as it was


def test_the_true_calibration_undoes_the_wheels_as_the_graphs_calibration_does(drift_frontend) -> None:
    """The reference of the self-calibration table: the odometry with every motion corrected by the wheels'
    true scales (the inverse of the simulator's), corrected exactly as the graph's calibrated factor
    corrects it (its error is nil there), and much nearer the truth than the raw wheels."""
    from slam.backend.calibration import calibrated_odometry
    from slam.sim.odometry import OdometryNoise, wheel_scales

    sequence, frontend, _ = drift_frontend
    s_trans, s_rot = wheel_scales(OdometryNoise(wheelbase_error=0.08, wheel_radius_error=0.03))
    assert (s_trans, s_rot) == pytest.approx((1.03, 1.03 / 1.08))
    raw = np.array([r.odometry for r in frontend.records])
    true = calibrated_odometry(raw, (1 / s_trans, 1 / s_rot))
    truth = np.asarray(sequence.ground_truth)
    drift = lambda odometry: float(position_errors(odometry[:, :2], truth[:, :2]).mean())  # noqa: E731
    assert drift(true) < 0.25 * drift(raw), (drift(raw), drift(true))
    values = gtsam.Values()
    values.insert(CALIBRATION, gtsam.Point2(1 / s_trans, 1 / s_rot))
    for i in (1, 200, 449):
        factor = calibrated_odometry_factor(i, between_poses(raw[i - 1], raw[i])[0], gtsam.noiseModel.Unit.Create(3))
        values.insert_or_assign(X(i - 1), gtsam.Pose2(*true[i - 1]))
        values.insert_or_assign(X(i), gtsam.Pose2(*true[i]))
        assert np.abs(factor.unwhitenedError(values)).max() < 1e-12
    assert np.array_equal(calibrated_odometry(raw, (1.0, 1.0)), raw)


def test_a_datasets_true_calibration_is_the_plain_slam_of_the_corrected_wheels() -> None:
    from model.dataset import build_dataset, simulate_pairs
    from slam.backend.calibration import calibrated_odometry

    job = {"name": "t", "world": "paper-room", "trajectory": "loop", "frames": 120, "seed": 3, "wheelbase_error": 0.08,
           "wheel_radius_error": 0.03, "preset": "paper", "render_step": 3}
    (plain,), (true,) = simulate_pairs(job), simulate_pairs({**job, "true_calibration": True})
    assert true.params["true_calibration"] == pytest.approx({"distance_scale": 1 / 1.03, "turn_scale": 1.08 / 1.03})
    assert "true_calibration" not in plain.params
    assert np.array_equal(true.context["odometry"], calibrated_odometry(plain.context["odometry"], (1 / 1.03, 1.08 / 1.03)))
    assert not np.array_equal(true.slam, plain.slam)
    with pytest.raises(ValueError, match="true_calibration"):
        build_dataset(Path("unused"), "paper-room", 1, 10, 0, self_calibrate=True, true_calibration=True)
    with pytest.raises(ValueError, match="not one constant scale"):  # turns that skid: no constant scale undoes them
        simulate_pairs({**job, "frames": 40, "true_calibration": True, "error_sources": {"turn_skid": 0.5}})


def test_the_simulators_true_scales_are_read_only_where_the_record_says_them(tmp_path: Path) -> None:
    """slam.sim.odometry.true_calibration, shown beside self-calibration's estimate: from a simulation's
    record of its wheels, and nothing (never an error) where it does not say them or they are not one
    constant scale."""
    from slam.sim.odometry import true_calibration
    from slam.sim.simulate import simulated_wheels_calibration

    assert true_calibration({}) == pytest.approx({"distance_scale": 1 / 1.01, "turn_scale": 1.03 / 1.01})  # defaults
    assert true_calibration({"wheelbase_error": 0.1, "wheel_radius_error": 0.05}) == pytest.approx(
        {"distance_scale": 1 / 1.05, "turn_scale": 1.1 / 1.05})
    for record in (None, [], {"wheelbase_error": "0.1"}, {"wheel_radius_error": True}, {"wheelbase_error": -1.0},
                   {"wheel_radius_error": -1.5}, {"wheelbase_error": float("nan")}, {"radius_drift": 0.02},
                   {"slip_patches": 8}, {"turn_skid": 0.5}):
        assert true_calibration(record) is None, record
    folder = tmp_path / "seq"
    folder.mkdir()
    sequence = type("Recorded", (), {"path": folder})()
    assert simulated_wheels_calibration(sequence) is None  # a recording: no simulation.json
    for text in ("{not json", "[1, 2]", '{"odometry_noise": 3}'):
        (folder / "simulation.json").write_text(text)
        assert simulated_wheels_calibration(sequence) is None, text
    (folder / "simulation.json").write_text('{"odometry_noise": {"wheelbase_error": 0.05, "wheel_radius_error": 0.02}}')
    assert simulated_wheels_calibration(sequence) == pytest.approx({"distance_scale": 1 / 1.02, "turn_scale": 1.05 / 1.02})


def test_a_self_calibrated_dataset_and_its_plain_twin_are_one_front_end_solved_twice(tmp_path: Path) -> None:
    """`slamscope dataset --self-calibrate --plain-out`: the same drives, self-calibrated and plain; where the
    calibration is not beyond chance (correct wheels, a short drive) the self-calibrated SLAM is the plain
    one bit for bit (plain SLAM is solved once for both), and only its pair records what was found."""
    from model.dataset import build_dataset, load_dataset

    selfcal, plain = tmp_path / "self", tmp_path / "plain"
    build_dataset(selfcal, "paper-room", 2, 150, 16004, trajectory="mixed", workers=1, progress=SILENT,
                  odometry_errors=(0.0, 0.0), preset="paper", self_calibrate=True, plain_out=plain)
    for s, p in zip(load_dataset(selfcal), load_dataset(plain), strict=True):
        found = s.params["backend"]["calibration_estimate"]
        assert s.name == p.name and np.array_equal(s.ground_truth, p.ground_truth) and "backend" not in p.params
        assert not found["applied"] and np.array_equal(s.slam, p.slam), found
