"""Copies an experiment's stacked LSTM into model/shipped/NAME.pt with its metadata beside it: the
checkpoint's JSON (window, normalisation, gain, history) plus the dataset it came from (its
dataset.json: generator, world, seeds) and the experiment's Table IV scores.

Usage: .venv/bin/python scripts/ship_model.py EXPERIMENT_DIR DATASET_DIR NAME [METHOD] [--made-by CMD] [--caveat TEXT]
(METHOD: which of the experiment's checkpoints, e.g. stacked-calibrated; default "best": of the
stacked LSTMs it saved, the one with the lowest mean ATE on the validation trajectories, never the
test ones.) --made-by CMD: the command recorded as the one that makes it (default
scripts/train_shipped.sh's); --caveat TEXT: a sentence every correction of its robot's runs says.

       .venv/bin/python scripts/ship_model.py --record-robot NAME
re-records model/shipped/NAME.json's "robot" (model.robot.model_robot: the worlds, preset, odometry,
camera and SLAM error range of the training trajectories it names, read from the dataset it names),
every other key as it was: how the models shipped before models recorded their robot got theirs.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from model.checkpoint import CHECKPOINT
from slam.io.outputs import atomic_output_file, atomic_write_text

SHIPPED = Path(__file__).resolve().parent.parent / "model" / "shipped"


REPO = SHIPPED.parent.parent
TRAIN_SHIPPED = "bash scripts/train_shipped.sh TUM_GROUND_TRUTH_FOLDER"  # what makes paper-room and pioneer


def best_on_validation(experiment: Path, results: dict) -> str:
    from model.experiment import method_label

    validation = next(r for r in results["table4"] if r["set"] == "validation")
    saved = [m for m in results["methods"] if (experiment / f"{m}.pt").exists()]
    if not saved:
        raise SystemExit(f"{experiment}: no stacked LSTM checkpoint to ship")
    return min(saved, key=lambda m: validation[method_label(m)])


def main(experiment: Path, dataset: Path, name: str, method: str = "best",
         made_by: str = TRAIN_SHIPPED, caveat: str | None = None) -> None:
    results = json.loads((experiment / "results.json").read_text())
    if method == "best":
        method = best_on_validation(experiment, results)
    meta = json.loads((experiment / f"{method}.json").read_text())
    data = json.loads((dataset / "dataset.json").read_text())
    meta["shipped_as"] = name
    meta["made_by"] = made_by
    if caveat:  # said with every correction of its robot's runs (model.robot.robot_note)
        meta["caveat"] = caveat
    folder = dataset.resolve()
    where = folder.relative_to(REPO) if folder.is_relative_to(REPO) else dataset
    meta["training_data"] = {"folder": str(where), **{k: v for k, v in data.items() if k != "trajectories"},
                             "trajectories": [t["name"] for t in data["trajectories"]],
                             "seeds": [t["params"].get("simulation", {}).get("seed") for t in data["trajectories"]]}
    meta["experiment_method"] = method
    meta["scores"] = {"split": results["split"], **{k: results[k] for k in ("train", "validation", "test") if k in results},
                      "table4_mean_ate_m": results["table4"], "table3_mean_ate_m": results["table3"]}
    meta["robot"] = training_robot(meta, dataset)  # from the training trajectories the scores name
    size = (experiment / f"{method}.pt").stat().st_size
    if size > 10 * 2**20:
        raise SystemExit(f"{experiment / f'{method}.pt'}: {size / 2**20:.1f} MiB, over the 10 MiB a shipped model may take")
    with atomic_output_file(SHIPPED / f"{name}.pt", CHECKPOINT, [experiment]) as partial:
        shutil.copyfile(experiment / f"{method}.pt", partial)
    atomic_write_text(SHIPPED / f"{name}.json", json.dumps(meta, indent=1) + "\n")
    by_gain = meta["val_mean_ate_by_gain"]
    print(f"shipped {name} ({method}): {size / 2**20:.1f} MiB, gain {meta['settings']['gain']}, "
          f"validation mean ATE at gain 0 / 1: {by_gain['0.0']:.3f} / {by_gain['1.0']:.3f} m")


def training_robot(meta: dict, dataset: Path) -> dict:
    """model.robot.model_robot of the model's training trajectories (its scores' "train" names) in `dataset`."""
    from model.dataset import load_dataset
    from model.robot import model_robot
    from model.splits import training_pairs

    train = set(meta["scores"]["train"])
    pairs = training_pairs(load_dataset(dataset), train)
    if len(pairs) != len(train):
        raise SystemExit(f"{dataset}: holds {len(pairs)} of the model's {len(train)} training trajectories")
    return {**model_robot(pairs), "recorded_by": "scripts/ship_model.py"}


def record_robot(name: str) -> None:
    path = SHIPPED / f"{name}.json"
    meta = json.loads(path.read_text())
    meta["robot"] = training_robot(meta, REPO / meta["training_data"]["folder"])
    atomic_write_text(path, json.dumps(meta, indent=1) + "\n")
    print(f"{path}: robot recorded: {json.dumps(meta['robot'])}")


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog="scripts/ship_model.py", description=__doc__.split("\n\n")[0])
    p.add_argument("experiment", type=Path)
    p.add_argument("dataset", type=Path)
    p.add_argument("name")
    p.add_argument("method", nargs="?", default="best")
    p.add_argument("--made-by", default=TRAIN_SHIPPED, help="the command recorded as the one that makes it")
    p.add_argument("--caveat", help="a sentence said with every correction of its own robot's runs")
    return p.parse_args(argv)


if __name__ == "__main__":
    if sys.argv[1] == "--record-robot":
        record_robot(sys.argv[2])
    else:
        args = parse(sys.argv[1:])
        main(args.experiment, args.dataset, args.name, args.method, args.made_by, args.caveat)
