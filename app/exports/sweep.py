"""`slamscope sweep`'s outputs: DIR/sweep.csv (a row per value), DIR/sweep.json (the rows, the best
value by each curve, why a curve is missing) and DIR/sweep.png (the curves, the best values marked)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

from slam.core.progress import SILENT, Progress
from slam.io.formats import to_json
from slam.io.outputs import OutputKind, atomic_directory, check_output, register_output
from slam.io.runfolder import open_run
from slam.pipeline import RunSettings, apply_run_preset, open_run_sequence, run_sequence, run_settings_from_dict
from slam.sweep import COLUMNS, PARAMETERS, Sweep, sweep, values_of

SWEEP = register_output(OutputKind("sweep", "a sweep", ("sweep.json", "sweep.csv")))
LABELS = {"assoc-threshold": "association threshold (m)", "gate": "Mahalanobis gate (chi², 2 dof)",
          "odometry-scale": "odometry noise ×", "measurement-scale": "measurement noise ×",
          "min-confidence": "detection confidence", "cluster-tolerance": "cluster tolerance (m)",
          "miss-rate": "simulated miss rate", "box-jitter": "simulated box jitter (px)"}


def sweep_to(target: Path, flag: str, values: list[float], out: Path, preset: str | None = None,
             cache_dir: Path | None = None, workers: int | None = None, address: str | None = None,
             progress: Progress = SILENT) -> Sweep:
    """The sweep of `flag` over `values` on a sequence or a run folder (its settings and sequence),
    written to `out` atomically."""
    check_output(out, SWEEP, [target])
    if (target / "settings.json").is_file() and (target / "estimate.txt").is_file():
        run = open_run(target)
        base, sequence = run_settings_from_dict(run.settings), run_sequence(run)
    else:
        base = RunSettings()
        if preset:
            apply_run_preset(base, preset)
        sequence = open_run_sequence(target, base)
    if flag == "gate" and not base.association.mahalanobis:
        base.association.mahalanobis = True  # the gate is the Mahalanobis association's threshold
    result = sweep(sequence, base, flag, values, cache_dir, workers, address, progress)
    write_sweep(result, out, [target, sequence.path])
    return result


def write_sweep(result: Sweep, out: Path, inputs: list) -> None:
    table = io.StringIO()
    writer = csv.DictWriter(table, fieldnames=list(COLUMNS), lineterminator="\n")
    writer.writeheader()
    for row in result.rows:
        writer.writerow({k: ("" if v is None else v) for k, v in row.as_dict().items()})
    summary = {"parameter": result.flag, "setting": ".".join(PARAMETERS[result.flag][0]), "alignment": result.alignment,
               "best": result.best(), "missing": result.missing, "rows": [r.as_dict() for r in result.rows]}
    with atomic_directory(out, SWEEP, inputs) as tmp:
        (tmp / "sweep.csv").write_text(table.getvalue())
        (tmp / "sweep.json").write_text(to_json(summary))
        plot(result, tmp / "sweep.png")


def plot(result: Sweep, path: Path) -> None:
    """The curves in three panels (error, association, counts), each best value marked."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = [r.value for r in result.rows]
    best = result.best()
    panels = 3 if result.truth else 2
    fig, axes = plt.subplots(panels, 1, figsize=(7, 2.6 * panels), sharex=True, constrained_layout=True)
    ax = axes[0]
    ax.plot(x, values_of(result.rows, "slam_ate_mean"), "o-", label="SLAM mean ATE")
    if result.truth:
        ax.plot(x, values_of(result.rows, "landmark_error_mean"), "s-", label="landmark error (mean)")
    _mark(ax, best, ("slam_ate_mean", "landmark_error_mean"))
    ax.set_ylabel("metres")
    ax.legend(fontsize=8)
    if result.truth:
        ax = axes[1]
        ax.plot(x, values_of(result.rows, "association_precision"), "o-", label="precision of matches")
        ax.plot(x, values_of(result.rows, "association_recall"), "s-", label="recall of matches")
        _mark(ax, best, ("association_f1",))
        ax.set_ylim(0, 1.05)
        ax.legend(fontsize=8)
    ax = axes[-1]
    ax.plot(x, values_of(result.rows, "landmarks"), "o-", label="landmarks")
    if result.truth:
        ax.plot(x, values_of(result.rows, "merges"), "^-", label="merges")
        ax.plot(x, values_of(result.rows, "splits"), "v-", label="splits")
    ax.set_xlabel(LABELS[result.flag])
    ax.legend(fontsize=8)
    if result.missing:
        fig.suptitle(result.missing, fontsize=7, wrap=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mark(ax, best: dict[str, float], keys: tuple[str, ...]) -> None:
    styles = {"slam_ate_mean": ("tab:blue", "best ATE"), "landmark_error_mean": ("tab:orange", "best landmark error"),
              "association_f1": ("tab:green", "best association (F1)")}
    for key in keys:
        if key in best:
            colour, label = styles[key]
            ax.axvline(best[key], color=colour, linestyle="--", linewidth=1, label=f"{label}: {best[key]:g}")
