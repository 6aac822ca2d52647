"""Two `slamscope score` tables of the same drives side by side: A's and B's columns per drive, and
the paired margin (model.paired: mean of the per-drive difference, bootstrap 95 % interval, on how
many the first is better) of each pair of columns asked for. Made for the turn-skid model (issue 19
§4): A scores it on plain SLAM, B on the self-calibrated SLAM of the same drives (`slamscope dataset
--self-calibrate --plain-out`), so that the network can be set beside self-calibration.

Usage: .venv/bin/python scripts/score_side_by_side.py A_DIR B_DIR OUT.md --pair "A:COLUMN" "B:COLUMN" [--pair ...]
(e.g. --pair "A:paper-room-turn-skid (gain 1)" "B:SLAM input": the network on plain SLAM minus the
self-calibrated SLAM)
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

from model.paired import margin_row, paired_margin
from slam.io.outputs import atomic_write_text


def score_rows(folder: Path) -> dict[str, dict]:
    path = folder / "scores.csv"
    if not path.is_file():
        raise SystemExit(f"{folder}: no scores.csv (expected a folder made by slamscope score)")
    rows = list(csv.DictReader(path.open()))  # one table (model.experiment.write_table)
    return {r["trajectory"]: r for r in rows if r["trajectory"] != "mean"}


def said(margin: dict) -> str:
    """The margin in words, first minus second (model.paired.verdict's says "the calibration of its inputs")."""
    lo, hi = margin["ci95_m"]
    if lo <= 0 <= hi:
        return "nothing measurable between them"
    return f"the first is {'better' if hi < 0 else 'worse'} beyond the interval"


def main(a: Path, b: Path, out: Path, pairs: list[tuple[str, str]]) -> None:
    tables = {"A": score_rows(a), "B": score_rows(b)}
    if set(tables["A"]) != set(tables["B"]):
        raise SystemExit(f"{a} and {b} score different drives")
    names = list(tables["A"])  # the order of A's table: the same bootstrap draws as `score`'s

    def column(spec: str) -> list[float]:
        side, _, name = spec.partition(":")
        if side not in tables or name not in tables[side][names[0]]:
            raise SystemExit(f"--pair {spec!r}: expected A:COLUMN or B:COLUMN, a column of {a if side == 'A' else b}")
        return [float(tables[side][n][name]) for n in names]

    rows = [{**margin_row(first, second, m := paired_margin(column(first), column(second))), "verdict": said(m)}
            for first, second in pairs]
    keys = list(rows[0])
    means = {spec: sum(column(spec)) / len(names) for pair in pairs for spec in pair}
    lines = [f"**{len(names)} drives: A = {a}, B = {b}** (made by `.venv/bin/python scripts/score_side_by_side.py "
             f"{a} {b} {out} " + " ".join(f'--pair "{x}" "{y}"' for x, y in pairs) + "`)", "",
             "| column | mean ATE (m) |", "| --- | --- |", *(f"| {k} | {v:.3f} |" for k, v in means.items()), "",
             "| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys),
             *("| " + " | ".join(str(r[k]) for k in keys) + " |" for r in rows)]
    atomic_write_text(out, "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    p = argparse.ArgumentParser(prog="scripts/score_side_by_side.py", description=__doc__.split("\n\n")[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("out", type=Path)
    p.add_argument("--pair", nargs=2, action="append", required=True, metavar=("FIRST", "SECOND"))
    args = p.parse_args()
    main(args.a, args.b, args.out, [tuple(x) for x in args.pair])
