"""`slamscope experiment`: the paper's Tables III and IV on our data, with honest splits.

The headline split is by whole trajectories (train / validation / test never share a pose). The
paper's random 70/15/15 split of windows lets test windows overlap training ones; it is offered as
`split="random-windows"` and labelled so, never as the headline.
"""

from __future__ import annotations

import csv
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from model.baselines import correct_calibration, correct_nearest, correct_svr, train_calibration, train_nearest, train_svr
from model.dataset import TrajectoryPair
from model.train import TrainSettings, correct, mean_ate, save_checkpoint, train
from model.windows import check_context, window_indices
from slam.io.outputs import atomic_directory

METHODS = {"stacked": "Stacked LSTM", "vanilla": "Vanilla LSTM", "bidirectional": "Bidirectional LSTM",
           "shallow": "SNN", "deep": "DNN", "svr": "SVM",
           # model.train's stream form of the recurrent networks (increments encoding), on SLAM's motions or
           # on the linear motion calibration's
           "stacked-stream": "Stacked LSTM (stream)", "vanilla-stream": "Vanilla LSTM (stream)",
           "stacked-calibrated": "Stacked LSTM (stream, on the calibration)"}
STREAM, CALIBRATED = "-stream", "-calibrated"
# A method may read the run's context beside SLAM's poses: "stacked-calibrated+odometry+observed"
# (model.windows.CONTEXT_WIDTHS); so may the calibration ("calibration+odometry"), beside the plain one.
WITH = "+"


def parse_method(method: str) -> tuple[str, list[str]]:
    """("stacked-calibrated", ["odometry"]) from "stacked-calibrated+odometry"; ValueError if unknown."""
    head, *context = method.split(WITH)
    if head not in METHODS and not (head == "calibration" and context):
        raise ValueError(f"unknown method {head}; expected one of {', '.join(METHODS)}"
                         f" (or calibration{WITH}CONTEXT)")
    try:
        check_context(context)
    except ValueError as e:
        raise ValueError(f"{method}: after {WITH}, {e}") from None
    return head, context


def method_label(method: str) -> str:
    head, context = parse_method(method)
    name = {**METHODS, "calibration": CALIBRATION}[head]
    return name + (f" + {', '.join(context)}" if context else "")


def method_settings(method: str, base: TrainSettings, minutes: float | None = None) -> TrainSettings:
    """The TrainSettings of one --methods entry ("stacked", "stacked-stream", "shallow+odometry", ...)."""
    budget = base.max_minutes if minutes is None else minutes
    head, context = parse_method(method)
    for suffix, on in ((STREAM, "slam"), (CALIBRATED, "calibration")):
        if head.endswith(suffix):
            return replace(base, architecture=head.removesuffix(suffix), form="stream", encoding="increments",
                           base=on, max_minutes=budget, context=context)
    return replace(base, architecture=head if head != "svr" else "stacked", form="windows", max_minutes=budget,
                   context=context)


def split_by_trajectory(pairs: list[TrajectoryPair], seed: int, val: float = 0.15, test: float = 0.15):
    order = np.random.default_rng(seed).permutation(len(pairs))
    n_test, n_val = max(1, round(test * len(pairs))), max(1, round(val * len(pairs)))
    if len(pairs) < n_test + n_val + 1:
        raise ValueError(f"need at least {n_test + n_val + 1} trajectories for a split by trajectory, found {len(pairs)}")
    pick = lambda idx: [pairs[i] for i in idx]  # noqa: E731
    return pick(order[n_test + n_val:]), pick(order[n_test:n_test + n_val]), pick(order[:n_test])


def split_named(pairs: list[TrajectoryPair], test_names: list[str], window: int, tail: float = 0.2):
    """Test on the named trajectories; train on the first 80% of each other one and validate on its
    last 20% (the validation windows' first poses reach back into the training part as inputs only)."""
    names = [p.name for p in pairs]
    missing = [n for n in test_names if n not in names]
    if missing:
        raise ValueError(f"no trajectory named {', '.join(missing)}; the dataset has {', '.join(names)}")
    test_p = [p for p in pairs if p.name in test_names]
    train_p, val_p = [], []
    for p in pairs:
        if p.name in test_names:
            continue
        cut = int(len(p.slam) * (1 - tail))
        lo = max(0, cut - window + 1)
        train_p.append(p.part(0, cut, f"{p.name}-head"))
        val_p.append(p.part(lo, len(p.slam), f"{p.name}-tail"))
    if not train_p:
        raise ValueError("every trajectory is a test one; nothing is left to train on")
    return train_p, val_p, test_p


def run_experiment(pairs: list[TrajectoryPair], out: Path, methods: list[str], base: TrainSettings,
                   split: str = "trajectory", progress: bool = True, test_names: list[str] | None = None,
                   inputs: list[Path | str | None] | None = None, minutes: dict[str, float] | None = None,
                   train_count: int | None = None, paper: str | None = "III") -> dict:
    """Every method trained and scored; the tables, plots and the stacked LSTMs' checkpoints are
    built in a temporary folder and moved to `out` when complete (`inputs`: never inside it).
    `minutes`: a wall-clock budget per method, where it differs from `base.max_minutes`; `train_count`:
    train on only the first that many trajectories of the split's training set (a learning curve;
    validation and test unchanged); `paper`: which of the paper's tables (PAPER_ROWS) Table IV shows."""
    with atomic_directory(out, "experiment", inputs or []) as tmp:
        return _run_experiment(pairs, tmp, methods, base, split, progress, test_names, minutes or {}, train_count, paper)


# The paper's own figures (Azzam et al. 2021), as ranges over its test trajectories: mean ATE (m) of its
# SLAM input and of its stacked LSTM's output. Only these are carried here; its other methods' figures
# are not, so their cells say so.
PAPER_ROWS = {
    "III": {"set": "paper, Table III (simulated room, its random-window split)", "SLAM input": "0.17-0.71",
            "Stacked LSTM": "0.019-0.025"},
    "V": {"set": "paper, Table V (freiburg2 pioneer sequences)", "SLAM input": "0.52-1.11"},
}
NEAREST = "1-NN (memorisation ceiling)"
CALIBRATION = "linear motion calibration"
SPLITS = ("trajectory", "random-windows")
RANDOM_WINDOWS = ("random windows, 70/15/15 over single windows as the paper (LEAKY: test windows share poses with "
                  "training windows, so this measures memorisation)")
MAX_SCORED_TRAIN_WINDOWS = 3000  # Table IV's train row under the per-window split: a seeded sample


def _run_experiment(pairs: list[TrajectoryPair], out: Path, methods: list[str], base: TrainSettings,
                    split: str, progress: bool, test_names: list[str] | None, minutes: dict[str, float],
                    train_count: int | None = None, paper: str | None = None) -> dict:
    if test_names:
        split = "named test trajectories, validation on the last 20% of the others"
        train_p, val_p, test_p = split_named(pairs, test_names, base.window)
    elif split == "trajectory":
        train_p, val_p, test_p = split_by_trajectory(pairs, base.seed)
    else:
        split = RANDOM_WINDOWS
        train_p, val_p, test_p = random_window_split(pairs, base.window, base.seed)
    if train_count is not None:
        if train_count > len(train_p):
            raise ValueError(f"the split has {len(train_p)} training trajectories, fewer than the {train_count} asked for")
        train_p = train_p[:train_count]
    start = base.window - 1
    per_window = split == RANDOM_WINDOWS
    results: dict = {"split": split, "window": base.window, "methods": {}}
    if per_window:  # tens of thousands of single windows: the trajectories they came from, and counts
        results.update({f"{name}_windows": len(group) for name, group in (("train", train_p), ("validation", val_p),
                                                                           ("test", test_p))})
        results["trajectories"] = sorted({_source(p) for p in pairs})
    else:
        results.update({"train": [p.name for p in train_p], "validation": [p.name for p in val_p],
                        "test": [p.name for p in test_p]})
    scored_train = train_p
    if per_window and len(train_p) > MAX_SCORED_TRAIN_WINDOWS:
        pick = np.random.default_rng(base.seed).choice(len(train_p), MAX_SCORED_TRAIN_WINDOWS, replace=False)
        scored_train = [train_p[i] for i in sorted(pick)]
    scored = scored_train + val_p + test_p
    corrected: dict[str, dict[str, np.ndarray]] = {}
    # The memorisation ceiling sits beside every method, whatever --methods says.
    nearest = train_nearest(train_p, base.window)
    corrected["nearest"] = {p.name: correct_nearest(nearest, p.slam) for p in scored}
    # So does the simplest model of a systematic error (model.baselines.MotionCalibration).
    calibration = train_calibration(train_p)
    corrected["calibration"] = {p.name: correct_calibration(calibration, p.slam) for p in scored}
    names = {"nearest": NEAREST, "calibration": CALIBRATION, **{m: method_label(m) for m in methods}}
    for method in methods:
        head, context = parse_method(method)
        if head == "calibration":  # with context (the plain one is always there)
            fitted = train_calibration(train_p, tuple(context))
            fix = lambda p, m=fitted: correct_calibration(m, p.slam, p.context)  # noqa: E731
            meta = {"context": context}
        elif head == "svr":
            model = train_svr(train_p, method_settings(method, base))
            fix = lambda p, m=model: correct_svr(m, p.slam, p.context)  # noqa: E731
            meta = {"max_samples": 1500, "max_iter": 200_000}
        else:
            trained = train(train_p, val_p, method_settings(method, base, minutes.get(method)), progress=progress)
            fix = lambda p, t=trained: correct(t.model, t.settings, t.normaliser, p.slam, context=p.context)  # noqa: E731
            meta = trained.metadata
            raw = replace(trained.settings, gain=1.0)
            corrected[f"{method} raw"] = {p.name: correct(trained.model, raw, trained.normaliser, p.slam, context=p.context)
                                          for p in test_p}
            if method.startswith("stacked"):
                save_checkpoint(trained, out / f"{method}.pt", {k: results[k] for k in ("split", "train", "validation", "test",
                                                                                      "trajectories") if k in results})
        corrected[method] = {p.name: fix(p) for p in scored}
        results["methods"][method] = {"meta": {k: v for k, v in meta.items() if k != "history"}}
    columns = ["nearest", "calibration", *methods]
    # Table III: mean ATE per test trajectory (under the per-window split: over its test windows).
    table3 = []
    for source, group in _by_source(test_p).items():
        row = {"trajectory": source, "SLAM input": _mean(group, None, start)}
        for m in columns:
            row[names[m]] = _mean(group, corrected[m], start)
        # The networks' own output, before the gain fitted on validation scales it.
        for m in methods:
            if f"{m} raw" in corrected:
                row[f"{names[m]} (gain 1)"] = _mean(group, corrected[f"{m} raw"], start)
        table3.append(row)
    # Table IV: mean ATE over the train / validation / test sets.
    table4 = []
    for name, group in (("train", scored_train), ("validation", val_p), ("test", test_p)):
        row = {"set": name, "SLAM input": _mean(group, None, start)}
        for m in columns:
            row[names[m]] = _mean(group, corrected[m], start)
        table4.append(row)
    if paper:
        table4.append({k: PAPER_ROWS[paper].get(k, "not carried here") for k in table4[0]})
    results["table3"], results["table4"] = table3, table4
    gains = {names[m]: results["methods"][m]["meta"]["gain"] for m in methods if "gain" in results["methods"][m]["meta"]}
    _write_table(out / "table3", table3, f"Table III: mean ATE (m) per test trajectory (split: {split}; networks "
                 f"apply the share of their correction fitted on validation: {gains}; '(gain 1)': all of it)")
    _write_table(out / "table4", table4, f"Table IV: mean ATE (m) per set (split: {split})")
    plotted = next((m for m in ("stacked-calibrated", "stacked-stream", "stacked") if m in methods), None)
    if plotted:
        # The plots show the network's own output (gain 1), which the fitted gain may scale down to nothing.
        fixed = corrected.get(f"{plotted} raw", corrected[plotted])
        results["theta_pearson_r"] = _plots(out, [] if per_window else test_p, fixed, start, test_p, f"{names[plotted]} (gain 1)")
        results["plotted"] = names[plotted]
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    return results


def _source(p: TrajectoryPair) -> str:
    return str(p.params.get("window_of", p.name)) if isinstance(p.params, dict) else p.name


def _by_source(pairs: list[TrajectoryPair]) -> dict[str, list[TrajectoryPair]]:
    groups: dict[str, list[TrajectoryPair]] = {}
    for p in pairs:
        groups.setdefault(_source(p), []).append(p)
    return groups


def _mean(group: list[TrajectoryPair], fixed: dict[str, np.ndarray] | None, start: int) -> float:
    """Mean over the group of each pair's mean ATE (a single window's: the error at its last pose)."""
    return float(np.mean([mean_ate(p.slam if fixed is None else fixed[p.name], p.ground_truth, start) for p in group]))


def score_models(pairs: list[TrajectoryPair], checkpoints: dict[str, Path], out: Path,
                 inputs: list[Path | str | None] | None = None) -> list[dict]:
    """Trained models on trajectories none of them saw (another world, another system): mean ATE
    per trajectory of the SLAM input and of each model's correction, as Markdown and CSV in `out`."""
    from model.train import load_checkpoint

    loaded = {name: load_checkpoint(path) for name, path in checkpoints.items()}
    start = max(t.settings.window for t in loaded.values()) - 1
    rows = []
    for p in pairs:
        row = {"trajectory": p.name, "SLAM input": mean_ate(p.slam, p.ground_truth, start)}
        for name, t in loaded.items():
            row[f"{name} (gain {t.settings.gain:g})"] = mean_ate(t.correct(p.slam), p.ground_truth, start)
            if t.settings.gain != 1.0:
                row[f"{name} (gain 1)"] = mean_ate(t.correct(p.slam, gain=1.0), p.ground_truth, start)
        rows.append(row)
    rows.append({"trajectory": "mean", **{k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "trajectory"}})
    with atomic_directory(out, "scores", [*(inputs or []), *checkpoints.values()]) as tmp:
        _write_table(tmp / "scores", rows, "Mean ATE (m) per trajectory: each model with the gain fitted on its own "
                     "validation set, and with all of its correction (gain 1)")
    return rows


def random_window_split(pairs: list[TrajectoryPair], window: int, seed: int, shares=(0.7, 0.15, 0.15)):
    """The paper's split, for comparison only: every single window (the current pose and the
    `window - 1` before it) is dealt to train / validation / test at random, so a test window's
    poses are, all but one, inputs of training windows too. Each window becomes a pair of `window`
    poses (views into the trajectory, not copies) whose last pose is the one scored; its source
    trajectory is kept in params["window_of"]."""
    rng = np.random.default_rng(seed)
    sets: tuple[list[TrajectoryPair], ...] = ([], [], [])
    for p in pairs:
        ends = window_indices(len(p.slam), window)
        which = rng.choice(3, size=len(ends), p=list(shares))
        for e, k in zip(ends, which, strict=True):
            lo = e - window + 1
            sets[k].append(p.part(lo, e + 1, f"{p.name}-w{e}", {"window_of": p.name}))
    if not all(sets):
        raise ValueError(f"too few windows of {window} poses for a 70/15/15 split by window")
    return sets


def _write_table(stem: Path, rows: list[dict], title: str) -> None:
    keys = list(rows[0])
    with open(stem.with_suffix(".csv"), "w", newline="") as f:
        w = csv.DictWriter(f, keys)
        w.writeheader()
        w.writerows(rows)
    fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)  # noqa: E731
    lines = [f"**{title}**", "", "| " + " | ".join(keys) + " |", "|" + " --- |" * len(keys)]
    lines += ["| " + " | ".join(fmt(r[k]) for k in keys) + " |" for r in rows]
    stem.with_suffix(".md").write_text("\n".join(lines) + "\n")


def _plots(out: Path, plotted: list[TrajectoryPair], fixed: dict[str, np.ndarray], start: int,
           scored: list[TrajectoryPair], label: str) -> float:
    """A trajectory plot per pair of `plotted`; theta's regression over every pair of `scored`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for p in plotted:
        c = fixed[p.name]
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5))
        a.plot(p.ground_truth[:, 0], p.ground_truth[:, 1], "k-", label="ground truth")
        a.plot(p.slam[:, 0], p.slam[:, 1], "r--", label="SLAM")
        a.plot(c[start:, 0], c[start:, 1], "b-", label=label)
        a.set_aspect("equal")
        a.legend()
        a.set_title(p.name)
        b.plot(np.linalg.norm(p.slam[:, :2] - p.ground_truth[:, :2], axis=1), "r", label="SLAM")
        b.plot(np.arange(start, len(c)), np.linalg.norm(c[start:, :2] - p.ground_truth[start:, :2], axis=1), "b",
               label=label)
        b.set_xlabel("pose")
        b.set_ylabel("ATE (m)")
        b.legend()
        fig.tight_layout()
        fig.savefig(out / f"trajectory-{p.name}.png", dpi=90)
        plt.close(fig)
    thetas_true, thetas_pred = [], []
    for p in scored:
        c = fixed[p.name]
        thetas_true.append(p.ground_truth[start:, 2])
        thetas_pred.append(p.ground_truth[start:, 2] + np.angle(np.exp(1j * (c[start:, 2] - p.ground_truth[start:, 2]))))
    t, q = np.concatenate(thetas_true), np.concatenate(thetas_pred)
    r = float(np.corrcoef(t, q)[0, 1])
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(t, q, ".", ms=2)
    ax.plot([-np.pi, np.pi], [-np.pi, np.pi], "k-", lw=0.8)
    ax.set_xlabel("ground truth theta (rad)")
    ax.set_ylabel(f"theta of {label} (rad)")
    ax.set_title(f"theta regression, R = {r:.4f}")
    fig.tight_layout()
    fig.savefig(out / "theta-regression.png", dpi=90)
    plt.close(fig)
    return r
