"""What a network adds to the calibration of its inputs at each horizon: every drive of a dataset cut
into consecutive segments of L poses, each segment started at its true pose (the SLAM estimate moved
rigidly so that its first pose is the ground truth's, as a drive of L poses would start), and the
network's mean ATE beside that of the calibration of its inputs (model.scoring.calibration_of_inputs)
on each segment; per drive the mean over its segments, and the paired margin over drives
(model.paired). Also the model's own validation set (split_named's tails of its training drives,
whose scores chose its gain), scored the same way.

Why (issue 19 §4): the turn-skid model's validation said it was worse than the calibration (its
tails are 200 poses) where the 1,000-pose test drives said far better.

Usage: .venv/bin/python scripts/horizon_margin.py MODEL DATASET OUT.md [LENGTH ...]
(MODEL a shipped model's name or a checkpoint; LENGTH default 100 200 400 1000)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from model.checkpoint import load_checkpoint
from model.correction import correct_poses
from model.dataset import TrajectoryPair, load_dataset
from model.gain import mean_ate
from model.paired import paired_margin
from model.scoring import calibration_of_inputs
from model.shipped import model_path
from model.splits import split_named
from slam.core.geometry import between, compose
from slam.io.outputs import atomic_write_text

REPO = Path(__file__).resolve().parent.parent


def started_true(p: TrajectoryPair, lo: int, hi: int) -> TrajectoryPair:
    """Poses lo..hi-1 of a pair, its SLAM estimate moved rigidly to start at the true pose."""
    q = p.part(lo, hi, f"{p.name}[{lo}:{hi}]")
    slam = compose(np.repeat(q.ground_truth[:1], len(q.slam), axis=0), between(q.slam[:1], q.slam))
    return TrajectoryPair(q.name, q.stamps, slam, q.ground_truth, q.params, q.context)


def drive_scores(trained, calibration, p: TrajectoryPair, length: int) -> tuple[float, float, float] | None:
    """The mean over p's segments of `length` poses of (SLAM, calibration, network) mean ATE."""
    start = trained.first_corrected
    rows = []
    for lo in range(0, len(p.slam) - length + 1, length):
        q = started_true(p, lo, lo + length)
        rows.append([mean_ate(q.slam, q.ground_truth, start), mean_ate(calibration(q), q.ground_truth, start),
                     mean_ate(correct_poses(trained, q.slam), q.ground_truth, start)])
    return tuple(np.mean(rows, axis=0)) if rows else None


def row(label: str, trained, calibration, pairs: list[TrajectoryPair], length: int) -> dict:
    scores = [s for p in pairs if (s := drive_scores(trained, calibration, p, length)) is not None]
    slam, cal, net = (np.array(c) for c in zip(*scores, strict=True))
    margin = paired_margin(net, cal)
    lo, hi = margin["ci95_m"]
    return {"set": label, "poses a segment": length, "drives": len(scores), "SLAM (m)": f"{slam.mean():.3f}",
            "calibration (m)": f"{cal.mean():.3f}", "network (m)": f"{net.mean():.3f}",
            "network minus calibration (mm)": f"{1000 * margin['mean_m']:+.1f} [{1000 * lo:+.1f}, {1000 * hi:+.1f}]",
            "better on": f"{margin['better']} of {margin['trajectories']}"}


def main(model: str, dataset: Path, out: Path, lengths: list[int]) -> None:
    trained = load_checkpoint(model_path(model))
    calibration = calibration_of_inputs(trained)
    if calibration is None:
        raise SystemExit(f"{model}: its JSON names no training data, so the calibration of its inputs is unknown")
    meta = trained.metadata
    own = load_dataset(REPO / meta["training_data"]["folder"])
    _, validation, _ = split_named(own, meta["scores"]["test"], trained.settings.window)
    tail = min(len(p.slam) for p in validation)
    rows = [row(f"its validation tails ({meta['training_data']['folder']})", trained, calibration, validation, tail)]
    pairs = load_dataset(dataset)
    rows += [row(str(dataset), trained, calibration, pairs, n) for n in lengths]
    head = list(rows[0])
    lines = [f"**{model}: what the network adds to the calibration of its inputs by horizon** (made by "
             f"`.venv/bin/python scripts/horizon_margin.py {model} {dataset} {out} {' '.join(map(str, lengths))}`). "
             "Each drive cut into consecutive segments of that many poses, each started at its true pose; per drive "
             "the mean over its segments; the margin's bootstrap 95 % interval over drives (seed 0).", "",
             "| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    lines += ["| " + " | ".join(str(r[k]) for k in head) + " |" for r in rows]
    atomic_write_text(out, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    if len(sys.argv) < 4:
        raise SystemExit(__doc__)
    main(sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3]), [int(x) for x in sys.argv[4:]] or [100, 200, 400, 1000])
