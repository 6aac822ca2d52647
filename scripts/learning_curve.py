"""Issue 9's table (e): held-out mean ATE against the number of training trajectories, from
`slamscope experiment ... --train-count N` runs (same split seed, so the same validation and test
trajectories), as Markdown and CSV.

Usage: .venv/bin/python scripts/learning_curve.py OUT EXPERIMENT_DIR [EXPERIMENT_DIR ...]

The experiments are made by (one per N; the command is in each results.json's folder name only):
    slamscope experiment model/data/paper-preset-v1 --methods stacked-stream:5 --patience 50 \\
        --train-count N --out DIR
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

from model.experiment import EXPERIMENT
from slam.io.outputs import atomic_directory


def rows_of(folders: list[Path]) -> list[dict]:
    rows = []
    for folder in folders:
        results = json.loads((folder / "results.json").read_text())
        by_set = {r["set"]: r for r in results["table4"]}
        row = {"training trajectories": len(results["train"]), "test trajectories": len(results["test"])}
        for column, value in by_set["test"].items():
            if column != "set":
                row[f"test: {column}"] = value
        for column, value in by_set["validation"].items():
            if column not in ("set", "SLAM input"):
                row[f"validation: {column}"] = value
        for method, info in results["methods"].items():
            meta = info["meta"]
            row[f"{method}: epochs, minutes"] = f"{meta.get('epochs_run')}, {meta.get('seconds', 0) / 60:.1f}"
        rows.append(row)
    return sorted(rows, key=lambda r: r["training trajectories"])


def main(out: Path, folders: list[Path]) -> None:
    rows = rows_of(folders)
    keys = list(rows[0])
    with atomic_directory(out, EXPERIMENT, folders) as tmp:
        with open(tmp / "learning-curve.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, keys)
            writer.writeheader()
            writer.writerows(rows)
        fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)  # noqa: E731
        lines = ["**Table (e): mean ATE (m) against the number of training trajectories (split by whole trajectories, "
                 "seed 0: the same 11 validation and 11 test trajectories in every row)**", "",
                 "| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
        lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
        (tmp / "learning-curve.md").write_text("\n".join(lines) + "\n")
        (tmp / "results.json").write_text(json.dumps({"rows": rows, "from": [str(f) for f in folders]}, indent=1) + "\n")
    print((out / "learning-curve.md").read_text())


if __name__ == "__main__":
    if len(sys.argv) < 3:
        raise SystemExit(__doc__)
    main(Path(sys.argv[1]), [Path(a) for a in sys.argv[2:]])
