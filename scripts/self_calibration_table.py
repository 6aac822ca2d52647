"""Issue 19 §2's table: SLAM's self-calibration of the wheels (slam.backend.calibration, `run
--self-calibrate`) on 5 robots (wheel errors) x 8 new trajectories each, beside plain SLAM, the
shipped paper-room model's correction of the plain SLAM (forced onto the robots it did not learn:
the point is what it does there), the calibration of its inputs (model.scoring's "calibration of
its inputs": the shipped model's motion-calibration base, gain 0) and the shipped model applied on
top of the self-calibrated SLAM. Each trajectory is simulated and its front-end run once; the
self-calibrated and the plain SLAM are two back-end solves of that front-end (`slamscope dataset
--self-calibrate --plain-out`); beside them, the plain SLAM of the odometry corrected by the wheels'
true scales (the reference: what their exact calibration gives; a third solve of the same drives, made
again from the seeds, in WORK_DIR/robotK-true). Mean ATE from the shipped model's window end (pose 29), as
`slamscope score`. Nothing is tuned: the goals are checked and stated as they come out.

Usage: .venv/bin/python scripts/self_calibration_table.py WORK_DIR OUT_DIR [--frames 900] [--count 8]
(e.g. /tmp/selfcal model/results/self-calibration; WORK_DIR keeps the datasets, robot by robot: a
second call scores those already made instead of simulating them again)
"""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
# (name, wheelbase error, wheel radius error): the paper preset's own wheels (slam.presets.PAPER_ODOMETRY) and four others.
ROBOTS = (("paper wheels +10 %/+5 %", 0.10, 0.05), ("+5 %/+2 %", 0.05, 0.02), ("signs flipped -10 %/-5 %", -0.10, -0.05),
          ("no wheel error 0/0", 0.0, 0.0), ("+10 %/-5 %", 0.10, -0.05))
# Seeds SEED + 100 k + j for robot k's trajectory j: none used elsewhere (the shipped model's 1000-1071, pioneer's
# 2000-2023, office's 3000-3007, the new seeds 5000-5011 and 6000-6023, the demo drive 7007, the regimes' 9200-9371).
SEED = 16100  # the held-out table's at 900 frames (17100 at 1,800); the earlier ones' are SEEN_SEEDS
# The self-calibration's kernel and test were chosen on seeds 10000 + 100 k + j (j < 4), its test's tolerance on
# 12000 (8 a robot) and 13000 (16 a robot), its surface offsets on 13000 (8 a robot).
DEV_SEEDS = {10000, 12000, 13000}
SEEN_SEEDS = {
    8000: "these seeds were the held-out table's before the tolerance, and were looked into for it: seen, not held out.",
    **dict.fromkeys((14000, 15000), "these seeds were the held-out tables' before the surface offsets, and their random "
                    "drives' low distance scales led to trying them: seen, not held out."),
}
SLAM, SELF = "SLAM", "self-calibrated SLAM"
# The plain SLAM of the odometry corrected by the simulator's own wheel scales: what the wheels' exact calibration gives,
# the reference for self-calibration and any other (read from the simulator's truth: never a result). One drive's
# estimated scales can do better, by taking up part of its random error too.
TRUE = "SLAM with the true wheel calibration"
LSTM, CALIBRATION = "shipped LSTM on SLAM", "trained calibration on SLAM"
LSTM_SELF, CALIBRATION_SELF = "shipped LSTM on self-calibrated SLAM", "trained calibration on self-calibrated SLAM"
METHODS = (SLAM, SELF, TRUE, LSTM, CALIBRATION, LSTM_SELF, CALIBRATION_SELF)


def make_datasets(work: Path, k: int, frames: int, count: int, workers: int = 1, seed: int = 8000,
                  calibration: dict | None = None, cache_dir: Path | None = None,
                  render_step: int | None = None) -> tuple[Path, Path, float | None]:
    """Robot k's self-calibrated and plain datasets in `work` (made unless there), and the seconds that took (None: unknown)."""
    from model.dataset import build_dataset

    name, wheelbase, radius = ROBOTS[k]
    selfcal, plain, took = work / f"robot{k}-self", work / f"robot{k}-plain", work / f"robot{k}-minutes.txt"
    if (selfcal / "dataset.json").is_file() and (plain / "dataset.json").is_file():
        return selfcal, plain, float(took.read_text()) * 60 if took.is_file() else None
    print(f"robot {k} ({name}): {count} trajectories of {frames} frames, seeds {seed + 100 * k}-{seed + 100 * k + count - 1}",
          flush=True)
    began = time.perf_counter()
    build_dataset(selfcal, "paper-room", count, frames, seed + 100 * k, trajectory="mixed", workers=workers,
                  odometry_errors=(wheelbase, radius), preset="paper", self_calibrate=True, plain_out=plain,
                  calibration=calibration, cache_dir=cache_dir, render_step=render_step)
    seconds = time.perf_counter() - began
    took.write_text(f"{seconds / 60:.1f}\n")  # for command.txt when a later call scores them again
    return selfcal, plain, seconds


def make_true_calibration(work: Path, k: int, frames: int, count: int, workers: int = 1, seed: int = 8000,
                          cache_dir: Path | None = None, render_step: int | None = None) -> tuple[Path, float | None]:
    """Robot k's trajectories (as make_datasets makes them) solved plainly from the odometry corrected by the
    wheels' true scales (build_dataset's true_calibration), in `work` (made unless there), and the seconds that took."""
    from model.dataset import build_dataset

    _, wheelbase, radius = ROBOTS[k]
    true, took = work / f"robot{k}-true", work / f"robot{k}-true-minutes.txt"
    if (true / "dataset.json").is_file():
        return true, float(took.read_text()) * 60 if took.is_file() else None
    print(f"robot {k}: the true wheel calibration's SLAM of the same {count} trajectories", flush=True)
    began = time.perf_counter()
    build_dataset(true, "paper-room", count, frames, seed + 100 * k, trajectory="mixed", workers=workers,
                  odometry_errors=(wheelbase, radius), preset="paper", true_calibration=True, cache_dir=cache_dir,
                  render_step=render_step)
    seconds = time.perf_counter() - began
    took.write_text(f"{seconds / 60:.1f}\n")
    return true, seconds


def score_robot(k: int, selfcal: list, plain: list, true: list, shipped, calibration) -> list[dict]:
    """A row per trajectory of robot k: each method's mean ATE, and the scales the self-calibration found
    beside the true ones (slam.sim.odometry.true_calibration: the inverse of its wheel_scales)."""
    from model.correction import correct_poses
    from model.gain import mean_ate
    from slam.sim.odometry import true_calibration

    _, wheelbase, radius = ROBOTS[k]
    exact = true_calibration({"wheelbase_error": wheelbase, "wheel_radius_error": radius})
    start = shipped.settings.window - 1
    rows = []
    for s, p, t in zip(selfcal, plain, true, strict=True):
        if {s.name, t.name} != {p.name} or not (np.array_equal(s.ground_truth, p.ground_truth)
                                                 and np.array_equal(t.ground_truth, p.ground_truth)):
            raise SystemExit(f"robot {k}: {s.name}, {p.name} and {t.name} are not the same trajectory")
        ate = {SLAM: p.slam, SELF: s.slam, TRUE: t.slam, LSTM: correct_poses(shipped, p.slam, p.context),
               CALIBRATION: calibration(p), LSTM_SELF: correct_poses(shipped, s.slam, s.context),
               CALIBRATION_SELF: calibration(s)}
        found = s.params["backend"]["calibration_estimate"]
        rows.append({"robot": ROBOTS[k][0], "trajectory": s.name, **{m: mean_ate(ate[m], s.ground_truth, start) for m in METHODS},
                     "distance scale": found["distance_scale"], "true distance scale": round(exact["distance_scale"], 6),
                     "turn scale": found["turn_scale"], "true turn scale": round(exact["turn_scale"], 6),
                     "surface offsets (cm)": ", ".join(f"{label} {100 * v:.1f}" for label, v in
                                                       found.get("surface_offsets", {}).items()) or "not solved for",
                     "test statistic": found["statistic"], "applied": "yes" if found["applied"] else "no (plain SLAM's)"})
    return rows


def summarise(rows: list[dict], seed: int = 0) -> list[dict]:
    """Per robot: each method's mean ATE, its ratio to SLAM's mean, on how many trajectories it is worse
    than SLAM, the self-calibration's largest per-trajectory ratio to SLAM, and the paired margin of
    the shipped LSTM on top of the self-calibrated SLAM over that SLAM alone and over the calibration of
    its inputs on it (model.paired: mean, bootstrap 95 % interval, on how many it is better)."""
    from model.paired import paired_margin

    out = []
    for robot in dict.fromkeys(r["robot"] for r in rows):
        mine = [r for r in rows if r["robot"] == robot]
        slam = np.array([r[SLAM] for r in mine])
        row: dict = {"robot": robot, "trajectories": len(mine)}
        for m in METHODS:
            v = np.array([r[m] for r in mine])
            row[f"{m} (m)"] = float(v.mean())
            if m != SLAM:
                row[f"{m} / SLAM"] = float(v.mean() / slam.mean())
                row[f"{m}: worse than SLAM"] = f"{int((v > slam).sum())} of {len(mine)}"
        row["self-calibrated / SLAM, largest per trajectory"] = float(np.max([r[SELF] / r[SLAM] for r in mine]))
        for against, label in ((SELF, "self-calibrated"), (CALIBRATION_SELF, "trained calibration on self-calibrated")):
            margin = paired_margin([r[LSTM_SELF] for r in mine], [r[against] for r in mine], seed)
            lo, hi = margin["ci95_m"]
            mean, better = f"{1000 * margin['mean_m']:+.1f}", f"better on {margin['better']} of {len(mine)}"
            row[f"LSTM on self-calibrated minus {label} (mm)"] = f"{mean} [{1000 * lo:+.1f}, {1000 * hi:+.1f}], {better}"
        out.append(row)
    return out


def goals(rows: list[dict], miscalibrated: set[str]) -> list[str]:
    """Issue 19's two goals, each met or not, in words: self-calibrated SLAM never worse than SLAM, and at
    most 0.5 x SLAM on the robots whose wheels are miscalibrated (per trajectory, and on the mean)."""
    worse = [r for r in rows if r[SELF] > r[SLAM]]
    lines = ["- Never worse than SLAM: " + (f"met, on all {len(rows)} trajectories." if not worse else
             f"NOT met: worse on {len(worse)} of {len(rows)} trajectories (" + "; ".join(
                 f"{r['trajectory']} ({r['robot']}): {r[SELF]:.3f} m against {r[SLAM]:.3f} m" for r in worse) + ").")]
    for robot in dict.fromkeys(r["robot"] for r in rows if r["robot"] in miscalibrated):
        mine = [r for r in rows if r["robot"] == robot]
        ratios = np.array([r[SELF] / r[SLAM] for r in mine])
        of_means = np.mean([r[SELF] for r in mine]) / np.mean([r[SLAM] for r in mine])
        above = int((ratios > 0.5).sum())
        verdict = "met" if above == 0 else ("met on the mean, not on every trajectory" if of_means <= 0.5 else "NOT met")
        true = np.array([r[TRUE] / r[SLAM] for r in mine])
        lines.append(f"- At most 0.5 x SLAM, {robot}: {verdict} (mean {of_means:.2f} x SLAM; per trajectory "
                     f"{ratios.min():.2f}-{ratios.max():.2f} x, above 0.5 x on {above} of {len(mine)}; the true wheel "
                     f"calibration: mean {np.mean([r[TRUE] for r in mine]) / np.mean([r[SLAM] for r in mine]):.2f} x, "
                     f"above 0.5 x on {int((true > 0.5).sum())} of {len(mine)}).")
    missed = [r for r in rows if r["robot"] in miscalibrated and r[SELF] > 0.5 * r[SLAM]]
    if missed:
        beyond = sum(r[TRUE] > 0.5 * r[SLAM] for r in missed)
        lines.append("- Where self-calibration is above 0.5 x SLAM, the true wheel calibration gives: " + "; ".join(
            f"{r['trajectory']} ({r['robot']}): {r[SELF] / r[SLAM]:.2f} x self-calibrated, {r[TRUE] / r[SLAM]:.2f} x "
            "true" for r in missed) + f". The true calibration is above 0.5 x too on {beyond} of these {len(missed)} "
            "(there no calibration of the wheels meets the goal); on the others the miss is the estimate's.")
    return lines


def markdown(rows: list[dict], summary: list[dict], title: str, notes: list[str]) -> str:
    """table.md: the title, the goals' verdicts and other notes, the per-robot summary, the per-trajectory rows."""
    def table(items: list[dict]) -> list[str]:
        keys = list(items[0])
        fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)  # noqa: E731
        return ["| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys),
                *("| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in items)]

    return "\n".join([f"**{title}**", "", *notes, "", "**Per robot** (mean ATE in metres; ratios of the means)", "",
                      *table(summary), "", "**Per trajectory** (mean ATE in metres)", "", *table(rows)]) + "\n"


def write(out: Path, rows: list[dict], notes: list[str], command: list[str], inputs: list[Path]) -> None:
    """table.md, table.csv (the per-trajectory rows, then the per-robot summary) and command.txt, atomically."""
    import csv

    from slam.io.outputs import OutputKind, atomic_directory, register_output

    kind = register_output(OutputKind("self-calibration", "a self-calibration table", ("table.md", "table.csv")))
    summary = summarise(rows)
    miscalibrated = {name for name, b, r in ROBOTS if b or r}
    title = (f"Self-calibrated SLAM on {len(summary)} robots x {len(rows) // len(summary)} new paper-room trajectories "
             "(preset paper), beside SLAM, the SLAM of the wheels' true calibration (the reference), the shipped "
             "paper-room model (forced onto the robots it did not learn) and the calibration of its inputs")
    with atomic_directory(out, kind, inputs) as tmp:
        (tmp / "table.md").write_text(markdown(rows, summary, title, ["**Goals (issue 19)**", "", *goals(rows, miscalibrated),
                                                                      "", *notes]))
        with open(tmp / "table.csv", "w", newline="") as f:
            w = csv.DictWriter(f, list(rows[0]))
            w.writeheader()
            w.writerows(rows)
            f.write("\n")
            w = csv.DictWriter(f, list(summary[0]))
            w.writeheader()
            w.writerows(summary)
        (tmp / "command.txt").write_text("\n".join(command) + "\n")


def self_calibration_note(chosen: dict) -> str:
    """How the table's self-calibration was made: run's way, or the ablation's settings where `chosen` differs."""
    from slam.backend.calibration import chi_square_threshold
    from slam.backend.factors import BackendSettings

    s = BackendSettings(self_calibrate=True, **chosen)
    kernel = {"none": "no kernel", "huber": "Huber's kernel", "cauchy": "Cauchy's kernel"}[s.calibration_kernel]
    how = ("as `run --self-calibrate` does it" if not chosen
           else f"as an ablation ({', '.join(f'{k} {v}' for k, v in chosen.items())})")
    p = s.calibration_significance
    test = (f"applied only where its test statistic (the squared Mahalanobis distance of the scales from 1 under their "
            f"marginal covariance, widened by {100 * s.calibration_tolerance:g} % on each scale) exceeds chi-square(2) at "
            f"{100 * p:g} % ({chi_square_threshold(p):.2f}); elsewhere the answer is plain SLAM's" if p > 0 else "applied always")
    surfaces = (f"each object class's surface offset (how much nearer than its centre the centroid of its visible surface "
                f"lies) is solved with the scales, from a prior of 0 +- {100 * s.calibration_surface_sigma:g} cm"
                if s.calibration_surface else "no surface offsets are solved for")
    return (f"Self-calibration {how} (slam.backend.calibration): the landmark factors take {kernel}, {surfaces}, and the "
            f"calibration is {test}.")


def main(argv: list[str] | None = None) -> None:
    from model.checkpoint import load_checkpoint
    from model.dataset import load_dataset
    from model.scoring import calibration_of_inputs
    from model.shipped import shipped_model
    from slam.backend.factors import BackendSettings

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("work", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--count", type=int, default=8)
    ap.add_argument("--workers", type=int, default=1, help="trajectories simulated at once (one process each)")
    ap.add_argument("--seed", type=int, default=SEED, help="robot k's trajectory j has seed SEED + 100 k + j (default "
                    f"{SEED}: the table's; the self-calibration's choices were made on {sorted(DEV_SEEDS)})")
    ap.add_argument("--kernel", choices=("huber", "cauchy", "none"), help="the self-calibration's landmark kernel "
                    "(default run's: cauchy), for the ablation")
    ap.add_argument("--render-step", type=int, help="a ray per k x k pixels (default the dataset's: 3; 1: the full render)")
    ap.add_argument("--cache-dir", type=Path, help="the front-ends cached there (an ablation's second call then only solves)")
    ap.add_argument("--significance", type=float, help="the self-calibration's test level (default run's: 0.99; 0: "
                    "always applied), for the ablation")
    ap.add_argument("--no-surface", dest="surface", action="store_false", default=None, help="the self-calibration "
                    "without its surface offset variables (run --no-surface-offsets), for the ablation")
    ap.add_argument("--tolerance", type=float, help="the scale error the self-calibration's test allows for (default "
                    "run's: 0.0025; 0: the marginal covariance alone), for the ablation")
    args = ap.parse_args(argv)
    shipped = load_checkpoint(shipped_model("paper-room"))
    calibration = calibration_of_inputs(shipped)  # as `slamscope score` computes it
    # The self-calibration's settings other than run's, for the ablation.
    chosen = {key: v for key, v in (("calibration_kernel", args.kernel), ("calibration_significance", args.significance),
                                    ("calibration_tolerance", args.tolerance), ("calibration_surface", args.surface))
              if v is not None}
    rows, timings, inputs = [], [], []
    for k in range(len(ROBOTS)):
        selfcal, plain, seconds = make_datasets(args.work, k, args.frames, args.count, args.workers, args.seed, chosen,
                                                args.cache_dir, args.render_step)
        true, true_seconds = make_true_calibration(args.work, k, args.frames, args.count, args.workers, args.seed,
                                                   args.cache_dir, args.render_step)
        inputs += [selfcal, plain, true]
        made = f"datasets made in {seconds / 60:.1f} min" if seconds is not None else "datasets made earlier, time unknown"
        made += (f", the true calibration's in {true_seconds / 60:.1f} min" if true_seconds is not None
                 else ", the true calibration's earlier, time unknown")
        first = args.seed + 100 * k
        timings.append(f"# robot {k} ({ROBOTS[k][0]}): seeds {first}-{first + args.count - 1}, {made}")
        made_selfcal = load_dataset(selfcal)
        surfaces = BackendSettings(self_calibrate=True, **chosen).calibration_surface
        if any(("surface_offsets" in s.params["backend"]["calibration_estimate"]) != surfaces for s in made_selfcal):
            raise SystemExit(f"{selfcal}: made {'without' if surfaces else 'with'} the surface offsets, scored "
                             f"{'with' if surfaces else 'without'} them: give another WORK folder")
        rows += score_robot(k, made_selfcal, load_dataset(plain), load_dataset(true), shipped, calibration)
        print(timings[-1], flush=True)
    frames = {p.params["simulation"]["frames"] for p in load_dataset(inputs[0])}
    command = [".venv/bin/python " + " ".join(shlex.quote(a) for a in ["scripts/self_calibration_table.py", *sys.argv[1:]]),
               f"# {args.count} trajectories per robot ('mixed': loop and random in turn) of {sorted(frames)} frames, "
               "paper-room, --preset paper, the robot's --wheelbase-error/--wheel-radius-error, --self-calibrate "
               f"--plain-out (one front-end, two solves), and the true calibration's (build_dataset's true_calibration: "
               "the same drives simulated again, one plain solve of the corrected odometry), render step "
               f"{args.render_step if args.render_step is not None else '3 (the dataset default)'}, --workers {args.workers}, "
               "on the 2-core machine",
               *timings, "# the datasets (WORK_DIR) are not committed: the command makes them again; the scoring takes seconds"]
    notes = [self_calibration_note(chosen) + " The kernel and test were chosen on dev seeds 10000-10403 (4 per robot), "
             "the tolerance on 12000-12407 and 13000-13415, the surface offsets and their prior on 13000-13407 (8 per robot)"
             + ("; these are dev seeds." if args.seed in DEV_SEEDS else
                "; " + SEEN_SEEDS[args.seed] if args.seed in SEEN_SEEDS else ", not on these: held out."),
             "The shipped model learned the paper wheels (+10 %/+5 %) on plain SLAM; on every other robot it is forced. "
             "Its calibration and its LSTM read the wheel odometry, which is the raw (uncalibrated) wheels' in both datasets.",
             f"'{TRUE}': the same front-end solved plainly from the odometry with every motion corrected by the "
             "simulator's own wheel scales (build_dataset's true_calibration): what the wheels' exact calibration gives, "
             "read from the simulator's truth, a reference and never a result. One drive's estimated scales can do "
             "better than it, by taking up part of that drive's random error too."]
    write(args.out, rows, notes, command, inputs)
    print((args.out / "table.md").read_text())


def one_line_errors(main: Callable[[], None], script: str) -> None:
    """`main()`, a bad input (a foreign or input folder as an output) one line and exit 2, as the commands say it."""
    from slam.core.errors import InputError

    try:
        main()
    except InputError as e:
        sys.stderr.write(f"{script}: error: {' '.join(str(e).split())}\n")
        sys.exit(2)


if __name__ == "__main__":
    one_line_errors(main, "self_calibration_table.py")
