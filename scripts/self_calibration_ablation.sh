#!/usr/bin/env bash
# Issue 19 §2's dev ablation of the self-calibration: the landmark kernel (none: the paper preset's own,
# huber, cauchy) x the significance test (always applied, or at 99 %), on the dev seeds 10000-10403
# (4 trajectories a robot), at render step 3 (the datasets' default) and 1 (the full render). The
# front-ends are cached per render step, so each variant after the first only solves. Writes
# OUT/render-step-K/VARIANT/ (table.md, table.csv, command.txt) and OUT/summary.md. Made before the tolerance and
# the surface offsets: it leaves the surface offsets out (--no-surface), as they were then.
# Usage: bash scripts/self_calibration_ablation.sh WORK_DIR [OUT_DIR]   (default OUT model/results/self-calibration-dev)
set -euo pipefail
cd "$(dirname "$0")/.."
work=${1:?usage: bash scripts/self_calibration_ablation.sh WORK_DIR [OUT_DIR]}
out=${2:-model/results/self-calibration-dev}
python=${PYTHON:-.venv/bin/python}
variants=("none-always:--kernel none --significance 0" "none-guard:--kernel none"
          "huber-always:--kernel huber --significance 0" "huber-guard:--kernel huber"
          "cauchy-always:--kernel cauchy --significance 0" "cauchy-guard:")
for step in 3 1; do
  for v in "${variants[@]}"; do
    name=${v%%:*}
    read -r -a flags <<< "${v#*:}"
    echo "== render step $step, $name" >&2
    OMP_NUM_THREADS=1 "$python" scripts/self_calibration_table.py "$work/render-step-$step/$name" \
      "$out/render-step-$step/$name" --seed 10000 --count 4 --workers 2 --render-step "$step" \
      --cache-dir "$work/cache-$step" --no-surface "${flags[@]}" > /dev/null
  done
done
"$python" - "$out" <<'PY'
import csv, sys
from pathlib import Path

out = Path(sys.argv[1])
lines = ["**Self-calibration's dev ablation** (seeds 10000-10403, 4 trajectories a robot; made by "
         "`bash scripts/self_calibration_ablation.sh WORK`): mean ATE of self-calibrated SLAM / SLAM's, per robot, "
         "and on how many drives it is worse than SLAM. `none` is the paper preset's own landmark factors (no "
         "kernel), `always` applies the calibration whatever its test says, `guard` only above chi-square(2) at 99 %.",
         ""]
for step in ("3", "1"):
    rows = []
    for variant in ("none-always", "none-guard", "huber-always", "huber-guard", "cauchy-always", "cauchy-guard"):
        summary = list(csv.DictReader((out / f"render-step-{step}" / variant / "table.csv").read_text()
                                      .split("\n\n")[1].strip().splitlines()))
        rows.append((variant, summary))
    robots = [r["robot"] for r in rows[0][1]]
    lines += [f"Render step {step}:", "", "| variant | " + " | ".join(robots) + " |", "|---" * (len(robots) + 1) + "|"]
    for variant, summary in rows:
        cells = [f"{float(r['self-calibrated SLAM / SLAM']):.2f} x ({r['self-calibrated SLAM: worse than SLAM']} worse)"
                 for r in summary]
        lines.append(f"| {variant} | " + " | ".join(cells) + " |")
    lines.append("")
(out / "summary.md").write_text("\n".join(lines))
print((out / "summary.md").read_text())
PY
