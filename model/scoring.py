"""`slamscope score`: trained models on trajectories none of them saw (another world, new seeds,
another system): each trajectory's mean ATE for the SLAM input, each model (with the run's context
where it reads some) and the calibration of the model's inputs, and what each model adds to that
calibration (model.paired). A model is refused for trajectories of another robot than it learned
(model.robot), unless forced."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from model.calibration import correct_calibration, train_calibration
from model.checkpoint import load_checkpoint
from model.correction import correct_poses
from model.dataset import TrajectoryPair, load_dataset
from model.experiment import write_table
from model.gain import mean_ate
from model.paired import margin_row, paired_margin
from model.robot import pair_robot, robot_check
from model.settings import Trained
from model.splits import training_pairs
from slam.core.errors import warn
from slam.io.outputs import OutputKind, atomic_directory, check_output, register_output

SCORES = register_output(OutputKind("scores", "a score table", ("scores.md", "scores.csv")))
REPO = Path(__file__).resolve().parent.parent
UNKNOWN = "another system's output, whose robot is unknown"


@dataclass
class Scores:
    """What score_models found: a row per trajectory (and the mean), each model's paired margin over
    the calibration of its inputs (model.paired.margin_row; none where that calibration is not
    known), and the robot checks' lines."""

    rows: list[dict]
    paired: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def score_models(pairs: list[TrajectoryPair], checkpoints: dict[str, Path], out: Path,
                 inputs: list[Path | str | None] | None = None, force: bool = False, seed: int = 0) -> Scores:
    """Mean ATE per trajectory of the SLAM input, of each model's correction (the gain fitted on its
    validation set, and all of it) and of the calibration of the model's inputs, as Markdown and CSV
    in `out` (scores, and paired: the margins, bootstrap `seed`)."""
    loaded = {name: load_checkpoint(path) for name, path in checkpoints.items()}
    notes = [n for name, t in loaded.items() if (n := _robot_notes(name, t, pairs, force))]
    seen = _trained_on(loaded, checkpoints, pairs)
    start = max(t.settings.window for t in loaded.values()) - 1  # as experiment's tables: from the window's end
    calibrations = {name: calibration_of_inputs(t) for name, t in loaded.items()}
    rows = []
    for p in pairs:
        row = {"trajectory": p.name, "SLAM input": mean_ate(p.slam, p.ground_truth, start)}
        for name, t in loaded.items():
            context = p.context if t.settings.context else None
            row[f"{name} (gain {t.settings.gain:g})"] = mean_ate(correct_poses(t, p.slam, context), p.ground_truth, start)
            if t.settings.gain != 1.0:
                row[f"{name} (gain 1)"] = mean_ate(correct_poses(t, p.slam, context, gain=1.0), p.ground_truth, start)
            if calibrations[name] is not None:
                row[f"{name}: calibration of its inputs"] = mean_ate(calibrations[name](p), p.ground_truth, start)
        rows.append(row)
    paired = []
    for name, t in loaded.items():
        if calibrations[name] is not None:
            column, against = f"{name} (gain {t.settings.gain:g})", f"{name}: calibration of its inputs"
            network = "the LSTM" if t.settings.architecture in ("stacked", "vanilla", "bidirectional") else name
            margin = paired_margin([r[column] for r in rows], [r[against] for r in rows], seed, name=network)
            paired.append(margin_row(column, against, margin))
    rows.append({"trajectory": "mean", **{k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "trajectory"}})
    with atomic_directory(out, SCORES, [*(inputs or []), *checkpoints.values()]) as tmp:
        write_table(tmp / "scores", rows, "Mean ATE (m) per trajectory: each model with the gain fitted on its own "
                    "validation set, and with all of its correction (gain 1), beside the calibration of its inputs"
                    + "".join(f"\n\n{w}" for w in seen))
        if paired:
            write_table(tmp / "paired", paired, f"What each model adds to the calibration of its inputs on these "
                        f"{len(pairs)} trajectories: mean ATE minus the calibration's, per trajectory (below 0: better), "
                        f"bootstrap 95 % interval (seed {seed})")
    return Scores(rows, paired, notes)


def score_dataset(dataset: Path, checkpoints: dict[str, Path], out: Path, force: bool = False) -> Scores:
    """`slamscope score`: score_models on a dataset folder, `out` checked before anything is loaded."""
    check_output(out, SCORES, [dataset, *checkpoints.values()])
    return score_models(load_dataset(dataset), checkpoints, out, [dataset], force)


def _trained_on(loaded: dict[str, Trained], checkpoints: dict[str, Path], pairs: list[TrajectoryPair]) -> list[str]:
    """A warning (said now, and kept in scores.md) for each model that trained or validated on some of
    `pairs` (its JSON lists them by name): its scores on those are not held out."""
    names = {p.name for p in pairs}
    out = []
    for name, t in loaded.items():
        used = {str(n) for key in ("train", "validation") if isinstance(t.metadata.get(key), list)
                for n in t.metadata[key]} & names
        if used:
            shown = ", ".join(sorted(used)[:3]) + (", ..." if len(used) > 3 else "")
            out.append(warn(f"{name} ({checkpoints[name]}) trained or validated on {len(used)} of these {len(names)} "
                            f"trajectories ({shown}; its JSON lists them): its scores on them are not held out"))
    return out


def _robot_notes(name: str, trained: Trained, pairs: list[TrajectoryPair], force: bool) -> str | None:
    """model.robot.robot_check of the model on every trajectory (the first that differs refuses it),
    the lines it has to say given once, with how many trajectories they concern."""
    notes = [n for p in pairs if (n := robot_check(name, trained.metadata, pair_robot(p), f"trajectory {p.name}",
                                                   UNKNOWN, force))]
    if not notes:
        return None
    return notes[0] + (f" (and alike for {len(notes) - 1} more of the {len(pairs)} trajectories)" if len(notes) > 1 else "")


def calibration_of_inputs(trained: Trained):
    """The linear motion calibration of a model's inputs fitted on its own training trajectories, as a
    correction of a pair: on a calibration base, the model's base itself (gain 0); otherwise fitted on
    the training trajectories its JSON names in a dataset it names (a shipped model's), else None."""
    s = trained.settings
    if s.base == "calibration":
        return lambda p: correct_poses(trained, p.slam, p.context if s.context else None, gain=0.0)
    meta = trained.metadata
    folder = meta.get("training_data", {}).get("folder")
    names = set(meta.get("scores", {}).get("train") or meta.get("train") or [])
    if not folder or not names or not (REPO / folder / "dataset.json").is_file():
        return None
    fitted = train_calibration(training_pairs(load_dataset(REPO / folder), names), tuple(s.context))
    return lambda p: correct_calibration(fitted, p.slam, p.context)
