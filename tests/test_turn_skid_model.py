"""The shipped paper-room-turn-skid model (issue 19 §4): the paper's windowed stacked LSTM for the
paper preset's robot whose turns skid (`--turn-skid 0.5`), the one regime where a network beat the
linear calibration of its inputs beyond the bootstrap interval. What it claims, re-measured from
the repository on drives it never saw; and that it is picked for its robot only, and refused
elsewhere with a line naming what differs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_error, free_port, slamscope

from model.calibration import correct_calibration, train_calibration
from model.checkpoint import load_checkpoint
from model.correction import correct_poses
from model.dataset import load_dataset
from model.gain import mean_ate
from model.paired import paired_margin
from model.robot import differences, model_for, pair_robot, sequence_robot
from model.shipped import shipped_model
from model.splits import training_pairs
from slam.sim.simulate import SimulatedSequence, SimulationSettings, apply_simulation_preset

REPO = Path(__file__).resolve().parents[1]
NAME = "paper-room-turn-skid"
HELD_OUT = REPO / "model" / "data" / "turn-skid-heldout-v1"


def skid_settings(turn_skid: float, frames: int = 5) -> SimulationSettings:
    settings = apply_simulation_preset(SimulationSettings(world="paper-room", frames=frames), "paper")
    settings.odometry_noise.turn_skid = turn_skid
    return settings


def test_it_records_its_regime_and_the_command_that_makes_it() -> None:
    meta = json.loads(shipped_model(NAME).with_suffix(".json").read_text())
    assert meta["robot"]["odometry"][0]["turn_skid"] == 0.5 and meta["robot"]["preset"] == "paper"
    assert meta["robot"]["worlds"] == ["paper-room"]
    assert meta["made_by"] == "bash scripts/train_turn_skid.sh" and (REPO / "scripts" / "train_turn_skid.sh").is_file()
    train, test = meta["scores"]["train"], meta["scores"]["test"]
    assert len(train) == 48 and len(test) == 24 and all(n.endswith("-head") for n in train)
    pairs = load_dataset(REPO / meta["training_data"]["folder"])
    assert len(training_pairs(pairs, train)) == 48 and not {n.removesuffix("-head") for n in train} & set(test)


def test_it_is_picked_for_its_robot_only() -> None:
    skid = sequence_robot(SimulatedSequence(skid_settings(0.5), render_step=3), "paper")
    plain = sequence_robot(SimulatedSequence(skid_settings(0.0), render_step=3), "paper")
    assert model_for(skid) == NAME and model_for(plain) == "paper-room"
    assert model_for(sequence_robot(SimulatedSequence(skid_settings(0.3), render_step=3), "paper")) is None
    meta = json.loads(shipped_model(NAME).with_suffix(".json").read_text())
    assert differences(meta["robot"], plain) == ["turn skid 0.0 here, 0.5 in its training"]
    # It learnt plain SLAM's errors: on self-calibrated SLAM of its own robot it would undo the skid twice.
    calibrated = sequence_robot(SimulatedSequence(skid_settings(0.5), render_step=3), "paper", self_calibrated=True)
    assert model_for(calibrated) is None and differences(meta["robot"], calibrated) == [
        "SLAM self-calibrated (run --self-calibrate) here, not self-calibrated in its training"]


def test_it_beats_the_calibration_of_its_inputs_on_drives_it_never_saw() -> None:
    """The README's claim: on 24 new turn-skid drives (seeds no training, validation or test set
    used), the network's mean ATE is below that of the linear calibration of its inputs (fitted on
    its own training trajectories), and the paired difference's bootstrap interval is below zero."""
    shipped = load_checkpoint(shipped_model(NAME))
    meta = shipped.metadata
    fit = training_pairs(load_dataset(REPO / meta["training_data"]["folder"]), meta["scores"]["train"])
    calibration = train_calibration(fit)
    pairs = load_dataset(HELD_OUT)
    seen = {s for s in meta["training_data"]["seeds"]}
    assert len(pairs) == 24 and not seen & {p.params["simulation"]["seed"] for p in pairs}
    assert all(differences(meta["robot"], pair_robot(p)) == [] for p in pairs)
    start = shipped.first_corrected
    slam = [mean_ate(p.slam, p.ground_truth, start) for p in pairs]
    network = [mean_ate(correct_poses(shipped, p.slam), p.ground_truth, start) for p in pairs]
    least_squares = [mean_ate(correct_calibration(calibration, p.slam), p.ground_truth, start) for p in pairs]
    assert np.mean(network) < np.mean(least_squares) < np.mean(slam)
    margin = paired_margin(network, least_squares)
    assert margin["ci95_m"][1] < 0, margin


def test_correct_and_the_app_pick_it_for_a_turn_skid_run_and_refuse_it_elsewhere(tmp_path: Path) -> None:
    for label, skid in (("skid", "0.5"), ("plain", "0")):
        seq = tmp_path / f"{label}-seq"
        assert slamscope("simulate", "--preset", "paper", "--turn-skid", skid, "--frames", "60", "--seed", "5",
                         "--out", str(seq)).returncode == 0
        r = slamscope("run", str(seq), "--preset", "paper", "--quiet", "--out", str(tmp_path / f"{label}-run"),
                      "--cache-dir", str(tmp_path / "cache"))
        assert r.returncode == 0, r.stderr
    # The default model (paper-room) is refused on the turn-skid run, naming the one made for it.
    r = slamscope("correct", str(tmp_path / "skid-run"), "--out", str(tmp_path / "a.txt"))
    assert_clean_error(r, "paper-room was made for another robot", "turn skid 0.5 here, 0.0 in its training",
                       f"the shipped {NAME} was made for it (--model {NAME})")
    r = slamscope("correct", str(tmp_path / "skid-run"), "--model", NAME, "--out", str(tmp_path / "b.txt"))
    assert r.returncode == 0 and "corrected" in r.stdout, r.stderr
    assert f"note: {NAME}: it beats the linear calibration of its inputs over whole drives" in r.stdout  # its caveat
    r = slamscope("correct", str(tmp_path / "plain-run"), "--model", NAME, "--out", str(tmp_path / "c.txt"))
    assert_clean_error(r, f"{NAME} was made for another robot", "turn skid 0.0 here, 0.5 in its training",
                       "the shipped paper-room was made for it")
    r = slamscope("run", str(tmp_path / "skid-seq"), "--preset", "paper", "--self-calibrate", "--quiet", "--out",
                  str(tmp_path / "skid-selfcal-run"), "--cache-dir", str(tmp_path / "cache"))
    assert r.returncode == 0, r.stderr
    r = slamscope("correct", str(tmp_path / "skid-selfcal-run"), "--model", NAME, "--out", str(tmp_path / "d.txt"))
    assert_clean_error(r, f"{NAME} was made for another robot", "SLAM self-calibrated (run --self-calibrate) here")
    assert not any((tmp_path / f"{x}.txt").exists() for x in "acd")
    # The app opens the turn-skid run with the model made for its robot.
    r = slamscope("app", str(tmp_path / "skid-run"), "--port", str(free_port()), "--exit-after", "1")
    assert r.returncode == 0, r.stderr
    assert f"correcting with the shipped {NAME}, made for this sequence's robot" in r.stdout


def test_the_turn_skid_session_opens_its_drive_with_the_model(tmp_path: Path) -> None:
    """sessions/turn-skid-correction.json: a turn-skid drive no model saw (its demo simulated on first
    use), opened with the shipped turn-skid model; its description's figures are the state's."""
    from app.session import open_session, read_session
    from slam.core.errors import InputError

    path = REPO / "sessions" / "turn-skid-correction.json"
    state, session = open_session(path)
    assert session.model == NAME and session.sequence["demo"]["turn_skid"] == 0.5
    robot = sequence_robot(state.sequence, state.settings.preset)  # from its simulation.json
    assert robot["odometry"][0]["turn_skid"] == 0.5 and model_for(robot) == NAME and state.model_name == NAME
    assert state.model_note.startswith(f"note: {NAME}: it beats")  # its caveat, shown on the page
    slam, corrected = state.mean_ate(state.solution.trajectory), state.mean_ate(state.correct())
    assert corrected < 0.5 * slam, (slam, corrected)
    assert f"iSAM2 {slam:.3f} m" in session.description and f"{corrected:.3f} m" in session.description
    # A session whose demo asks for a skid that is not a number is refused in one line naming the key.
    bad = json.loads(path.read_text())
    bad["sequence"]["demo"]["turn_skid"] = "lots"
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(InputError, match=r"sequence\.demo\.turn_skid") as refused:
        read_session(tmp_path / "bad.json")
    assert "\n" not in str(refused.value)
