"""Issue 19 §4's curves: per test trajectory of a regime's `slamscope experiment` folder (its
results.json, Table III), the mean ATE of SLAM, of the calibration of the network's inputs and of the
network itself, so that whether a network beats least squares is seen trajectory by trajectory.

Usage: .venv/bin/python scripts/regime_figure.py RESULTS_DIR [RESULTS_DIR ...]   (writes RESULTS_DIR/regime.png)
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

# (column of Table III, label, colour): SLAM, then each network beside the calibration of its inputs.
CURVES = (("SLAM input", "SLAM", "#d62728"),
          ("linear motion calibration + odometry", "linear calibration + odometry", "#2ca02c"),
          ("Stacked LSTM (stream, on the calibration) + odometry", "stacked LSTM, stream + odometry", "#1f77b4"),
          ("linear motion calibration", "linear calibration (poses only)", "#98df8a"),
          ("Stacked LSTM", "stacked LSTM, windowed (poses only)", "#aec7e8"))


def figure(folder: Path) -> Path:
    results = json.loads((folder / "results.json").read_text())
    rows = results["table3"]
    names = [r["trajectory"].replace("paper-room-", "") for r in rows]
    fig, ax = plt.subplots(figsize=(11, 4.5))
    for column, label, colour in CURVES:
        if column in rows[0]:
            ax.plot(range(len(rows)), [r[column] for r in rows], "o-", label=label, color=colour, lw=1.5, ms=5)
    ax.set_xticks(range(len(rows)), names, rotation=40, ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("mean ATE (m), log scale")
    verdicts = "\n".join(f"{name} minus its calibration {1000 * p['mean_m']:+.1f} mm "
                         f"[{1000 * p['ci95_m'][0]:+.1f}, {1000 * p['ci95_m'][1]:+.1f}], "
                         f"better on {p['better']} of {p['trajectories']}"
                         for name, p in results.get("paired", {}).items())
    ax.set_title(f"{folder.name}: the {len(rows)} test trajectories" + (f"\n{verdicts}" if verdicts else ""), fontsize=8)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = folder / "regime.png"
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        print(f"wrote {figure(Path(arg))}")
