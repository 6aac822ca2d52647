"""Two self-calibration tables of the same drives, side by side (issue 19 §2): per robot and pooled over
the miscalibrated robots, the paired difference of the self-calibrated SLAM's ATE (A minus B: its mean,
bootstrap 95 % interval, on how many A is better; model.paired) and each table's distance and turn scale
errors against the simulator's truth (mean signed and mean absolute, by drive kind). Made for the surface
offsets (A: the table as run does it, B: its `--no-surface` ablation); printed as markdown.

Usage: .venv/bin/python scripts/self_calibration_compare.py A_DIR B_DIR [--names A B]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from self_calibration_table import SELF, one_line_errors  # noqa: E402


def table_rows(folder: Path) -> list[dict]:
    """A self-calibration table's per-trajectory rows (table.csv's first block)."""
    path = folder / "table.csv"
    if not path.is_file():
        raise SystemExit(f"{folder}: no table.csv (expected a folder made by scripts/self_calibration_table.py)")
    return list(csv.DictReader(path.read_text().split("\n\n")[0].strip().splitlines()))


def margin_cell(a: np.ndarray, b: np.ndarray) -> str:
    from model.paired import paired_margin

    m = paired_margin(a, b)
    lo, hi = m["ci95_m"]
    return f"{1000 * m['mean_m']:+.1f} [{1000 * lo:+.1f}, {1000 * hi:+.1f}], better on {m['better']} of {m['trajectories']}"


def scale_errors(rows: list[dict], key: str) -> str:
    """The scale's error against the truth over `rows` (percent): mean signed / mean absolute."""
    e = 100 * np.array([float(r[key]) - float(r[f"true {key}"]) for r in rows])
    return f"{e.mean():+.2f} / {np.abs(e).mean():.2f} %"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--names", nargs=2, default=("with surface offsets", "without"), metavar=("A", "B"))
    args = ap.parse_args(argv)
    a, b = table_rows(args.a), table_rows(args.b)
    if [(r["trajectory"], r["SLAM"]) for r in a] != [(r["trajectory"], r["SLAM"]) for r in b]:
        raise SystemExit(f"{args.a} and {args.b} are not the same drives (their trajectories or SLAM differ)")
    na, nb = args.names
    print(f"**{na} (A, `{args.a}`) against {nb} (B, `{args.b}`), the same drives**\n")
    print("| robot | drives | SLAM (m) | A (m) | B (m) | A - B (mm), 95 % interval | distance scale error A | B | "
          "turn scale error A | B |\n|---|---|---|---|---|---|---|---|---|---|")
    groups = {robot: [i for i, r in enumerate(a) if r["robot"] == robot] for robot in dict.fromkeys(r["robot"] for r in a)}
    off = [i for i, r in enumerate(a) if r["true distance scale"] != "1.0" or r["true turn scale"] != "1.0"]
    groups["miscalibrated robots, all drives"] = off
    groups["miscalibrated robots, random drives"] = [i for i in off if "-random-" in a[i]["trajectory"]]
    groups["miscalibrated robots, loops"] = [i for i in off if "-loop-" in a[i]["trajectory"]]
    for name, rows in groups.items():
        ra, rb = [a[i] for i in rows], [b[i] for i in rows]
        ate_a, ate_b = (np.array([float(r[SELF]) for r in rr]) for rr in (ra, rb))
        slam = np.mean([float(r["SLAM"]) for r in ra])
        print(f"| {name} | {len(rows)} | {slam:.3f} | {ate_a.mean():.3f} | {ate_b.mean():.3f} | {margin_cell(ate_a, ate_b)} | "
              f"{scale_errors(ra, 'distance scale')} | {scale_errors(rb, 'distance scale')} | "
              f"{scale_errors(ra, 'turn scale')} | {scale_errors(rb, 'turn scale')} |")
    print("\nScale errors: the estimate minus the simulator's true scale, mean signed / mean absolute, whether the "
          "calibration was applied or not.")


if __name__ == "__main__":
    one_line_errors(main, "self_calibration_compare.py")
