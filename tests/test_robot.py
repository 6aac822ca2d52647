"""A model knows its robot (model.robot): the shipped models record theirs, and correct, export-map,
score and the app refuse, or warn about, a run of another robot: the audit's four (issue 19)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_clean_error, miscalibrated_pairs, slamscope

from model.robot import differences, model_for, model_robot, robot_check, same_robot, sequence_robot, simulation_robot
from model.shipped import shipped_model
from slam.core.errors import InputError
from slam.sim.simulate import SimulatedSequence, SimulationSettings, apply_simulation_preset

# (wheelbase error, wheel radius error): the paper preset's robot and the audit's four others.
PRESET = (0.10, 0.05)
AUDIT = {"+5%/+2%": (0.05, 0.02), "signs flipped": (-0.10, -0.05), "no wheel error": (0.0, 0.0), "+10%/-5%": (0.10, -0.05)}


def simulation(wheels: tuple[float, float], world: str = "paper-room") -> dict:
    """A simulation.json of paper-room at the preset, with these wheels."""
    settings = apply_simulation_preset(SimulationSettings(world=world), "paper")
    settings.odometry_noise.wheelbase_error, settings.odometry_noise.wheel_radius_error = wheels
    return settings.as_dict()


def shipped_meta(name: str = "paper-room") -> dict:
    return json.loads(shipped_model(name).with_suffix(".json").read_text())


def test_the_shipped_models_record_their_robot() -> None:
    for name in ("paper-room", "pioneer"):
        robot = shipped_meta(name)["robot"]
        assert robot["source"] == "simulated" and robot["preset"] == "paper"
        assert robot["odometry"] == [{"source": "wheel", "alpha1": 0.05, "alpha2": 0.02, "alpha3": 0.05, "alpha4": 0.01,
                                      "wheel_radius_error": 0.05, "wheelbase_error": 0.1}]
        assert robot["camera"]["fx"] == 520.9 and robot["slam_error_m"]["min"] < robot["slam_error_m"]["max"]
    assert shipped_meta()["robot"]["worlds"] == ["paper-room"]
    assert shipped_meta()["robot"]["slam_error_m"]["min"] == pytest.approx(0.164, abs=1e-3)  # README: 0.164-1.076 m


def test_the_audits_four_robots_differ_and_the_presets_does_not() -> None:
    robot = shipped_meta()["robot"]
    assert differences(robot, simulation_robot(simulation(PRESET), "paper")) == []
    for label, wheels in AUDIT.items():
        found = differences(robot, simulation_robot(simulation(wheels), "paper"))
        assert found, label
        for key, (mine, theirs) in zip(("wheelbase error", "wheel radius error"), zip(wheels, PRESET, strict=True),
                                       strict=True):
            if mine != theirs:
                assert any(f.startswith(f"{key} {100 * mine:+g} % here, {100 * theirs:+g} % in its training")
                           for f in found), (label, found)
    # The back-end preset is part of the regime: the preset's wheels under our own back-end are another SLAM error.
    assert differences(robot, simulation_robot(simulation(PRESET), None)) == [
        "back-end preset none (the defaults) here, paper in its training"]


def test_the_app_picks_a_shipped_model_only_for_its_own_robot() -> None:
    def sequence(wheels: tuple[float, float], world: str = "paper-room") -> SimulatedSequence:
        settings = apply_simulation_preset(SimulationSettings(world=world, frames=5), "paper")
        settings.odometry_noise.wheelbase_error, settings.odometry_noise.wheel_radius_error = wheels
        return SimulatedSequence(settings, render_step=3)

    assert model_for(sequence_robot(sequence(PRESET), "paper")) == "paper-room"
    assert model_for(sequence_robot(sequence(PRESET), None)) is None  # the default back-end
    assert model_for(sequence_robot(sequence(PRESET, "office"), "paper")) is None  # a world it never saw
    for label, wheels in AUDIT.items():
        assert model_for(sequence_robot(sequence(wheels), "paper")) is None, label
    assert model_for(None) is None  # a recording: its robot is unknown
    # Chosen by hand, the app says in one line that it is another robot's.
    meta = shipped_meta()
    assert not same_robot(meta, simulation_robot(simulation(AUDIT["no wheel error"]), "paper"))


def test_a_checkpoint_without_a_robot_still_loads_and_is_said_so(tmp_path: Path) -> None:
    from model.checkpoint import load_checkpoint

    for name in ("pt", "json"):
        shutil.copy(shipped_model("paper-room").with_suffix(f".{name}"), tmp_path / f"old.{name}")
    meta = json.loads((tmp_path / "old.json").read_text())
    del meta["robot"]
    (tmp_path / "old.json").write_text(json.dumps(meta))
    old = load_checkpoint(tmp_path / "old.pt")
    assert "robot" not in old.metadata
    note = robot_check("old.pt", old.metadata, simulation_robot(simulation(AUDIT["+5%/+2%"]), "paper"), "RUN", "")
    assert note is not None and "records no robot" in note


def test_an_experiments_checkpoints_record_the_robot_of_their_training_trajectories() -> None:
    pairs = miscalibrated_pairs(0, 2)
    for p in pairs:
        p.params = {"simulation": simulation(AUDIT["+10%/-5%"])}
    robot = model_robot(pairs)
    assert robot["odometry"][0]["wheel_radius_error"] == -0.05 and robot["worlds"] == ["paper-room"]
    assert robot["preset"] == "paper" and robot["slam_error_m"]["max"] > 0
    assert model_robot(miscalibrated_pairs(0, 1))["source"] == "recorded"  # no simulation recorded: a real system's


def _dataset(tmp_path: Path, wheels: tuple[float, float] | None) -> Path:
    """Three trajectories of a robot with these wheels (None: another system's real output), with
    the odometry the shipped model reads beside them."""
    from model.dataset import write_dataset

    pairs = miscalibrated_pairs(11, 3, poses=200)
    for p in pairs:
        p.params = {} if wheels is None else {"simulation": simulation(wheels)}
        p.context = {"odometry": p.slam.copy()}
    out = tmp_path / f"ds-{wheels}"
    write_dataset(out, pairs, {"generator": "test"})
    return out


def test_score_refuses_the_shipped_model_on_another_robot(tmp_path: Path) -> None:
    model = f"paper-room={shipped_model('paper-room')}"
    for label, wheels in AUDIT.items():
        data = _dataset(tmp_path, wheels)
        assert_clean_error(slamscope("score", str(data), "--model", model, "--out", str(tmp_path / "s")),
                           "paper-room was made for another robot", "wheel", "--force")
        assert not (tmp_path / "s").exists(), label
    forced = slamscope("score", str(data), "--model", model, "--force", "--out", str(tmp_path / "forced"))
    assert forced.returncode == 0, forced.stderr
    assert "note: paper-room was made for another robot" in forced.stdout
    own = slamscope("score", str(_dataset(tmp_path, PRESET)), "--model", model, "--out", str(tmp_path / "own"))
    assert own.returncode == 0, own.stderr
    assert "note:" not in own.stdout and "calibration of its inputs" in own.stdout  # the context passed, the margin given
    assert (tmp_path / "own" / "paired.md").is_file()
    real = slamscope("score", str(_dataset(tmp_path, None)), "--model", model, "--out", str(tmp_path / "real"))
    assert real.returncode == 0, real.stderr
    assert "note: paper-room is a calibration of a simulated robot" in real.stdout


def _run_of(run: Path, tmp_path: Path, name: str, wheels: tuple[float, float] | None, preset: str | None) -> Path:
    """A copy of a run folder whose sequence is a folder holding only a simulation.json of a robot with
    these wheels (None: a recording's folder, no simulation.json): what the robot check reads."""
    out = tmp_path / name
    shutil.copytree(run, out)
    sequence = tmp_path / f"{name}-sequence"
    sequence.mkdir()
    if wheels is not None:
        (sequence / "simulation.json").write_text(json.dumps(simulation(wheels)))
    settings = json.loads((out / "settings.json").read_text())
    settings["sequence"], settings["preset"] = str(sequence), preset
    (out / "settings.json").write_text(json.dumps(settings))
    return out


def test_correct_and_export_map_refuse_a_run_of_another_robot(drift_run: tuple[Path, dict], tmp_path: Path) -> None:
    run, _ = drift_run
    for label, wheels in AUDIT.items():
        rundir = _run_of(run, tmp_path, label.replace("/", "-").replace(" ", "-"), wheels, "paper")
        assert_clean_error(slamscope("correct", str(rundir), "--out", str(tmp_path / "c.txt")),
                           str(rundir), "paper-room was made for another robot", "in its training", "--force")
        assert not (tmp_path / "c.txt").exists()
    forced = slamscope("correct", str(rundir), "--force", "--out", str(tmp_path / "c.txt"))
    assert forced.returncode == 0 and "note: paper-room was made for another robot" in forced.stdout, forced.stderr
    own = _run_of(run, tmp_path, "own", PRESET, "paper")
    done = slamscope("correct", str(own), "--out", str(tmp_path / "own.txt"))
    assert done.returncode == 0 and "note" not in done.stdout, done.stdout + done.stderr
    recording = _run_of(run, tmp_path, "recording", None, "paper")
    said = slamscope("correct", str(recording), "--out", str(tmp_path / "rec.txt"))
    assert said.returncode == 0, said.stderr
    notes = [line for line in said.stdout.splitlines() if line.startswith("note:")]
    assert len(notes) == 1 and "a calibration of a simulated robot" in notes[0] and "recording" in notes[0]
    # The drift run itself: its own sequence, our default back-end and 8 % / 3 % wheels.
    assert_clean_error(slamscope("export-map", str(run), "--trajectory", "corrected", "--model", "paper-room",
                                 "--out", str(tmp_path / "map")), "back-end preset none", "wheelbase error +8 % here")


def test_robot_check_says_one_line_for_each_case() -> None:
    meta = shipped_meta()
    with pytest.raises(InputError, match="wheelbase error -10 % here, \\+10 % in its training"):
        robot_check("paper-room", meta, simulation_robot(simulation(AUDIT["signs flipped"]), "paper"), "RUN", "")
    assert robot_check("paper-room", meta, simulation_robot(simulation(PRESET), "paper"), "RUN", "") is None
    office = robot_check("paper-room", meta, simulation_robot(simulation(PRESET, "office"), "paper"), "RUN", "")
    assert office is not None and "office, a world it never saw" in office
    unknown = robot_check("paper-room", meta, None, "RUN", "it is a recording")
    assert unknown is not None and "\n" not in unknown and "calibration of a simulated robot" in unknown
    assert np.isfinite(meta["robot"]["slam_error_m"]["median"])
