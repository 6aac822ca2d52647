"""`slamscope search`: the paper's architecture search (Section IV-B), run with Ray Tune.

The paper's grid: LSTM units 2^5..2^9, windows 10..90 (step 10), vanilla / stacked (2 or 3 layers) /
bidirectional LSTMs, then 1-3 dense layers (as wide as the LSTMs) with a sigmoid, swish, tanh, relu
or linear activation, always ending in the dense 3 sigmoid output. Every configuration is one Ray
Tune trial: it trains with `model.training.train` on the training trajectories of the same split by
trajectory as `slamscope experiment` (seeded), then reports the mean ATE of its corrected poses on
the validation trajectories, next to the SLAM input's. Trials are ranked by that validation mean ATE;
the test trajectories are never looked at.
"""

from __future__ import annotations

import csv
import io
import math
import os
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from model.cluster import checked_address, ray_session
from model.dataset import TrajectoryPair
from model.settings import Trained, TrainSettings
from model.windows import ENCODINGS
from slam.core.errors import InputError
from slam.core.progress import SILENT
from slam.io.outputs import OutputKind, atomic_directory, register_output

SEARCH = register_output(OutputKind("search", "a search", ("search.json", "search.md")))

# kind -> (architecture in model.networks.build, LSTM layers)
KINDS = {"vanilla": ("vanilla", 1), "stacked2": ("stacked", 2), "stacked3": ("stacked", 3), "bidirectional": ("bidirectional", 1)}
ACTIVATIONS = ("sigmoid", "swish", "tanh", "relu", "linear")
HEADS = (0, 1, 2, 3)  # dense layers before the output; the paper searched 1-3
COLUMNS = ("rank", "kind", "layers", "units", "window", "head", "activation", "params", "val_mean_ate",
           "slam_val_mean_ate", "epochs", "seconds")
TRIALS_FOLDER = "ray-trials"  # Ray's own trial folders, under --out


@dataclass
class Grid:
    units: tuple[int, ...]
    windows: tuple[int, ...]
    kinds: tuple[str, ...]
    heads: tuple[int, ...]
    activations: tuple[str, ...]

    def size(self) -> int:
        return len(self.units) * len(self.windows) * len(self.kinds) * len(self.heads) * len(self.activations)


GRIDS = {
    "paper": Grid(units=(32, 64, 128, 256, 512), windows=tuple(range(10, 100, 10)), kinds=tuple(KINDS), heads=(1, 2, 3),
                  activations=ACTIVATIONS),
    "tiny": Grid(units=(32,), windows=(10,), kinds=("vanilla", "stacked2"), heads=(1,), activations=("sigmoid",)),
}


@dataclass
class SearchSettings:
    encoding: str = "absolute"
    stride: int = 1
    epochs: int = 1000
    patience: int = 20
    minutes: float | None = None  # wall-clock budget per trial (training only)
    seed: int = 0
    cpus_per_trial: float = 1.0
    gpus_per_trial: float = 0.0


def make_grid(base: str = "paper", units: str | None = None, windows: str | None = None, kinds: str | None = None,
              heads: str | None = None, activations: str | None = None) -> Grid:
    """A named grid with some of its axes replaced by comma-separated lists (as on the command line)."""
    if base not in GRIDS:
        raise InputError(f"--grid: unknown {base!r}; expected one of {', '.join(GRIDS)}")
    g = GRIDS[base]
    return Grid(units=_ints("--units", units, g.units, lo=1),
                windows=_ints("--windows", windows, g.windows, lo=2),
                kinds=_names("--kinds", kinds, g.kinds, tuple(KINDS)),
                heads=_ints("--heads", heads, g.heads, lo=min(HEADS), hi=max(HEADS)),
                activations=_names("--activations", activations, g.activations, ACTIVATIONS))


def _items(option: str, text: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise InputError(f"{option}: expected a comma-separated list, found {text!r}")
    return list(dict.fromkeys(items))


def _ints(option: str, text: str | None, default: tuple[int, ...], lo: int, hi: int | None = None) -> tuple[int, ...]:
    if text is None:
        return default
    out = []
    for item in _items(option, text):
        try:
            value = int(item)
        except ValueError:
            raise InputError(f"{option}: {item!r} is not a whole number") from None
        if value < lo or (hi is not None and value > hi):
            bounds = f"{lo}..{hi}" if hi is not None else f"at least {lo}"
            raise InputError(f"{option}: {value} is out of range (expected {bounds})")
        out.append(value)
    return tuple(out)


def _names(option: str, text: str | None, default: tuple[str, ...], allowed: tuple[str, ...]) -> tuple[str, ...]:
    if text is None:
        return default
    items = _items(option, text)
    unknown = [i for i in items if i not in allowed]
    if unknown:
        raise InputError(f"{option}: unknown {', '.join(unknown)}; expected some of {', '.join(allowed)}")
    return tuple(items)


def train_settings(config: dict, s: SearchSettings) -> TrainSettings:
    """The TrainSettings of one trial's configuration (a checkpoint of it loads with load_checkpoint)."""
    architecture, layers = KINDS[config["kind"]]
    overrides = {"units": config["units"], "layers": layers, "head": (config["units"],) * config["head"],
                 "activation": config["activation"]}
    return TrainSettings(architecture=architecture, encoding=s.encoding, window=config["window"], stride=s.stride,
                         epochs=s.epochs, patience=s.patience, seed=s.seed, max_minutes=s.minutes, overrides=overrides)


def validation_ate(trained: Trained, pairs: list[TrajectoryPair]) -> tuple[float, float]:
    """Mean ATE (corrected, SLAM input) over `pairs`, from pose `window - 1` on, as in experiment.py."""
    from model.correction import correct_poses
    from model.gain import mean_ate

    start = trained.settings.window - 1
    fixed = [mean_ate(correct_poses(trained, p.slam, p.context), p.ground_truth, start) for p in pairs]
    slam = [mean_ate(p.slam, p.ground_truth, start) for p in pairs]
    return float(np.mean(fixed)), float(np.mean(slam))


def run_trial(config: dict, pairs: list[TrajectoryPair], settings: dict) -> dict:
    """One configuration: train, correct the validation trajectories, measure. Also Ray Tune's trainable body."""
    import torch

    from model.networks import parameter_count
    from model.splits import split_by_trajectory
    from model.training import train

    s = SearchSettings(**settings)
    torch.set_num_threads(max(1, int(s.cpus_per_trial)))
    train_p, val_p, _ = split_by_trajectory(pairs, s.seed)
    ts = train_settings(config, s)
    start = time.monotonic()
    trained = train(train_p, val_p, ts, progress=SILENT)
    # Scored on the network's whole correction (the trial's settings, gain 1), not the share fitted after.
    val, slam_val = validation_ate(replace(trained, settings=ts), val_p)
    return {"val_mean_ate": val, "slam_val_mean_ate": slam_val, "params": parameter_count(trained.model),
            "epochs": trained.metadata["epochs_run"], "best_val_mae": float(trained.metadata["best_val_mae"]),
            "seconds": round(time.monotonic() - start, 1)}


def search_trial(config: dict, pairs: list[TrajectoryPair], settings: dict) -> None:
    from ray import tune

    tune.report(run_trial(config, pairs, settings))


def check_inputs(pairs: list[TrajectoryPair], grid: Grid, s: SearchSettings) -> tuple[list, list, list]:
    from model.splits import split_by_trajectory

    if s.encoding not in ENCODINGS:
        raise InputError(f"--encoding: unknown {s.encoding!r}; expected one of {', '.join(ENCODINGS)}")
    for name, value in (("--stride", s.stride), ("--epochs", s.epochs), ("--patience", s.patience)):
        if value < 1:
            raise InputError(f"{name} must be at least 1, found {value}")
    if s.minutes is not None and not s.minutes > 0:
        raise InputError(f"--minutes must be positive, found {s.minutes}")
    if not s.cpus_per_trial > 0 or s.gpus_per_trial < 0:
        raise InputError(f"--cpus-per-trial must be positive and --gpus-per-trial not negative, found {s.cpus_per_trial} "
                         f"and {s.gpus_per_trial}")
    shortest = min(pairs, key=lambda p: len(p.slam))
    too_long = [w for w in grid.windows if w > len(shortest.slam)]
    if too_long:
        raise InputError(f"--windows: {', '.join(map(str, too_long))} longer than the shortest trajectory "
                         f"({shortest.name}, {len(shortest.slam)} poses)")
    try:
        return split_by_trajectory(pairs, s.seed)
    except ValueError as e:
        raise InputError(str(e)) from None


def run_search(dataset: Path, out: Path, grid: Grid, s: SearchSettings, address: str | None = None,
               verbose: int = 1) -> dict:
    """Every configuration of `grid` as a Ray Tune trial; ranked tables written to `out`."""
    from model.dataset import load_dataset

    checked_address(address)  # before the dataset is read
    pairs = load_dataset(dataset)
    if not pairs:
        raise InputError(f"{dataset}: the dataset has no trajectories")
    train_p, val_p, test_p = check_inputs(pairs, grid, s)
    # Ray's trial folders are written into the temporary folder too: `out` appears only when complete.
    with atomic_directory(Path(out).absolute(), SEARCH, [dataset]) as tmp:
        return _run_search(dataset, tmp, pairs, (train_p, val_p, test_p), grid, s, address, verbose)


def _run_search(dataset: Path, out: Path, pairs: list, split: tuple, grid: Grid, s: SearchSettings, address: str | None,
                verbose: int) -> dict:
    import ray
    from ray import tune

    train_p, val_p, test_p = split
    with ray_session(address, num_cpus=_cpus(), include_dashboard=False, log_to_driver=verbose > 0):
        wall = time.monotonic()
        space = {"kind": tune.grid_search(list(grid.kinds)), "units": tune.grid_search(list(grid.units)),
                 "window": tune.grid_search(list(grid.windows)), "head": tune.grid_search(list(grid.heads)),
                 "activation": tune.grid_search(list(grid.activations))}
        trainable = tune.with_resources(tune.with_parameters(search_trial, pairs=pairs, settings=asdict(s)),
                                        {"cpu": s.cpus_per_trial, "gpu": s.gpus_per_trial})
        tuner = tune.Tuner(trainable, param_space=space,
                           tune_config=tune.TuneConfig(metric="val_mean_ate", mode="min", num_samples=1),
                           run_config=tune.RunConfig(name=TRIALS_FOLDER, storage_path=str(out), verbose=verbose))
        grid_results = tuner.fit()
        cluster = {k: v for k, v in ray.cluster_resources().items() if k in ("CPU", "GPU")}
    rows, failed = [], []
    for r in grid_results:
        cfg = {k: r.config[k] for k in ("kind", "units", "window", "head", "activation")}
        if r.error is not None or "val_mean_ate" not in (r.metrics or {}):
            failed.append({**cfg, "error": " ".join(str(r.error).split())[:300]})
            continue
        m = r.metrics
        rows.append({"kind": cfg["kind"], "layers": KINDS[cfg["kind"]][1], "units": cfg["units"], "window": cfg["window"],
                     "head": cfg["head"], "activation": cfg["activation"], "params": int(m["params"]),
                     "val_mean_ate": float(m["val_mean_ate"]), "slam_val_mean_ate": float(m["slam_val_mean_ate"]),
                     "epochs": int(m["epochs"]), "seconds": float(m["seconds"])})
    rows.sort(key=lambda r: (not math.isfinite(r["val_mean_ate"]), r["val_mean_ate"]))
    rows = [{"rank": k + 1, **r} for k, r in enumerate(rows)]
    results = {"dataset": str(dataset), "grid": asdict(grid), "configurations": grid.size(), "settings": asdict(s),
               "split": {"train": [p.name for p in train_p], "validation": [p.name for p in val_p],
                         "test (not used)": [p.name for p in test_p]},
               "ray": {"version": ray.__version__, "address": address or "local", "cluster_resources": cluster},
               "wall_seconds": round(time.monotonic() - wall, 1), "trials": rows, "failed": failed}
    write_outputs(out, results)
    return results


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def write_outputs(out: Path, results: dict) -> None:
    from slam.io.formats import to_json
    from slam.io.outputs import atomic_write_text

    buf = io.StringIO()
    w = csv.DictWriter(buf, COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(results["trials"])
    atomic_write_text(out / "search.csv", buf.getvalue())
    atomic_write_text(out / "search.md", markdown(results))
    atomic_write_text(out / "search.json", to_json(results))


def markdown(results: dict) -> str:
    s = results["settings"]
    budget = f"{s['minutes']} min" if s["minutes"] else "none"
    lines = [f"**Architecture search: {len(results['trials'])} of {results['configurations']} configurations ranked by "
             f"validation mean ATE (m)**", "",
             f"Dataset {results['dataset']}; validation trajectories {', '.join(results['split']['validation'])}; "
             f"encoding {s['encoding']}, stride {s['stride']}, at most {s['epochs']} epochs (patience {s['patience']}), "
             f"budget per trial {budget}, seed {s['seed']}; Ray {results['ray']['version']}, "
             f"{results['wall_seconds']} s wall time.", "",
             "| rank | kind | layers | units | window | head | activation | params | val mean ATE | SLAM val mean ATE "
             "| epochs | seconds |", "|" + " --- |" * len(COLUMNS)]
    for r in results["trials"]:
        lines.append(f"| {r['rank']} | {r['kind']} | {r['layers']} | {r['units']} | {r['window']} | {r['head']} | "
                     f"{r['activation']} | {r['params']:,} | {r['val_mean_ate']:.4f} | {r['slam_val_mean_ate']:.4f} | "
                     f"{r['epochs']} | {r['seconds']:.1f} |")
    if results["failed"]:
        lines += ["", f"{len(results['failed'])} trial(s) failed:"]
        lines += [f"- {f['kind']} units {f['units']} window {f['window']} head {f['head']} {f['activation']}: {f['error']}"
                  for f in results["failed"]]
    lines += ["", "head: dense layers (as wide as the LSTM) before the dense 3 sigmoid output. The SLAM input's mean ATE "
              "depends on the window because the first window - 1 poses of each trajectory are not scored."]
    return "\n".join(lines) + "\n"
