"""Shared fixtures: small simulated sequences and runs, made once per test session."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from model.dataset import TrajectoryPair
from slam.core.geometry import wrap_angle
from slam.core.progress import SILENT
from slam.pipeline import RunSettings, run
from slam.sim.simulate import SimulationSettings, simulate

# A suite started as a background job of a script (`bash .ci/run &`, nohup) inherits SIGINT ignored, and
# so would every command the tests start: Python installs its Ctrl-C handler only where SIGINT is not
# ignored, and the tests that interrupt a command would see it run on. Handled here, the commands start
# with the default action again (an exec resets handled signals, not ignored ones).
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

REPO = Path(__file__).resolve().parent.parent
SHARED_DATA = REPO.parent / "shared" / "data"
TUM = SHARED_DATA / "tum"


def slamscope(*args: str, cache: Path | None = None) -> subprocess.CompletedProcess:
    """The real command line in a subprocess (SLAMSCOPE_CACHE set to `cache` when given)."""
    env = dict(os.environ)
    if cache is not None:
        env["SLAMSCOPE_CACHE"] = str(cache)
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, cwd=REPO, env=env,
                          timeout=600)


def assert_clean_error(result: subprocess.CompletedProcess, *needles: str) -> None:
    """Exit code 2 and one line on stderr, no traceback, holding every needle."""
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert "Traceback" not in result.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def refused(capture: pytest.CaptureFixture, argv: list[str], *needles: str) -> str:
    """The command line in-process (`app.cli.main(argv)`) exits 2 with exactly one line on stderr,
    holding every needle (with capfd, at the file-descriptor level, so OpenCV's own lines count)."""
    from app.cli import main

    capture.readouterr()
    assert main(argv) == 2
    err = capture.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    for needle in needles:
        assert needle in err[0], err[0]
    return err[0]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(condition: Callable[[], bool], timeout: float, poll: float = 0.05) -> bool:
    """Poll `condition` until it holds or `timeout` seconds pass; whether it held."""
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(poll)
    return True


def circle(n: int = 400, turns: float = 2.0) -> np.ndarray:
    """Planar poses along a circle of radius 3 m, heading along it."""
    t = np.linspace(0, 2 * np.pi * turns, n)
    return np.column_stack([3 * np.cos(t), 3 * np.sin(t), wrap_angle(t + np.pi / 2)])


def circle_pairs(seed: int, count: int) -> list[TrajectoryPair]:
    """`count` circular trajectories whose SLAM estimate carries a constant bias a network can learn."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        gt = circle(300, 1.5 + 0.2 * k)
        slam = gt + np.array([0.3, -0.2, 0.0]) + rng.normal(0, 0.01, gt.shape)
        slam[:, 2] = wrap_angle(slam[:, 2])
        out.append(TrajectoryPair(f"t{k}", np.arange(len(gt)) / 30.0, slam, gt, {}))
    return out


def miscalibrated_pairs(seed: int, count: int, poses: int = 300) -> list[TrajectoryPair]:
    """`count` smooth random drives whose SLAM estimate integrates every true motion with a miscalibrated
    robot's scales (turns x 0.95, distances x 1.05) and a little noise: the paper preset's drift."""
    from model.windows import integrate, motions

    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        turn = np.convolve(rng.normal(0, 0.08, poses), np.ones(15) / 15, mode="same")
        truth = np.zeros((poses, 3))
        truth[1:, 0], truth[1:, 2] = 0.03, turn[1:]
        gt = integrate(np.zeros(3), truth)
        odo = motions(gt) * np.array([1.05, 1.05, 0.95]) + rng.normal(0, [2e-4, 2e-4, 5e-4], (poses, 3))
        out.append(TrajectoryPair(f"m{seed}-{k}", np.arange(poses) / 30.0, integrate(gt[0], odo), gt, {}))
    return out


def numerical_jacobian(factor, values, keys: tuple[tuple[int, int], ...], step: float = 1e-7) -> np.ndarray:
    """A gtsam factor's unwhitened error differentiated by forward differences in each key's tangent space
    (`keys`: (key, dimension) in the factor's order): what its analytic Jacobian should be."""
    import gtsam

    e0, columns = factor.unwhitenedError(values), []
    for key, dim in keys:
        for k in range(dim):
            delta = gtsam.VectorValues()
            for other, d in keys:
                delta.insert(other, np.eye(d)[k] * step if other == key else np.zeros(d))
            columns.append((factor.unwhitenedError(values.retract(delta)) - e0) / step)
    return np.array(columns).T


def tum_file(name: str) -> Path:
    path = TUM / name
    if not path.exists():
        pytest.skip(f"real TUM data not found at {path}")
    return path


@pytest.fixture(scope="session")
def short_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """120 frames of paper-room, seed 3: enough for every stage to have work."""
    out = tmp_path_factory.mktemp("seq") / "paper-short"
    return simulate(SimulationSettings(world="paper-room", trajectory="loop", frames=120, seed=3), out, progress=SILENT)


@pytest.fixture(scope="session")
def drift_sequence(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A sequence whose wheel odometry drifts strongly (5 % wheelbase error), for SLAM to fix."""
    out = tmp_path_factory.mktemp("seq") / "paper-drift"
    settings = SimulationSettings(world="paper-room", trajectory="loop", frames=450, seed=11)
    settings.odometry_noise.wheelbase_error = 0.08
    settings.odometry_noise.wheel_radius_error = 0.03
    return simulate(settings, out, progress=SILENT)


@pytest.fixture(scope="session")
def drift_run(drift_sequence: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("run") / "drift"
    cache = tmp_path_factory.mktemp("cache")
    metrics, _ = run(drift_sequence, out, RunSettings(), cache_dir=cache, progress=SILENT)
    return out, metrics


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A 30-frame paper-room sequence (objects in view from the start), a run of it and the run's cache,
    made once per test module (the hostile tests change copies of them, never them)."""
    from app.cli import main

    root = tmp_path_factory.mktemp("small")
    seq = simulate(SimulationSettings(world="paper-room", trajectory="loop", frames=30, seed=3), root / "seq",
                   progress=SILENT)
    assert main(["run", str(seq), "--out", str(root / "run"), "--quiet", "--cache-dir", str(root / "cache")]) == 0
    return {"seq": seq, "run": root / "run", "cache": root / "cache", "root": root}
