"""Scores the shipped paper-room model on trajectories of seeds no model saw, beside the linear
calibrations (SLAM's motions alone, and with the inputs the model reads) fitted on the model's own
training trajectories: issue 9's "on new seeds" bar, outside the dataset the model came from.

Usage: .venv/bin/python scripts/score_new_seeds.py NEW_DATASET OUT_DIR
(NEW_DATASET: e.g. slamscope dataset --world paper-room --preset paper --trajectory mixed --count 12
 --frames 1500 --seed 5000 --out NEW_DATASET)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent


def main(dataset: Path, out: Path) -> None:
    from model.calibration import correct_calibration, train_calibration
    from model.checkpoint import load_checkpoint
    from model.correction import correct_poses
    from model.dataset import load_dataset
    from model.experiment import CALIBRATION, write_table
    from model.gain import mean_ate
    from model.scoring import SCORES
    from model.shipped import shipped_model
    from slam.io.outputs import atomic_directory

    shipped = load_checkpoint(shipped_model("paper-room"))
    meta = shipped.metadata
    train_names = set(meta["scores"]["train"])
    training = [p for p in load_dataset(REPO / meta["training_data"]["folder"]) if p.name in train_names]
    context = tuple(shipped.settings.context)
    methods = {CALIBRATION: (train_calibration(training), False),
               f"{CALIBRATION} + {', '.join(context)}": (train_calibration(training, context), True)}
    pairs = load_dataset(dataset)
    seen = {s for s in meta["training_data"]["seeds"]}
    fresh = [p for p in pairs if p.params.get("simulation", {}).get("seed") not in seen]
    if len(fresh) != len(pairs):
        raise SystemExit(f"{dataset}: {len(pairs) - len(fresh)} trajectories have seeds the model's dataset has")
    start = shipped.first_corrected
    rows = []
    for p in pairs:
        row = {"trajectory": p.name, "SLAM input": mean_ate(p.slam, p.ground_truth, start)}
        for name, (model, reads) in methods.items():
            row[name] = mean_ate(correct_calibration(model, p.slam, p.context if reads else None), p.ground_truth, start)
        row[f"shipped paper-room ({shipped.describe()})"] = mean_ate(correct_poses(shipped, p.slam, p.context),
                                                                     p.ground_truth, start)
        rows.append(row)
    rows.append({"trajectory": "mean", **{k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "trajectory"}})
    with atomic_directory(out, SCORES, [dataset]) as tmp:
        write_table(tmp / "scores", rows, f"Mean ATE (m) on {len(pairs)} paper-preset trajectories of new seeds "
                     f"({', '.join(str(p.params['simulation']['seed']) for p in pairs)}); calibrations fitted on the "
                     "shipped model's own training trajectories")
    print((out / "scores.md").read_text())


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
