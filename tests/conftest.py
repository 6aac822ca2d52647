"""Shared fixtures: small simulated sequences and runs, made once per test session."""

from __future__ import annotations

from pathlib import Path

import pytest

from slam.run import RunSettings, run
from slam.sim.simulate import SimulationSettings, simulate

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"
TUM = SHARED_DATA / "tum"


def tum_file(name: str) -> Path:
    path = TUM / name
    if not path.exists():
        pytest.skip(f"real TUM data not found at {path}")
    return path


@pytest.fixture(scope="session")
def short_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """120 frames of paper-room, seed 3: enough for every stage to have work."""
    out = tmp_path_factory.mktemp("seq") / "paper-short"
    return simulate(SimulationSettings(world="paper-room", trajectory="loop", frames=120, seed=3), out, progress=False)


@pytest.fixture(scope="session")
def drift_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A sequence whose wheel odometry drifts strongly (5 % wheelbase error), for SLAM to fix."""
    out = tmp_path_factory.mktemp("seq") / "paper-drift"
    settings = SimulationSettings(world="paper-room", trajectory="loop", frames=450, seed=11)
    settings.odometry_noise.wheelbase_error = 0.08
    settings.odometry_noise.wheel_radius_error = 0.03
    return simulate(settings, out, progress=False)


@pytest.fixture(scope="session")
def drift_run(drift_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("run") / "drift"
    cache = tmp_path_factory.mktemp("cache")
    metrics, _ = run(drift_sequence, out, RunSettings(), cache_dir=cache, progress=False)
    return out, metrics
