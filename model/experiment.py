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

from model.baselines import correct_svr, train_svr
from model.dataset import TrajectoryPair
from model.train import TrainSettings, correct, mean_ate, save_checkpoint, train
from slam.fileio import atomic_directory

METHODS = {"stacked": "Stacked LSTM", "vanilla": "Vanilla LSTM", "bidirectional": "Bidirectional LSTM",
           "shallow": "SNN", "deep": "DNN", "svr": "SVM"}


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
        train_p.append(TrajectoryPair(f"{p.name}-head", p.stamps[:cut], p.slam[:cut], p.ground_truth[:cut], p.params))
        val_p.append(TrajectoryPair(f"{p.name}-tail", p.stamps[lo:], p.slam[lo:], p.ground_truth[lo:], p.params))
    if not train_p:
        raise ValueError("every trajectory is a test one; nothing is left to train on")
    return train_p, val_p, test_p


def run_experiment(pairs: list[TrajectoryPair], out: Path, methods: list[str], base: TrainSettings,
                   split: str = "trajectory", progress: bool = True, test_names: list[str] | None = None,
                   inputs: list[Path | str | None] | None = None) -> dict:
    """Every method trained and scored; the tables, plots and the stacked LSTM's checkpoint are
    built in a temporary folder and moved to `out` when complete (`inputs`: never inside it)."""
    with atomic_directory(out, "experiment", inputs or []) as tmp:
        return _run_experiment(pairs, tmp, methods, base, split, progress, test_names)


def _run_experiment(pairs: list[TrajectoryPair], out: Path, methods: list[str], base: TrainSettings,
                    split: str, progress: bool, test_names: list[str] | None) -> dict:
    if test_names:
        split = "named test trajectories, validation on the last 20% of the others"
        train_p, val_p, test_p = split_named(pairs, test_names, base.window)
    elif split == "trajectory":
        train_p, val_p, test_p = split_by_trajectory(pairs, base.seed)
    else:
        train_p, val_p, test_p = _random_window_split(pairs, base)
    start = base.window - 1
    results: dict = {"split": split, "train": [p.name for p in train_p], "validation": [p.name for p in val_p],
                     "test": [p.name for p in test_p], "window": base.window, "methods": {}}
    corrected: dict[str, dict[str, np.ndarray]] = {}
    for method in methods:
        settings = replace(base, architecture=method if method != "svr" else "stacked")
        if method == "svr":
            model = train_svr(train_p, settings)
            fix = lambda slam, m=model: correct_svr(m, slam)  # noqa: E731
            meta = {"max_samples": 1500, "max_iter": 200_000}
        else:
            trained = train(train_p, val_p, settings, progress=progress)
            fix = lambda slam, t=trained: correct(t.model, t.settings, t.normaliser, slam)  # noqa: E731
            meta = trained.metadata
            raw = replace(trained.settings, gain=1.0)
            corrected[f"{method} raw"] = {p.name: correct(trained.model, raw, trained.normaliser, p.slam) for p in test_p}
            if method == "stacked":
                save_checkpoint(trained, out / "stacked.pt", {"dataset": results["train"], "validation": results["validation"],
                                                              "test": results["test"]})
        corrected[method] = {p.name: fix(p.slam) for p in train_p + val_p + test_p}
        results["methods"][method] = {"meta": {k: v for k, v in meta.items() if k != "history"}}
    # Table III: mean ATE per test trajectory.
    table3 = []
    for p in test_p:
        row = {"trajectory": p.name, "SLAM input": mean_ate(p.slam, p.ground_truth, start)}
        for m in methods:
            row[METHODS[m]] = mean_ate(corrected[m][p.name], p.ground_truth, start)
        # The networks' own output, before the gain fitted on validation scales it.
        for m in methods:
            if f"{m} raw" in corrected:
                row[f"{METHODS[m]} (gain 1)"] = mean_ate(corrected[f"{m} raw"][p.name], p.ground_truth, start)
        table3.append(row)
    # Table IV: mean ATE over the train / validation / test sets, SLAM input and stacked LSTM.
    table4 = []
    for name, group in (("train", train_p), ("validation", val_p), ("test", test_p)):
        row = {"set": name, "SLAM input": float(np.mean([mean_ate(p.slam, p.ground_truth, start) for p in group]))}
        for m in methods:
            row[METHODS[m]] = float(np.mean([mean_ate(corrected[m][p.name], p.ground_truth, start) for p in group]))
        table4.append(row)
    results["table3"], results["table4"] = table3, table4
    gains = {METHODS[m]: results["methods"][m]["meta"]["gain"] for m in methods if "gain" in results["methods"][m]["meta"]}
    _write_table(out / "table3", table3, f"Table III: mean ATE (m) per test trajectory (split: {split}; networks "
                 f"apply the share of their correction fitted on validation: {gains}; '(gain 1)': all of it)")
    _write_table(out / "table4", table4, f"Table IV: mean ATE (m) per set (split: {split})")
    if "stacked" in methods:
        # The plots show the network's own output (gain 1), which the fitted gain may scale down to nothing.
        results["theta_pearson_r"] = _plots(out, test_p, corrected.get("stacked raw", corrected["stacked"]), start)
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    return results


def score_models(pairs: list[TrajectoryPair], checkpoints: dict[str, Path], out: Path,
                 inputs: list[Path | str | None] | None = None) -> list[dict]:
    """Trained models on trajectories none of them saw (another world, another system): mean ATE
    per trajectory of the SLAM input and of each model's correction, as Markdown and CSV in `out`."""
    from model.train import load_checkpoint

    loaded = {name: load_checkpoint(path) for name, path in checkpoints.items()}
    start = max(s.window for _, s, _, _ in loaded.values()) - 1
    rows = []
    for p in pairs:
        row = {"trajectory": p.name, "SLAM input": mean_ate(p.slam, p.ground_truth, start)}
        for name, (model, settings, norm, _) in loaded.items():
            row[f"{name} (gain {settings.gain:g})"] = mean_ate(correct(model, settings, norm, p.slam), p.ground_truth, start)
            if settings.gain != 1.0:
                raw = replace(settings, gain=1.0)
                row[f"{name} (gain 1)"] = mean_ate(correct(model, raw, norm, p.slam), p.ground_truth, start)
        rows.append(row)
    rows.append({"trajectory": "mean", **{k: float(np.mean([r[k] for r in rows])) for k in rows[0] if k != "trajectory"}})
    with atomic_directory(out, "scores", [*(inputs or []), *checkpoints.values()]) as tmp:
        _write_table(tmp / "scores", rows, "Mean ATE (m) per trajectory: each model with the gain fitted on its own "
                     "validation set, and with all of its correction (gain 1)")
    return rows


def _random_window_split(pairs: list[TrajectoryPair], base: TrainSettings):
    """The paper's split, for comparison only: consecutive blocks of each trajectory's poses are
    dealt 70/15/15, so windows at block edges see poses of another set."""
    rng = np.random.default_rng(base.seed)
    sets: dict[str, list[TrajectoryPair]] = {"train": [], "validation": [], "test": []}
    for p in pairs:
        blocks = np.array_split(np.arange(len(p.slam)), 20)
        for k, idx in enumerate(blocks):
            which = rng.choice(["train", "validation", "test"], p=[0.7, 0.15, 0.15])
            lo, hi = max(0, idx[0] - base.window + 1), idx[-1] + 1
            sets[which].append(TrajectoryPair(f"{p.name}-b{k}", p.stamps[lo:hi], p.slam[lo:hi], p.ground_truth[lo:hi], p.params))
    return sets["train"], sets["validation"], sets["test"]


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


def _plots(out: Path, test_p: list[TrajectoryPair], fixed: dict[str, np.ndarray], start: int) -> float:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    thetas_true, thetas_pred = [], []
    for p in test_p:
        c = fixed[p.name]
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5))
        a.plot(p.ground_truth[:, 0], p.ground_truth[:, 1], "k-", label="ground truth")
        a.plot(p.slam[:, 0], p.slam[:, 1], "r--", label="SLAM")
        a.plot(c[start:, 0], c[start:, 1], "b-", label="stacked LSTM (gain 1)")
        a.set_aspect("equal")
        a.legend()
        a.set_title(p.name)
        b.plot(np.linalg.norm(p.slam[:, :2] - p.ground_truth[:, :2], axis=1), "r", label="SLAM")
        b.plot(np.arange(start, len(c)), np.linalg.norm(c[start:, :2] - p.ground_truth[start:, :2], axis=1), "b",
               label="stacked LSTM (gain 1)")
        b.set_xlabel("pose")
        b.set_ylabel("ATE (m)")
        b.legend()
        fig.tight_layout()
        fig.savefig(out / f"trajectory-{p.name}.png", dpi=90)
        plt.close(fig)
        thetas_true.append(p.ground_truth[start:, 2])
        thetas_pred.append(p.ground_truth[start:, 2] + np.angle(np.exp(1j * (c[start:, 2] - p.ground_truth[start:, 2]))))
    t, q = np.concatenate(thetas_true), np.concatenate(thetas_pred)
    r = float(np.corrcoef(t, q)[0, 1])
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(t, q, ".", ms=2)
    ax.plot([-np.pi, np.pi], [-np.pi, np.pi], "k-", lw=0.8)
    ax.set_xlabel("ground truth theta (rad)")
    ax.set_ylabel("stacked LSTM's theta, gain 1 (rad)")
    ax.set_title(f"theta regression, R = {r:.4f}")
    fig.tight_layout()
    fig.savefig(out / "theta-regression.png", dpi=90)
    plt.close(fig)
    return r
