"""`slamscope experiment`: the paper's Tables III and IV on our data, with honest splits (model.splits:
by whole trajectories for the headline; the paper's leaky random windows only labelled so); and
`slamscope score` (model.scoring): trained models on trajectories none of them saw.
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from model.baselines import correct_nearest, correct_svr, train_nearest, train_svr
from model.calibration import correct_calibration, train_calibration
from model.checkpoint import load_checkpoint, save_checkpoint
from model.correction import correct_poses
from model.dataset import TrajectoryPair, load_dataset
from model.gain import mean_ate
from model.paired import experiment_margins, same_inputs
from model.robot import model_robot
from model.settings import Trained, TrainSettings
from model.splits import RANDOM_WINDOWS, by_source, random_window_split, source_of, split_by_trajectory, split_named
from model.training import train
from model.windows import check_context
from slam.core.errors import InputError
from slam.core.progress import TERMINAL, Progress
from slam.io.outputs import OutputKind, atomic_directory, register_output

EXPERIMENT = register_output(OutputKind("experiment", "an experiment", ("results.json", "table3.md")))

METHODS = {"stacked": "Stacked LSTM", "vanilla": "Vanilla LSTM", "bidirectional": "Bidirectional LSTM",
           "shallow": "SNN", "deep": "DNN", "svr": "SVM",
           # model.stream's form of the recurrent networks (increments encoding), on SLAM's motions or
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


def run_experiment(pairs: list[TrajectoryPair], out: Path, methods: list[str], base: TrainSettings,
                   split: str = "trajectory", progress: Progress = TERMINAL, test_names: list[str] | None = None,
                   inputs: list[Path | str | None] | None = None, minutes: dict[str, float] | None = None,
                   train_count: int | None = None, paper: str | None = "III") -> dict:
    """Every method trained and scored; the tables, plots and the stacked LSTMs' checkpoints are
    built in a temporary folder and moved to `out` when complete (`inputs`: never inside it).
    `minutes`: a wall-clock budget per method, where it differs from `base.max_minutes`; `train_count`:
    train on only the first that many trajectories of the split's training set (a learning curve;
    validation and test unchanged); `paper`: which of the paper's tables (PAPER_ROWS) Table IV shows."""
    with atomic_directory(out, EXPERIMENT, inputs or []) as tmp:
        return _run_experiment(pairs, tmp, methods, base, split, progress, test_names, minutes or {}, train_count, paper)


def parse_methods(text: str) -> tuple[list[str], dict[str, float]]:
    """The methods of a --methods list ("stacked-stream,shallow:30,..."), and the minutes of those
    given a budget of their own (METHOD:MINUTES)."""
    methods, minutes = [], {}
    for entry in (m.strip() for m in text.split(",") if m.strip()):
        method, _, budget = entry.partition(":")
        try:
            parse_method(method)
        except ValueError as e:
            raise InputError(f"--methods: {e}; each optionally with :MINUTES") from None
        if budget:
            try:
                minutes[method] = float(budget)
            except ValueError:
                raise InputError(f"--methods: {entry!r}: expected METHOD:MINUTES with MINUTES a number") from None
            if not minutes[method] > 0:
                raise InputError(f"--methods: {entry!r}: the minutes must be above 0")
        if method in methods:
            raise InputError(f"--methods: {method!r} is listed twice; expected each method once")
        methods.append(method)
    if not methods:
        raise InputError(f"--methods {text!r}: no method; expected a comma-separated list, e.g. stacked,svr")
    return methods, minutes


def experiment(dataset: Path, out: Path, methods: str, base: TrainSettings, split: str = "trajectory",
               test: str | None = None, train_count: int | None = None, paper: str | None = "III",
               progress: Progress = TERMINAL) -> dict:
    """`slamscope experiment`: the dataset's experiment (run_experiment) for a --methods list
    (parse_methods) and a --test list of names; with `base.init`, every network fine-tunes from that
    checkpoint, in its encoding, window, form and sizes. A split the data cannot make is one InputError."""
    method_list, minutes = parse_methods(methods)
    if base.init:
        init = load_checkpoint(base.init).settings
        base = TrainSettings(**{**asdict(base), "encoding": init.encoding, "window": init.window, "form": init.form,
                                "overrides": init.overrides})
    test_names = [t.strip() for t in test.split(",")] if test else None
    try:
        return run_experiment(load_dataset(dataset), out, method_list, base, split, progress, test_names,
                              [dataset, base.init], minutes, train_count, paper)
    except ValueError as e:
        raise InputError(f"{dataset}: {e}") from None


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
MAX_SCORED_TRAIN_WINDOWS = 3000  # Table IV's train row under the per-window split: a seeded sample


def _run_experiment(pairs: list[TrajectoryPair], out: Path, methods: list[str], base: TrainSettings,
                    split: str, progress: Progress, test_names: list[str] | None, minutes: dict[str, float],
                    train_count: int | None = None, paper: str | None = None) -> dict:
    split, (train_p, val_p, test_p) = _split(pairs, base, split, test_names, train_count)
    start = base.window - 1
    per_window = split == RANDOM_WINDOWS
    results = _results_head(pairs, split, base.window, (train_p, val_p, test_p), per_window)
    scored_train = train_p
    if per_window and len(train_p) > MAX_SCORED_TRAIN_WINDOWS:
        pick = np.random.default_rng(base.seed).choice(len(train_p), MAX_SCORED_TRAIN_WINDOWS, replace=False)
        scored_train = [train_p[i] for i in sorted(pick)]
    scored = scored_train + val_p + test_p
    corrected: dict[str, dict[str, np.ndarray]] = {}
    # The memorisation ceiling sits beside every method, whatever --methods says.
    nearest = train_nearest(train_p, base.window)
    corrected["nearest"] = {p.name: correct_nearest(nearest, p.slam) for p in scored}
    # So does the simplest model of a systematic error (model.calibration.MotionCalibration).
    calibration = train_calibration(train_p)
    corrected["calibration"] = {p.name: correct_calibration(calibration, p.slam) for p in scored}
    # And beside every method that reads context, the calibration of the same inputs: what the method's
    # paired margin (model.paired) is measured against.
    references = [c for c in dict.fromkeys(same_inputs(m) for m in methods) if c != "calibration" and c not in methods]
    names = {"nearest": NEAREST, "calibration": CALIBRATION, **{m: method_label(m) for m in [*references, *methods]}}
    checkpoint_meta = {k: results[k] for k in ("split", "train", "validation", "test", "trajectories") if k in results}
    # The robot the checkpoints learn (model.robot): what correct, export-map, score and the app check a run against.
    checkpoint_meta["robot"] = model_robot(pairs if per_window else train_p)
    for method in methods:
        fix, meta, raw, trained = _method(method, base, minutes.get(method), train_p, val_p, progress)
        if raw is not None:  # a network: its own output (gain 1) too, and the stacked LSTMs' checkpoints
            corrected[f"{method} raw"] = {p.name: raw(p) for p in test_p}
            if method.startswith("stacked"):
                save_checkpoint(trained, out / f"{method}.pt", checkpoint_meta)
        corrected[method] = {p.name: fix(p) for p in scored}
        results["methods"][method] = {"meta": {k: v for k, v in meta.items() if k != "history"}}
    for method in references:
        fix = _method(method, base, None, train_p, val_p, progress)[0]
        corrected[method] = {p.name: fix(p) for p in scored}
    results["table3"], results["table4"] = _tables([*references, *methods], names, corrected,
                                                   (scored_train, val_p, test_p), start, paper)
    results["paired"], paired_rows = experiment_margins(methods, names, results["table3"], base.seed)
    gains = {names[m]: results["methods"][m]["meta"]["gain"] for m in methods if "gain" in results["methods"][m]["meta"]}
    write_table(out / "table3", results["table3"], f"Table III: mean ATE (m) per test trajectory (split: {split}; "
                 f"networks apply the share of their correction fitted on validation: {gains}; '(gain 1)': all of it)")
    write_table(out / "table4", results["table4"], f"Table IV: mean ATE (m) per set (split: {split})")
    if paired_rows:
        write_table(out / "paired", paired_rows, f"What each method adds to the calibration of its inputs on the "
                     f"{len(results['table3'])} test trajectories: mean ATE minus the calibration's, per trajectory "
                     f"(below 0: better), bootstrap 95 % interval (seed {base.seed})")
        with open(out / "table4.md", "a") as f:
            f.write("\n" + (out / "paired.md").read_text())
    plotted = next((m for m in ("stacked-calibrated", "stacked-stream", "stacked") if m in methods), None)
    if plotted:
        # The plots show the network's own output (gain 1), which the fitted gain may scale down to nothing.
        fixed = corrected.get(f"{plotted} raw", corrected[plotted])
        results["theta_pearson_r"] = _plots(out, [] if per_window else test_p, fixed, start, test_p, f"{names[plotted]} (gain 1)")
        results["plotted"] = names[plotted]
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    return results


def _split(pairs: list[TrajectoryPair], base: TrainSettings, split: str, test_names: list[str] | None,
           train_count: int | None) -> tuple[str, tuple[list, list, list]]:
    """The split's label and its (train, validation, test) pairs: by the named test trajectories, by
    trajectory, or the paper's by window; the training set cut to its first `train_count`."""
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
    return split, (train_p, val_p, test_p)


def _results_head(pairs: list[TrajectoryPair], split: str, window: int, sets: tuple[list, list, list],
                  per_window: bool) -> dict:
    """results.json's description of the split: the sets' trajectories (under the per-window split,
    tens of thousands of single windows: the trajectories they came from, and counts)."""
    results: dict = {"split": split, "window": window, "methods": {}}
    if per_window:
        results.update({f"{name}_windows": len(group) for name, group in zip(("train", "validation", "test"), sets,
                                                                              strict=True)})
        results["trajectories"] = sorted({source_of(p) for p in pairs})
    else:
        results.update({name: [p.name for p in group] for name, group in zip(("train", "validation", "test"), sets,
                                                                             strict=True)})
    return results


# What a method's correction of a pair is: the pair's poses corrected.
PairCorrection = Callable[[TrajectoryPair], np.ndarray]


def _method(method: str, base: TrainSettings, minutes: float | None, train_p: list, val_p: list,
            progress: Progress) -> tuple[PairCorrection, dict, PairCorrection | None, Trained | None]:
    """One --methods entry trained: its correction of a pair, its metadata, and for a network its own
    output (gain 1) and the Trained network."""
    head, context = parse_method(method)
    if head == "calibration":  # with context (the plain one is always there)
        fitted = train_calibration(train_p, tuple(context))
        return (lambda p: correct_calibration(fitted, p.slam, p.context)), {"context": context}, None, None
    if head == "svr":
        model = train_svr(train_p, method_settings(method, base))
        return (lambda p: correct_svr(model, p.slam, p.context)), {"max_samples": 1500, "max_iter": 200_000}, None, None
    trained = train(train_p, val_p, method_settings(method, base, minutes), progress=progress)
    return (lambda p: correct_poses(trained, p.slam, p.context), trained.metadata,
            lambda p: correct_poses(trained, p.slam, p.context, gain=1.0), trained)


def _tables(methods: list[str], names: dict[str, str], corrected: dict[str, dict[str, np.ndarray]],
            sets: tuple[list, list, list], start: int, paper: str | None) -> tuple[list[dict], list[dict]]:
    """Table III (mean ATE per test trajectory; under the per-window split, over its test windows) and
    Table IV (mean ATE over the train, validation and test sets, and the paper's figures)."""
    columns = ["nearest", "calibration", *methods]

    def row(first: dict, group: list[TrajectoryPair]) -> dict:
        return {**first, "SLAM input": _mean(group, None, start), **{names[m]: _mean(group, corrected[m], start)
                                                                      for m in columns}}

    table3 = []
    for source, group in by_source(sets[2]).items():
        # The networks' own output, before the gain fitted on validation scales it.
        table3.append({**row({"trajectory": source}, group), **{f"{names[m]} (gain 1)": _mean(group, corrected[f"{m} raw"], start)
                                                                for m in methods if f"{m} raw" in corrected}})
    table4 = [row({"set": name}, group) for name, group in zip(("train", "validation", "test"), sets, strict=True)]
    if paper:
        table4.append({k: PAPER_ROWS[paper].get(k, "not carried here") for k in table4[0]})
    return table3, table4


def _mean(group: list[TrajectoryPair], fixed: dict[str, np.ndarray] | None, start: int) -> float:
    """Mean over the group of each pair's mean ATE (a single window's: the error at its last pose)."""
    return float(np.mean([mean_ate(p.slam if fixed is None else fixed[p.name], p.ground_truth, start) for p in group]))


def write_table(stem: Path, rows: list[dict], title: str) -> None:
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
