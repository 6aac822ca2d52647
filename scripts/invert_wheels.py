"""Why the paper preset's error is correctable: its known wheel errors inverted on SLAM's motions (no
learning, no fit): each motion (rot1, trans, rot2) divided by the simulator's s_rot and s_trans
(slam.sim.odometry.OdometryNoise) and the trajectory integrated again from its first pose. Writes
the mean ATE of SLAM and of the inverted motions per trajectory, and their range.

Usage: .venv/bin/python scripts/invert_wheels.py DATASET OUT_DIR
(e.g. model/data/paper-preset-v1 model/results/paper-preset-inverted-wheels)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np


def inverted(slam: np.ndarray, simulation: dict) -> np.ndarray:
    """SLAM's poses with every motion's systematic wheel error undone."""
    from model.windows import integrate, motions

    noise = simulation["odometry_noise"]
    s_trans = 1.0 + noise["wheel_radius_error"]
    s_rot = (1.0 + noise["wheel_radius_error"]) / (1.0 + noise["wheelbase_error"])
    m = motions(slam)
    trans, rot1 = np.hypot(m[:, 0], m[:, 1]) / s_trans, np.arctan2(m[:, 1], m[:, 0]) / s_rot
    fixed = np.column_stack([trans * np.cos(rot1), trans * np.sin(rot1), m[:, 2] / s_rot])
    fixed[0] = 0.0
    return integrate(slam[0], fixed)


def main(dataset: Path, out: Path) -> None:
    from model.dataset import load_dataset
    from model.experiment import write_table
    from model.gain import mean_ate
    from model.scoring import SCORES
    from slam.io.outputs import atomic_directory

    pairs = load_dataset(dataset)
    rows = [{"trajectory": p.name, "SLAM input": mean_ate(p.slam, p.ground_truth, 0),
             "known wheel errors inverted": mean_ate(inverted(p.slam, p.params["simulation"]), p.ground_truth, 0)}
            for p in pairs]
    columns = [k for k in rows[0] if k != "trajectory"]
    summary = [{"trajectory": f"{stat} of {len(rows)}", **{k: float(f([r[k] for r in rows])) for k in columns}}
               for stat, f in (("min", np.min), ("median", np.median), ("mean", np.mean), ("max", np.max))]
    with atomic_directory(out, SCORES, [dataset]) as tmp:
        write_table(tmp / "scores", rows + summary, f"Mean ATE (m) of SLAM and of SLAM's motions with the simulated "
                    f"wheel errors inverted (no learning), {dataset.name}")
    print((out / "scores.md").read_text())


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
