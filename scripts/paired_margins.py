"""Each network's paired margin over the calibration of its inputs (model.paired), for experiments
made before `experiment` reported it: read from the experiment's own Table III (the mean ATE of every
method on every test trajectory, results.json), written beside it as paired.md and paired.csv. A
method whose inputs' calibration is not a column of that table is listed with no margin.

Usage: .venv/bin/python scripts/paired_margins.py EXPERIMENT_DIR [EXPERIMENT_DIR ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def margins(experiment: Path) -> list[dict]:
    from model.experiment import CALIBRATION, method_label, write_table
    from model.paired import margin_row, paired_margin, same_inputs

    results = json.loads((experiment / "results.json").read_text())
    table3 = results["table3"]
    rows = []
    for method in results["methods"]:
        if method.startswith("calibration"):
            continue
        reference = same_inputs(method)
        name, against = method_label(method), CALIBRATION if reference == "calibration" else method_label(reference)
        if against not in table3[0]:
            rows.append({"network": name, "minus": f"{against}: not in this table", "trajectories": len(table3)})
            continue
        network = "the LSTM" if "LSTM" in name else f"the {name}"
        margin = paired_margin([r[name] for r in table3], [r[against] for r in table3], name=network)
        rows.append(margin_row(name, against, margin))
    keys = ["network", "minus", "trajectories", "mean (mm)", "95 % interval (mm)", "better on", "verdict"]
    rows = [{k: r.get(k, "") for k in keys} for r in rows]
    write_table(
        experiment / "paired",
        rows,
        f"What each method adds to the calibration of its inputs on the {len(table3)} "
        f"test trajectories of Table III (split: {results['split']}): mean ATE minus the calibration's, per "
        "trajectory (below 0: better), bootstrap 95 % interval (seed 0; made by scripts/paired_margins.py from "
        "results.json)",
    )
    return rows


if __name__ == "__main__":
    for folder in sys.argv[1:]:
        for row in margins(Path(folder)):
            print(folder, row)
