"""The self-calibration test's tolerance on dev seeds (issue 19 §2; slam.backend.calibration): per
tolerance, on the robots asked, robot k's `count` trajectories of seeds SEED + 100 k + j made as
scripts/self_calibration_table.py makes them (self-calibrated and plain SLAM of one front-end), with
the test's covariance widened by that tolerance; printed as markdown: self-calibrated / SLAM (mean
ATE from pose 29, as `slamscope score`), on how many drives it is worse than SLAM, on how many above
0.5 x SLAM's, and on how many the calibration is applied. Dev seeds only (12000, 13000): never the
held-out table's. Without the surface offsets, as the tolerance was chosen (before they existed).

Usage: .venv/bin/python scripts/self_calibration_tolerance.py WORK [--seed 13000] [--count 16]
       [--robots 1 3] [--tolerances 0 0.0025 0.005] [--workers 2]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from self_calibration_table import DEV_SEEDS, ROBOTS, make_datasets, one_line_errors  # noqa: E402


def robot_line(k: int, tolerance: float, selfcal: list, plain: list, start: int) -> str:
    """One markdown row: robot k's self-calibrated against plain SLAM at this tolerance, mean ATE from pose `start`."""
    from model.gain import mean_ate

    slam = np.array([mean_ate(p.slam, p.ground_truth, start) for p in plain])
    mine = np.array([mean_ate(s.slam, s.ground_truth, start) for s in selfcal])
    applied = sum(s.params["backend"]["calibration_estimate"]["applied"] for s in selfcal)
    n = len(slam)
    return (f"| {tolerance:g} | {ROBOTS[k][0]} | {mine.mean() / slam.mean():.2f} x | {int((mine > slam).sum())} of {n} | "
            f"{int((mine > 0.5 * slam).sum())} of {n} | {applied} of {n} |")


def main(argv: list[str] | None = None) -> None:
    from model.checkpoint import load_checkpoint
    from model.dataset import load_dataset
    from model.shipped import shipped_model
    from slam.backend.calibration import chi_square_threshold
    from slam.backend.factors import BackendSettings

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("work", type=Path)
    ap.add_argument("--seed", type=int, default=13000, choices=sorted(DEV_SEEDS - {10000}))
    ap.add_argument("--count", type=int, default=16)
    ap.add_argument("--robots", type=int, nargs="+", default=[1, 3], choices=range(len(ROBOTS)))
    ap.add_argument("--tolerances", type=float, nargs="+", default=[0.0, 0.0025, 0.005])
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args(argv)
    start = load_checkpoint(shipped_model("paper-room")).settings.window - 1  # as the table and `slamscope score`
    p = BackendSettings().calibration_significance
    lines = [f"Seeds {args.seed} + 100 k + j, j < {args.count}; 900 frames; test at {100 * p:g} % "
             f"({chi_square_threshold(p):.2f})", "",
             "| tolerance | robot | self-calibrated / SLAM | worse than SLAM | above 0.5 x SLAM | applied |",
             "|---|---|---|---|---|---|"]
    for tolerance in args.tolerances:
        for k in args.robots:
            work = args.work / f"tolerance-{tolerance:g}"
            selfcal, plain, _ = make_datasets(work, k, 900, args.count, args.workers, args.seed,
                                              {"calibration_tolerance": tolerance, "calibration_surface": False},
                                              args.work / "cache")
            lines.append(robot_line(k, tolerance, load_dataset(selfcal), load_dataset(plain), start))
    print("\n".join(lines))


if __name__ == "__main__":
    one_line_errors(main, "self_calibration_tolerance.py")
