"""The error-reduction networks: sizes, windows, theta's wrap-around, training, checkpoints, correction."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import circle, circle_pairs, miscalibrated_pairs

from model.checkpoint import load_checkpoint, save_checkpoint
from model.correction import correct_poses
from model.networks import build, parameter_count
from model.settings import Trained, TrainSettings
from model.training import train
from model.windows import Normaliser, decode_outputs, encode_inputs, encode_targets, window_indices
from slam.core.errors import InputError
from slam.core.geometry import wrap_angle
from slam.core.progress import SILENT


def test_the_papers_network_has_about_850k_parameters() -> None:
    model = build("stacked", 30)
    # torch keeps two bias vectors per LSTM gate where Keras keeps one: 860,163 here, 858,115 in Keras.
    assert parameter_count(model) == 860_163
    assert model(torch.rand(4, 30, 3)).shape == (4, 3)
    assert float(model(torch.rand(4, 30, 3)).detach().min()) >= 0.0  # sigmoid outputs
    for name in ("vanilla", "bidirectional", "shallow", "deep"):
        assert build(name, 30)(torch.rand(2, 30, 3)).shape == (2, 3)
    assert parameter_count(build("shallow", 30)) == 90 * 512 + 512 + 512 * 3 + 3


def test_windows_keep_theta_continuous_across_pi() -> None:
    gt = circle()
    slam = gt.copy()
    x = encode_inputs(slam, 30, "absolute")
    assert x.shape == (len(gt) - 29, 30, 3)
    assert np.abs(np.diff(x[:, :, 2], axis=1)).max() < 0.2  # no 2 pi jumps inside a window
    assert np.abs(x[:, :, 2]).max() <= 2 * np.pi
    y = encode_targets(slam, gt, 30, "absolute")
    ends = window_indices(len(gt), 30)
    back = decode_outputs(slam, y, 30, "absolute", ends)
    assert np.allclose(wrap_angle(back[:, 2] - gt[ends, 2]), 0, atol=1e-9)
    rel = encode_inputs(slam, 30, "relative")
    assert np.allclose(rel[:, -1], 0, atol=1e-12)  # the last pose is the origin of its own window
    assert np.allclose(decode_outputs(slam, encode_targets(slam, gt, 30, "relative"), 30, "relative", ends)[:, :2],
                       gt[ends, :2], atol=1e-9)


def test_normaliser_maps_to_the_papers_range_and_back() -> None:
    x = np.random.default_rng(0).normal(size=(100, 30, 3))
    n = Normaliser.fit(x, x[:, -1], "absolute")
    z = n.forward(x)
    assert z[..., :2].min() >= 0.05 and z[..., :2].max() <= 0.95
    assert np.allclose(n.inverse(z), x)
    assert np.allclose(Normaliser.from_dict(n.as_dict()).forward(x), z)


def test_training_learns_a_systematic_error_and_checkpoints_round_trip(tmp_path: Path) -> None:
    settings = TrainSettings(architecture="stacked", encoding="residual", window=10, stride=2, epochs=40, batch=50,
                             learning_rate=3e-3, patience=40, seed=1, overrides={"units": 32, "head": (32,)})
    trained = train(circle_pairs(0, 4), circle_pairs(1, 1), settings, progress=SILENT)
    assert trained.history[-1]["train_mae"] < trained.history[0]["train_mae"]
    test = circle_pairs(2, 1)[0]
    fixed = correct_poses(trained, test.slam)
    # The applied share of the correction is fitted on validation: gain 0 scores exactly the SLAM input.
    val = circle_pairs(1, 1)[0]
    assert 0.0 <= trained.settings.gain <= 1.0 and trained.metadata["gain"] == trained.settings.gain
    slam_val = np.linalg.norm(val.slam[9:, :2] - val.ground_truth[9:, :2], axis=1).mean()
    by_gain = trained.metadata["val_mean_ate_by_gain"]
    assert by_gain["0.0"] == pytest.approx(slam_val) and by_gain[str(trained.settings.gain)] == min(by_gain.values())
    before = np.linalg.norm(test.slam[9:, :2] - test.ground_truth[9:, :2], axis=1).mean()
    after = np.linalg.norm(fixed[9:, :2] - test.ground_truth[9:, :2], axis=1).mean()
    assert after < 0.5 * before
    assert np.array_equal(fixed[:9], test.slam[:9])  # too few poses before them: left as they were
    save_checkpoint(trained, tmp_path / "m.pt")
    loaded = load_checkpoint(tmp_path / "m.pt")
    assert loaded.metadata["parameters"] == parameter_count(loaded.model) and loaded.settings.window == 10
    assert np.allclose(correct_poses(loaded, test.slam), fixed)
    with pytest.raises(InputError, match="fewer than the model's window"):
        correct_poses(loaded, test.slam[:5])


def test_a_checkpoint_of_the_wrong_shape_is_refused(tmp_path: Path) -> None:
    settings = TrainSettings(architecture="shallow", window=10, epochs=1, patience=1)
    trained = train(circle_pairs(0, 1), circle_pairs(1, 1), settings, progress=SILENT)
    save_checkpoint(trained, tmp_path / "m.pt")
    meta = (tmp_path / "m.json").read_text().replace('"window": 10', '"window": 20')
    (tmp_path / "m.json").write_text(meta)
    with pytest.raises(InputError, match="does not fit a shallow network of window 20"):
        load_checkpoint(tmp_path / "m.pt")
    (tmp_path / "m.pt").write_bytes(b"junk")
    with pytest.raises(InputError, match="not a readable checkpoint"):
        load_checkpoint(tmp_path / "m.pt")


def test_experiment_writes_the_tables_and_plots(tmp_path: Path) -> None:
    from model.experiment import run_experiment
    from model.splits import split_by_trajectory

    pairs = circle_pairs(3, 7)
    train_p, val_p, test_p = split_by_trajectory(pairs, seed=0)
    assert not {p.name for p in train_p} & {p.name for p in test_p} and len(test_p) == 1 and len(val_p) == 1
    base = TrainSettings(window=10, stride=3, epochs=3, patience=3, seed=0, overrides={"units": 16, "head": (16,)})
    results = run_experiment(pairs, tmp_path, ["stacked", "shallow", "svr"], base, progress=SILENT)
    for name in ("table3.md", "table3.csv", "table4.md", "table4.csv", "results.json", "theta-regression.png",
                 "stacked.pt", "stacked.json"):
        assert (tmp_path / name).exists(), name
    assert {"SLAM input", "Stacked LSTM", "SNN", "SVM"} <= set(results["table3"][0])
    assert [r["set"] for r in results["table4"]][:3] == ["train", "validation", "test"]
    paper = results["table4"][3]  # the paper's own figures beside ours, where it has them
    assert paper["SLAM input"] == "0.17-0.71" and paper["SNN"] == "not carried here"
    assert "linear motion calibration" in results["table3"][0]
    assert results["theta_pearson_r"] > 0.5  # headings along circles: even 3 epochs follow them
    assert "1-NN (memorisation ceiling)" in results["table3"][0]
    # Every network's paired margin over the calibration of its inputs, per test trajectory (model.paired).
    assert set(results["paired"]) == {"Stacked LSTM", "SNN", "SVM"}
    margin = results["paired"]["Stacked LSTM"]
    row = results["table3"][0]
    assert margin["minus"] == "linear motion calibration" and margin["trajectories"] == 1
    assert margin["mean_m"] == pytest.approx(row["Stacked LSTM"] - row["linear motion calibration"])
    assert "Stacked LSTM" in (tmp_path / "paired.md").read_text() and "bootstrap" in (tmp_path / "table4.md").read_text()
    fewer = run_experiment(pairs, tmp_path / "fewer", ["stacked-stream"], base, progress=SILENT, train_count=2, paper=None,
                           minutes={"stacked-stream": 0.05})
    assert len(fewer["train"]) == 2 and fewer["test"] == results["test"] and len(fewer["table4"]) == 3
    assert fewer["plotted"] == "Stacked LSTM (stream)" and (tmp_path / "fewer" / "stacked-stream.pt").exists()
    labelled = run_experiment(pairs, tmp_path / "random", ["shallow"], base, split="random-windows", progress=SILENT)
    assert "LEAKY" in labelled["split"] and "LEAKY" in (tmp_path / "random" / "table3.md").read_text()
    # One row per source trajectory, not per window.
    assert sorted(r["trajectory"] for r in labelled["table3"]) == sorted(p.name for p in pairs)


def test_the_paired_margin_says_what_a_network_adds_to_the_calibration() -> None:
    from model.paired import paired_margin

    rng = np.random.default_rng(0)
    calibration = rng.uniform(0.04, 0.06, 24)
    network = calibration - 0.003 + rng.normal(0, 0.001, 24)
    better = paired_margin(network, calibration)
    assert better["better"] == 24 and better["ci95_m"][1] < 0 and better["mean_m"] == pytest.approx(-0.003, abs=5e-4)
    by = f"{-1000 * better['mean_m']:.1f} mm"
    assert better["verdict"].startswith(f"the LSTM is better than the calibration of its inputs by {by}")
    assert paired_margin(network, calibration) == better  # seeded: the same interval every time
    assert paired_margin(network, calibration, seed=1)["ci95_m"] != better["ci95_m"]
    noise = paired_margin(calibration + rng.normal(0, 0.002, 24), calibration)
    assert noise["ci95_m"][0] < 0 < noise["ci95_m"][1]
    assert noise["verdict"] == "the calibration does it; the LSTM adds nothing measurable here"
    worse = paired_margin(calibration + 0.01, calibration, name="the SNN")
    assert worse["better"] == 0 and worse["verdict"].startswith("the SNN is worse")


def test_random_window_split_deals_single_windows_and_rewards_memorising() -> None:
    from model.baselines import correct_nearest, train_nearest
    from model.gain import mean_ate
    from model.splits import random_window_split

    pairs = circle_pairs(4, 6)
    train_p, val_p, test_p = random_window_split(pairs, window=10, seed=0)
    every = [(p.params["window_of"], p.name) for p in train_p + val_p + test_p]
    assert len(every) == len(set(every)) == sum(len(p.slam) - 9 for p in pairs)  # each window in exactly one set
    assert all(len(p.slam) == 10 for p in test_p)
    assert 0.6 < len(train_p) / len(every) < 0.8 and 0.1 < len(test_p) / len(every) < 0.2
    # The bias of circle_pairs is learnable by memorising where the robot was: the 1-NN ceiling removes most of it.
    nearest = train_nearest(train_p, 10)
    before = np.mean([mean_ate(p.slam, p.ground_truth, 9) for p in test_p])
    after = np.mean([mean_ate(correct_nearest(nearest, p.slam), p.ground_truth, 9) for p in test_p])
    assert after < 0.2 * before, (before, after)


def test_correct_command(tmp_path: Path) -> None:
    from conftest import assert_clean_error, slamscope

    from slam.core.geometry import yaw_quat
    from slam.core.trajectory import TumTrajectory
    from slam.io.formats import format_tum_trajectory, read_tum_trajectory

    settings = TrainSettings(architecture="shallow", window=10, epochs=2, patience=2)
    trained = train(circle_pairs(0, 2), circle_pairs(1, 1), settings, progress=SILENT)
    save_checkpoint(trained, tmp_path / "m.pt")
    p = circle_pairs(4, 1)[0]
    est = tmp_path / "est.txt"
    est.write_text(format_tum_trajectory(TumTrajectory(p.stamps, np.column_stack([p.slam[:, :2], np.zeros(len(p.slam))]),
                                                       yaw_quat(p.slam[:, 2]))))
    r = slamscope("correct", str(est), "--model", str(tmp_path / "m.pt"), "--out", str(tmp_path / "fixed.txt"))
    assert r.returncode == 0, r.stderr
    fixed = read_tum_trajectory(tmp_path / "fixed.txt")
    assert len(fixed) == len(p.slam) and not np.allclose(fixed.xyz[9:, :2], p.slam[9:, :2])
    short = tmp_path / "short.txt"
    short.write_text("\n".join(est.read_text().splitlines()[:6]) + "\n")
    assert_clean_error(slamscope("correct", str(short), "--model", str(tmp_path / "m.pt"), "--out", str(tmp_path / "x.txt")),
                       "short.txt", "fewer than the model's window of 10")
    assert not (tmp_path / "x.txt").exists()
    assert_clean_error(slamscope("correct", str(est), "--model", str(tmp_path / "none.pt"), "--out", str(tmp_path / "x.txt")),
                       "none.pt", "not found")


def test_dataset_pairs_come_from_the_real_pipeline(tmp_path: Path) -> None:
    from model.dataset import build_dataset, load_dataset

    pairs = build_dataset(tmp_path / "ds", "paper-room", count=2, frames=60, seed=5, trajectory="mixed", workers=1,
                          progress=SILENT)
    again = load_dataset(tmp_path / "ds")
    assert [p.name for p in again] == ["paper-room-loop-seed5", "paper-room-random-seed6"]
    for p, q in zip(pairs, again, strict=True):
        assert p.slam.shape == p.ground_truth.shape == (60, 3)
        assert np.allclose(p.slam, q.slam) and q.params["simulation"]["seed"] in (5, 6)
        assert 0 < np.linalg.norm(p.slam[:, :2] - p.ground_truth[:, :2], axis=1).mean() < 0.5
        # The run's context, kept beside the pair: odometry poses, landmarks observed, marginal sigmas.
        assert {k: v.shape for k, v in q.context.items()} == {"odometry": (60, 3), "observed": (60,), "marginal": (60, 3)}
        assert np.allclose(q.context["odometry"], p.context["odometry"]) and q.context["observed"].sum() > 0
        assert np.all(q.context["marginal"] > 0) and not np.allclose(q.context["odometry"], q.slam)
    with pytest.raises(InputError, match="dataset.json"):
        load_dataset(tmp_path / "missing")


def test_score_puts_trained_models_on_unseen_trajectories(tmp_path: Path) -> None:
    from model.scoring import score_models

    settings = TrainSettings(architecture="shallow", window=10, stride=2, epochs=30, batch=50, learning_rate=3e-3,
                             patience=30, seed=0)
    trained = train(circle_pairs(0, 3), circle_pairs(1, 1), settings, progress=SILENT)
    save_checkpoint(trained, tmp_path / "snn.pt")
    unseen = circle_pairs(5, 2)
    rows = score_models(unseen, {"SNN": tmp_path / "snn.pt"}, tmp_path / "scores").rows
    assert [r["trajectory"] for r in rows] == ["t0", "t1", "mean"]
    gain = load_checkpoint(tmp_path / "snn.pt").settings.gain
    assert rows[-1][f"SNN (gain {gain:g})"] < rows[-1]["SLAM input"]  # the bias is learnable, and learnt
    assert (tmp_path / "scores" / "scores.md").read_text().count("\n") >= 4


def test_the_shipped_models_load_and_correct_by_default(tmp_path: Path) -> None:
    from conftest import slamscope

    from model.shipped import shipped_model, shipped_models
    from slam.core.geometry import yaw_quat
    from slam.core.trajectory import TumTrajectory
    from slam.io.formats import format_tum_trajectory, read_tum_trajectory

    assert "paper-room" in shipped_models()
    for name in shipped_models():
        path = shipped_model(name)
        assert path.stat().st_size <= 10 * 2**20
        shipped = load_checkpoint(path)  # weights_only=True inside
        for key in ("training_data", "scores", "val_mean_ate_by_gain", "normaliser", "settings"):
            assert key in shipped.metadata, key
        assert shipped.metadata["settings"]["window"] == shipped.settings.window and 0.0 <= shipped.settings.gain <= 1.0
        poses = circle(120)
        # What a model with context inputs reads beside the poses: here an odometry that is the poses.
        context = {"odometry": poses, "observed": np.ones(120), "marginal": np.full((120, 3), 0.02)}
        exact = correct_poses(shipped, poses, context, gain=1.0)
        assert np.isfinite(exact).all() and not np.allclose(exact, poses)
        if shipped.settings.encoding == "increments":  # integrated motions: bfloat16's rounding would add up
            with pytest.raises(InputError, match="float32"):
                correct_poses(shipped, poses, context, bf16=True)
        else:
            fast = correct_poses(shipped, poses, context, bf16=True, gain=1.0)
            assert np.abs(fast[:, :2] - exact[:, :2]).max() < 0.01  # bfloat16: millimetres for the relative encoding
    gt = circle(200)
    est = tmp_path / "est.txt"
    est.write_text(format_tum_trajectory(TumTrajectory(np.arange(200) / 30.0, np.column_stack([gt[:, :2], np.zeros(200)]),
                                                       yaw_quat(gt[:, 2]))))
    # The paper-room model by default; it reads the wheel odometry beside the estimate (here the same poses).
    result = slamscope("correct", str(est), "--odometry", str(est), "--out", str(tmp_path / "fixed.txt"))
    assert result.returncode == 0, result.stderr
    fixed = read_tum_trajectory(tmp_path / "fixed.txt")
    assert len(fixed) == 200 and "paper-room" in (tmp_path / "fixed.txt").read_text().splitlines()[0]


def test_a_real_estimate_is_anchored_at_its_first_pose(tmp_path: Path) -> None:
    from conftest import assert_clean_error, slamscope, tum_file

    from model.realdata import pair_from_tum

    est, gt = tum_file("freiburg2_pioneer_360-rgbdslam.txt"), tum_file("rgbd_dataset_freiburg2_pioneer_360-groundtruth.txt")
    pair = pair_from_tum(est, gt)
    assert np.allclose(pair.slam[0], pair.ground_truth[0], atol=0.01)  # the known start, nothing fitted
    err = np.linalg.norm(pair.slam[:, :2] - pair.ground_truth[:, :2], axis=1)
    assert 0.5 < err.mean() < 1.5  # RGBD-SLAM drifts on this sequence (evo, SE(3)-aligned: 0.88 m)
    shifted = tmp_path / "late.txt"
    shifted.write_text("\n".join(f"{float(t) + 1000:.4f} " + " ".join(rest) for t, *rest in
                                 (line.split() for line in est.read_text().splitlines() if line and line[0] != "#")))
    assert_clean_error(slamscope("dataset", "--tum", str(shifted), str(gt), "--out", str(tmp_path / "ds")), "late.txt")


def test_the_residual_form_starts_as_the_identity_and_decodes_to_the_truth() -> None:
    from model.losses import training_loss
    from model.networks import zero_output_layer

    pair = circle_pairs(6, 1)[0]
    ends = window_indices(len(pair.slam), 10)
    x = encode_inputs(pair.slam, 10, "residual", ends)
    y = encode_targets(pair.slam, pair.ground_truth, 10, "residual", ends)
    assert np.allclose(x[:, -1, :2], 0.0)  # centred on the last position, headings kept
    assert np.allclose(decode_outputs(pair.slam, y, 10, "residual", ends), pair.ground_truth[ends])
    norm = Normaliser.fit(x, y, "residual")
    assert np.allclose(norm.forward_target(np.zeros((1, 3))), 0.5)  # "no correction" is the zero output's 0.5
    assert np.allclose(norm.inverse_target(norm.forward_target(y)), y)
    for architecture in ("stacked", "shallow"):
        model = build(architecture, 10, **({"units": 16, "head": (16,)} if architecture == "stacked" else {}))
        zero_output_layer(model)
        settings = TrainSettings(architecture=architecture, encoding="residual", window=10)
        untrained = correct_poses(Trained(model, settings, norm, [], {}), pair.slam)
        assert np.allclose(untrained, pair.slam, atol=1e-6), architecture  # before training: SLAM's poses
    # The loss is in metres: predicting no correction costs the mean correction (x, y; theta weighs little).
    loss = training_loss("residual", norm, torch.device("cpu"))
    zero = torch.full((len(y), 3), 0.5)
    value = float(loss(zero, torch.as_tensor(norm.forward_target(y), dtype=torch.float32)))
    expected = (np.abs(y[:, 0]).mean() + np.abs(y[:, 1]).mean() + 0.1 * np.abs(y[:, 2]).mean()) / 3
    assert value == pytest.approx(expected, rel=1e-4)


def test_the_increments_form_decodes_to_the_truth_and_starts_as_the_identity() -> None:
    from model.windows import integrate, motions

    pair = miscalibrated_pairs(0, 1)[0]
    assert np.allclose(integrate(pair.ground_truth[0], motions(pair.ground_truth)), pair.ground_truth, atol=1e-9)
    slam = pair.slam.copy()
    slam[:10] = pair.ground_truth[:10]  # the poses before the first window keep SLAM's motions
    ends = window_indices(len(slam), 10)
    x = encode_inputs(slam, 10, "increments", ends)
    assert np.allclose(x[1:, :-1], x[:-1, 1:])  # a motion is the same input in every window that holds it
    y = encode_targets(slam, pair.ground_truth, 10, "increments", ends)
    assert np.allclose(decode_outputs(slam, y, 10, "increments", ends), pair.ground_truth[ends], atol=1e-9)
    assert np.allclose(decode_outputs(slam, 0 * y, 10, "increments", ends), slam[ends], atol=1e-9)
    with pytest.raises(ValueError, match="whole trajectories"):
        decode_outputs(slam, y[5:], 10, "increments", ends[5:])
    norm = Normaliser.fit(x, y, "increments")
    assert np.allclose(norm.inverse_target(np.full(3, 0.5)), 0.0)  # 0.5, the zeroed output layer, is "no correction"


def test_the_stream_form_is_the_windowed_network_without_the_window() -> None:
    torch.manual_seed(0)
    model = build("stacked", 30).eval()
    x = torch.rand(6, 30, 3)
    out, state = model.stream(x)
    assert out.shape == (6, 30, 3) and len(state) == 2
    assert torch.allclose(out[:, -1], model(x), atol=1e-6)  # from a zero state: the window's output
    # Carried state: two halves in turn are the whole.
    first, carried = model.stream(x[:, :12])
    second, _ = model.stream(x[:, 12:], carried)
    assert torch.allclose(torch.cat([first, second], dim=1), out, atol=1e-6)
    with pytest.raises(ValueError, match="reads the future"):
        build("bidirectional", 30).stream(x)


def test_the_linear_calibration_recovers_a_miscalibrated_robot() -> None:
    from model.calibration import correct_calibration, train_calibration
    from model.gain import mean_ate

    calibration = train_calibration(miscalibrated_pairs(1, 4))
    test = miscalibrated_pairs(2, 3)
    before = np.mean([mean_ate(p.slam, p.ground_truth, 0) for p in test])
    after = np.mean([mean_ate(correct_calibration(calibration, p.slam), p.ground_truth, 0) for p in test])
    assert after < 0.2 * before, (before, after)


def test_the_stream_form_learns_a_miscalibration_and_round_trips(tmp_path: Path) -> None:
    from model.gain import mean_ate

    settings = TrainSettings(architecture="stacked", encoding="increments", form="stream", chunk=50, epochs=30,
                             learning_rate=3e-3, patience=30, seed=0, overrides={"units": 32, "head": (32,)})
    trained = train(miscalibrated_pairs(3, 8), miscalibrated_pairs(4, 2), settings, progress=SILENT)
    assert trained.metadata["form"] == "stream"
    assert min(h["val_mean_ate"] for h in trained.history) < trained.history[0]["val_mean_ate"]
    test = miscalibrated_pairs(5, 3)
    before = np.mean([mean_ate(p.slam, p.ground_truth, 0) for p in test])
    fixed = [correct_poses(trained, p.slam, gain=1.0) for p in test]
    after = np.mean([mean_ate(f, p.ground_truth, 0) for f, p in zip(fixed, test, strict=True)])
    assert after < 0.6 * before, (before, after)
    save_checkpoint(trained, tmp_path / "s.pt")
    loaded = load_checkpoint(tmp_path / "s.pt")
    assert loaded.settings.form == "stream" and np.allclose(correct_poses(loaded, test[0].slam, gain=1.0), fixed[0])
    meta = (tmp_path / "s.json").read_text().replace('"encoding": "increments"', '"encoding": "residual"')
    (tmp_path / "s.json").write_text(meta)
    with pytest.raises(InputError, match="s.json: the stream form runs"):
        load_checkpoint(tmp_path / "s.pt")


def test_the_stream_form_on_the_calibration_starts_at_it_and_round_trips(tmp_path: Path) -> None:
    from model.calibration import correct_calibration, train_calibration

    train_p, val_p = miscalibrated_pairs(6, 4), miscalibrated_pairs(7, 2)
    settings = TrainSettings(architecture="stacked", encoding="increments", form="stream", base="calibration", epochs=1,
                             patience=1, seed=0, learning_rate=0.0, overrides={"units": 16, "head": (16,)})
    trained = train(train_p, val_p, settings, progress=SILENT)
    assert np.asarray(trained.settings.calibration).shape == (4, 3)
    # Not trained (learning rate 0): the zero-initialised correction leaves the calibration's poses.
    calibration = train_calibration(train_p)
    test = miscalibrated_pairs(8, 1)[0]
    assert np.allclose(correct_poses(trained, test.slam, gain=1.0), correct_calibration(calibration, test.slam), atol=1e-6)
    assert np.allclose(correct_poses(trained, test.slam, gain=0.0), correct_calibration(calibration, test.slam), atol=1e-9)
    save_checkpoint(trained, tmp_path / "c.pt")
    assert np.allclose(correct_poses(load_checkpoint(tmp_path / "c.pt"), test.slam), correct_poses(trained, test.slam))
    with pytest.raises(InputError, match="calibration base is for the stream form only"):
        train(train_p, val_p, TrainSettings(base="calibration", epochs=1), progress=SILENT)


def test_the_shipped_paper_room_model_halves_the_error_and_its_calibration_does_it() -> None:
    """What the README claims of the shipped paper-room model, re-measured from the repository on the
    held-out test trajectories of the dataset it was made from (its JSON names them; it trained on
    others and chose its gain on others again): it takes the mean ATE to at most half the SLAM
    input's; so does the linear calibration of its inputs under it (its own base, fitted on its
    training trajectories); and the network adds nothing measurable to that calibration (the paired
    difference's bootstrap interval spans zero, within a few millimetres; model/results/
    paper-preset-new-seeds-24 finds the same on 24 new seeds). If a retrained model helps beyond
    the interval, this fails, and the claim is to be changed with it."""
    from model.dataset import load_dataset
    from model.gain import mean_ate
    from model.paired import NOTHING, paired_margin
    from model.shipped import shipped_model

    shipped = load_checkpoint(shipped_model("paper-room"))
    data = shipped.metadata["training_data"]
    test_names = set(shipped.metadata["scores"]["test"])
    assert test_names and not test_names & set(shipped.metadata["scores"]["train"])
    pairs = [p for p in load_dataset(Path(__file__).parents[1] / data["folder"]) if p.name in test_names]
    assert len(pairs) == len(test_names) >= 10
    start = shipped.first_corrected
    slam = [mean_ate(p.slam, p.ground_truth, start) for p in pairs]
    network = [mean_ate(correct_poses(shipped, p.slam, p.context), p.ground_truth, start) for p in pairs]
    calibration = [mean_ate(correct_poses(shipped, p.slam, p.context, gain=0.0), p.ground_truth, start) for p in pairs]
    assert np.mean(network) <= 0.5 * np.mean(slam) and np.mean(calibration) <= 0.5 * np.mean(slam)
    margin = paired_margin(network, calibration)
    assert margin["verdict"] == NOTHING.format(network="the LSTM"), margin
    assert abs(margin["mean_m"]) < 0.005, margin


def odometry_fixed_pairs(seed: int, count: int, poses: int = 300) -> list:
    """Drives whose wheel odometry is miscalibrated (distances x 1.05, turns x 0.95) and whose SLAM motion
    is the odometry's where the frame observed no landmark and the true one where it observed one: SLAM's
    motions alone cannot say which, while the odometry's context can."""
    from model.windows import motions

    rng = np.random.default_rng(seed)
    out = []
    for p in miscalibrated_pairs(seed, count, poses):
        truth = motions(p.ground_truth)
        odometry = truth * np.array([1.05, 1.05, 0.95])
        observed = (rng.random(poses) < 0.5).astype(float)
        slam = np.where(observed[:, None] > 0, truth, odometry)
        from model.windows import integrate

        out.append(type(p)(p.name, p.stamps, integrate(p.ground_truth[0], slam), p.ground_truth, {},
                           {"odometry": integrate(p.ground_truth[0], odometry), "observed": observed}))
    return out


def test_context_inputs_let_a_corrector_read_what_slams_poses_do_not_say(tmp_path: Path) -> None:
    from model.calibration import correct_calibration, train_calibration
    from model.experiment import method_settings, parse_method
    from model.gain import mean_ate
    from model.windows import context_track, encode_inputs

    train_p, test = odometry_fixed_pairs(11, 4), odometry_fixed_pairs(12, 3)
    pair = test[0]
    track = context_track(len(pair.slam), pair.context, ["odometry", "observed"])
    assert track.shape == (300, 4) and np.allclose(track[:, 3], pair.context["observed"])
    x = encode_inputs(pair.slam, 10, "increments", None, track)
    assert x.shape == (291, 10, 7) and np.allclose(x[0, :, 3:], track[:10])
    before = np.mean([mean_ate(p.slam, p.ground_truth, 0) for p in test])
    plain = train_calibration(train_p)
    with_odometry = train_calibration(train_p, ("odometry",))
    alone = np.mean([mean_ate(correct_calibration(plain, p.slam), p.ground_truth, 0) for p in test])
    read = np.mean([mean_ate(correct_calibration(with_odometry, p.slam, p.context), p.ground_truth, 0) for p in test])
    assert read < 0.05 * before and read < 0.2 * alone, (before, alone, read)
    # A stream LSTM with context inputs: trains, round-trips, and refuses a trajectory without its context.
    assert parse_method("stacked-calibrated+odometry+observed") == ("stacked-calibrated", ["odometry", "observed"])
    settings = method_settings("stacked-calibrated+odometry+observed", TrainSettings(epochs=2, patience=2, seed=0,
                               overrides={"units": 16, "head": (16,)}))
    trained = train(train_p, odometry_fixed_pairs(13, 1), settings, progress=SILENT)
    assert trained.model.lstms[0].input_size == 7 and "reading the run's odometry, observed" in trained.describe()
    # On the calibration of the same inputs: the network's zero share is that calibration.
    assert np.asarray(trained.settings.calibration).shape == (8, 3)
    same = train_calibration(train_p, ("odometry", "observed"))
    assert np.allclose(correct_poses(trained, pair.slam, pair.context, gain=0.0),
                       correct_calibration(same, pair.slam, pair.context), atol=1e-9)
    save_checkpoint(trained, tmp_path / "ctx.pt")
    loaded = load_checkpoint(tmp_path / "ctx.pt")
    assert np.allclose(correct_poses(loaded, pair.slam, pair.context), correct_poses(trained, pair.slam, pair.context))
    with pytest.raises(InputError, match="reads the run's odometry beside its poses, and this trajectory has none"):
        correct_poses(loaded, pair.slam)
    with pytest.raises(InputError, match="context inputs are for the correction encodings"):
        train(train_p, test, TrainSettings(encoding="absolute", context=["observed"], epochs=1), progress=SILENT)
    with pytest.raises(ValueError, match="distinct ones of odometry, observed, marginal"):
        parse_method("stacked+speed")


def test_a_context_model_corrects_a_run_folder_and_a_tum_estimate_with_its_odometry(
        short_sequence: Path, tmp_path: Path) -> None:
    from conftest import assert_clean_error, slamscope

    from app.state import AppState
    from slam.io.formats import read_tum_trajectory
    from slam.pipeline import RunSettings, run

    settings = TrainSettings(form="stream", base="calibration", context=["odometry", "observed"], epochs=1, patience=1,
                             seed=0, overrides={"units": 16, "head": (16,)})
    trained = train(odometry_fixed_pairs(21, 2), odometry_fixed_pairs(22, 1), settings, progress=SILENT)
    save_checkpoint(trained, tmp_path / "ctx.pt")
    rundir = tmp_path / "run"
    run(short_sequence, rundir, RunSettings(), cache_dir=tmp_path / "cache", progress=SILENT)
    model = ["--model", str(tmp_path / "ctx.pt")]
    r = slamscope("correct", str(rundir), *model, "--out", str(rundir / "corrected.txt"))
    assert r.returncode == 0, r.stderr
    from_run = read_tum_trajectory(rundir / "corrected.txt")
    estimate = read_tum_trajectory(rundir / "estimate.txt")
    assert len(from_run) == len(estimate) and not np.allclose(from_run.xyz[1:, :2], estimate.xyz[1:, :2])
    # A TUM estimate alone lacks the landmarks observed; with --odometry it still lacks them: refused, one line.
    assert_clean_error(slamscope("correct", str(rundir / "estimate.txt"), *model, "--out", str(tmp_path / "x.txt")),
                       "estimate.txt", "reads the run's odometry beside its poses", "pass a run folder, or --odometry")
    assert_clean_error(slamscope("correct", str(rundir / "estimate.txt"), *model, "--odometry", str(rundir / "odometry.txt"),
                                 "--out", str(tmp_path / "x.txt")), "reads the run's observed beside its poses")
    assert not (tmp_path / "x.txt").exists()
    # A solution in memory brings the same context (its records): correct_solution, what the app calls.
    from model.correction import correct_solution
    from slam.backend.solve import solve
    from slam.pipeline import frontend_for, open_run_sequence

    run_settings = RunSettings()
    frontend = frontend_for(open_run_sequence(short_sequence, run_settings), run_settings, tmp_path / "cache")
    solution = solve(frontend, run_settings.association, run_settings.backend)
    assert np.allclose(correct_solution(trained, solution)[:, :2], from_run.xyz[:, :2], atol=1e-3)
    # The app reads the same context from its own solution (the run's iSAM2 one, from the cached front-end).
    state = AppState.open(short_sequence, cache_dir=tmp_path / "cache")
    state.set_model(str(tmp_path / "ctx.pt"))
    assert np.allclose(state.correct()[:, :2], from_run.xyz[:, :2], atol=1e-3)


def test_a_shipped_model_is_picked_only_for_the_world_and_preset_it_was_made_at() -> None:
    from model.robot import model_for, simulation_robot
    from slam.sim.simulate import SimulationSettings, apply_simulation_preset

    preset = apply_simulation_preset(SimulationSettings(world="paper-room"), "paper").as_dict()
    assert model_for(simulation_robot(preset, "paper")) == "paper-room"  # what sessions/lstm-correction.json's drive is
    default = SimulationSettings(world="paper-room").as_dict()
    assert model_for(simulation_robot(default, None)) is None  # the default demo: another robot's errors
    assert model_for(simulation_robot({**preset, "world": "office"}, "paper")) is None and model_for(None) is None
