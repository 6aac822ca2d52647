"""--preset paper: the paper's error regime (odometry drift, detector noise, a Gaussian back-end
that believes its wheels) puts a held-out paper-room drive in the paper's Table III band."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from app.cli import main
from slam.backend.solve import solve
from slam.pipeline import RunSettings, apply_run_preset, frontend_for
from slam.sim.simulate import SimulatedSequence, SimulationSettings, apply_simulation_preset

PAPER_BAND = (0.17, 0.71)  # SLAM input mean ATE, m (Table III)


def test_the_paper_preset_reaches_the_papers_band_where_ours_does_not() -> None:
    settings = apply_simulation_preset(SimulationSettings(world="paper-room", trajectory="random", frames=900, seed=3),
                                       "paper")
    sequence = SimulatedSequence(settings)
    run_settings = apply_run_preset(RunSettings(), "paper")
    run_settings.detector.seed = 3
    frontend = frontend_for(sequence, run_settings, cache_dir=None)
    paper = solve(frontend, run_settings.association, run_settings.backend)
    ours = solve(frontend, run_settings.association, RunSettings().backend)  # the same frames, our back-end

    def mean_ate(poses: np.ndarray) -> float:
        return float(np.linalg.norm(poses[:, :2] - sequence.ground_truth[:, :2], axis=1).mean())

    assert PAPER_BAND[0] <= mean_ate(paper.trajectory) <= PAPER_BAND[1], mean_ate(paper.trajectory)
    assert mean_ate(ours.trajectory) < 0.6 * mean_ate(paper.trajectory)
    assert mean_ate(paper.trajectory) < mean_ate(paper.odometry)  # still SLAM: the landmarks help


def test_the_preset_flags_are_recorded_and_single_flags_override_them(tmp_path: Path) -> None:
    seq = tmp_path / "seq"
    assert main(["simulate", "--preset", "paper", "--wheelbase-error", "0.2", "--frames", "40", "--out", str(seq)]) == 0
    simulation = json.loads((seq / "simulation.json").read_text())
    assert simulation["preset"] == "paper"
    assert simulation["odometry_noise"]["wheelbase_error"] == 0.2 and simulation["odometry_noise"]["wheel_radius_error"] == 0.05
    run = tmp_path / "run"
    assert main(["run", str(seq), "--preset", "paper", "--miss-rate", "0.1", "--out", str(run), "--quiet", "--no-cache"]) == 0
    recorded = json.loads((run / "settings.json").read_text())
    assert recorded["preset"] == "paper" and recorded["backend"]["robust"] == "none"
    assert recorded["detector"]["miss_rate"] == 0.1 and recorded["detector"]["box_jitter"] == 8.0
