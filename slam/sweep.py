"""A sweep of one live value (the association threshold, a noise scale, the confidence, the cluster
tolerance, the simulated detector's miss rate or jitter): the exact solve (`slam.backend.solve`, what
`slamscope run` writes) at each value over the cached front-end, scored as a run is (mean ATE,
landmarks, their error against the true objects, the association decisions against the truth), so
that a value is chosen by looking at the curves. Only what the value changes is re-run: a back-end
value re-solves the one front-end, a front-end value re-runs the front-end from the live pass
(slam.live) first. The association threshold, the value swept most, goes in rising order through a
resumable solver per worker (slam.backend.solver: each value resumed where its decisions part from
the last one that worker solved, the same answer bit for bit). The solves run on every core here, or
as tasks on a Ray cluster."""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from slam.backend.solve import solve
from slam.backend.solver import Solver
from slam.core.errors import InputError
from slam.core.progress import SILENT, Progress
from slam.core.sequence import Sequence
from slam.core.types import FrontEnd, Solution
from slam.eval.association import association_score, has_truth
from slam.eval.report import alignment_for, landmark_errors, trajectory_errors
from slam.limits import SWEEP_PARAMETERS as PARAMETERS
from slam.pipeline import RunSettings, frontend_for

if TYPE_CHECKING:
    from slam.live import LiveFrontEnd

COLUMNS = ("value", "slam_ate_mean", "landmarks", "landmark_error_mean", "association_precision", "association_recall",
           "merges", "splits")
MAX_VALUES = 200


def parse_range(text: str, flag: str) -> list[float]:
    """START:STOP:STEP (STOP included where a step lands on it) or a comma-separated list, checked
    against the parameter's range; one InputError naming the flag otherwise."""
    low, high = PARAMETERS[flag][1]
    try:
        if ":" in text:
            start, stop, step = (float(v) for v in text.split(":"))
            if not (math.isfinite(start) and math.isfinite(stop) and math.isfinite(step)) or step <= 0 or stop < start:
                raise ValueError
            count = int(math.floor((stop - start) / step + 1e-9)) + 1
            if count > MAX_VALUES:
                raise InputError(f"--{flag} {text!r}: {count} values; expected at most {MAX_VALUES}")
            values = [round(start + k * step, 10) for k in range(count)]
        else:
            values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"--{flag} {text!r}: expected START:STOP:STEP (STOP >= START, STEP > 0) or a list "
                         "of values, e.g. 0.1:3.0:0.1") from None
    bad = [v for v in values if not (math.isfinite(v) and low <= v <= high)]
    if not values or bad:
        raise InputError(f"--{flag} {text!r}: expected values within {low:g}-{high:g}, found {bad[0] if bad else 'none'}")
    return values


def settings_at(base: RunSettings, flag: str, value: float) -> RunSettings:
    """`base` with the swept value in its home."""
    (stage, name), _, _ = PARAMETERS[flag]
    return replace(base, **{stage: replace(getattr(base, stage), **{name: value})})


@dataclass
class SweepRow:
    value: float
    slam_ate_mean: float | None
    landmarks: int
    landmark_error_mean: float | None
    association_precision: float | None
    association_recall: float | None
    merges: int | None
    splits: int | None

    def as_dict(self) -> dict:
        return {c: getattr(self, c) for c in COLUMNS}

    @property
    def association_f1(self) -> float | None:
        p, r = self.association_precision, self.association_recall
        return None if p is None or r is None or p + r == 0 else 2 * p * r / (p + r)


@dataclass
class Sweep:
    flag: str
    rows: list[SweepRow]
    truth: bool  # whether the sequence knows its true objects (a simulated one)
    alignment: str

    def best(self) -> dict[str, float]:
        """The best value by each curve: the lowest mean ATE and landmark error, the highest F1 of the
        association's precision and recall (where there is truth)."""
        out = {}
        for key, pick in (("slam_ate_mean", min), ("landmark_error_mean", min), ("association_f1", max)):
            scored = [(getattr(r, key), r.value) for r in self.rows if getattr(r, key) is not None]
            if scored:
                out[key] = pick(scored)[1] if pick is min else max(scored)[1]
        return out

    @property
    def missing(self) -> str | None:
        """Why the truth's curves are missing, where they are."""
        if self.truth:
            return None
        return ("the sequence has no true objects (a real recording): the landmark error and the association's "
                "precision, recall, merges and splits need the simulator's truth")


def sweep(sequence: Sequence, base: RunSettings, flag: str, values: list[float], cache_dir: Path | None,
          workers: int | None = None, address: str | None = None, progress: Progress = SILENT) -> Sweep:
    """The exact solve at each value of `flag`, scored (see the module), over the sequence's front-end."""
    frontend = frontend_for(sequence, base, cache_dir, progress)
    live = None
    if PARAMETERS[flag][2]:
        from slam.live import LiveFrontEnd

        live = LiveFrontEnd(sequence, base, frontend, cache_dir)
    return sweep_over(frontend, sequence, base, flag, values, live, workers, address, progress)


def sweep_over(frontend: FrontEnd, sequence: Sequence, base: RunSettings, flag: str, values: list[float],
               live: LiveFrontEnd | None = None, workers: int | None = None, address: str | None = None,
               progress: Progress = SILENT, cancel: threading.Event | None = None) -> Sweep:
    """`sweep` over a front-end already made (the app's), a front-end value re-run from `live` where it
    covers it; `cancel` set stops it after the values solved so far (the rows it has)."""
    align = alignment_for(sequence, base.align, frontend.odometry_source)
    cancel = cancel or threading.Event()
    workers = workers or os.cpu_count() or 1
    if flag == "assoc-threshold" and not base.association.mahalanobis and not address:
        rows = _thresholds_here(base, lean(frontend), values, align, sequence.world, workers, progress, cancel)
        return Sweep(flag, rows, has_truth(frontend.records), align)
    frontends = _frontends(sequence, base, flag, values, frontend, live, progress)
    jobs = [(settings_at(base, flag, v), lean(f)) for v, f in zip(values, frontends, strict=True)]
    if address:
        rows = _on_ray(jobs, align, sequence.world, address, progress)
    else:
        rows = _here(jobs, align, sequence.world, workers, progress, cancel)
    rows = [replace(r, value=v) for r, v in zip(rows, values, strict=False)]
    return Sweep(flag, rows, has_truth(frontend.records), align)


def _frontends(sequence: Sequence, base: RunSettings, flag: str, values: list[float], frontend: FrontEnd,
               live: LiveFrontEnd | None, progress: Progress) -> list[FrontEnd]:
    """The front-end each value solves over: the one front-end for a back-end value; for a front-end
    value, the front-end at that value, re-run from the live pass (slam.live) where it covers it, else
    made (and cached) as a run's."""
    if not PARAMETERS[flag][2]:
        return [frontend] * len(values)
    out = []
    with progress.step("front-ends", len(values), "value") as advance:
        for v in values:
            settings = settings_at(base, flag, v)
            covered = live is not None and live.covers(settings)
            out.append(live.rerun(settings) if covered else frontend_for(sequence, settings, live.cache_dir if live else None))
            advance()
    return out


def lean(frontend: FrontEnd) -> FrontEnd:
    """The front-end without its clusters' points (what the solve and its scores never read), so that a
    worker process or a Ray task is sent kilobytes, not the clouds."""
    empty = np.zeros((0, 3), np.float32)
    records = [replace(r, clusters=[None if c is None else replace(c, points=empty) for c in r.clusters])
               for r in frontend.records]
    return FrontEnd(records, frontend.settings, frontend.key)


def solved_row(settings: RunSettings, frontend: FrontEnd, align: str, world: dict | None) -> SweepRow:
    """One value's exact solve, scored as the run's metrics.json scores it."""
    return scored_row(solve(frontend, settings.association, settings.backend), align, world)


def scored_row(solution: Solution, align: str, world: dict | None) -> SweepRow:
    """A solution scored as the run's metrics.json scores it (its value filled in by the caller)."""
    errors = trajectory_errors(solution, align)
    landmarks = landmark_errors(solution, world) if align == "none" else None
    scored = association_score(solution.records)
    return SweepRow(float("nan"), errors["slam"].stats.mean if "slam" in errors else None, len(solution.landmarks),
                    landmarks["mean"] if landmarks else None,
                    None if scored is None else scored.precision, None if scored is None else scored.recall,
                    None if scored is None else scored.merges, None if scored is None else scored.splits)


# A worker process's resumable solver for a threshold sweep (made once per process by _start_solver).
_solver: Solver | None = None


def _start_solver(settings: RunSettings, frontend: FrontEnd) -> None:
    global _solver
    _solver = Solver(frontend, settings.association, settings.backend)


def _threshold_row(threshold: float, align: str, world: dict | None) -> SweepRow:
    """The exact solve at `threshold` by this process's solver, resumed from the last value it solved."""
    assert _solver is not None, "_start_solver first"
    return replace(scored_row(_solver.solve(threshold, pose_covariances=False), align, world), value=threshold)


def _thresholds_here(base: RunSettings, frontend: FrontEnd, values: list[float], align: str, world: dict | None,
                     workers: int, progress: Progress, cancel: threading.Event) -> list[SweepRow]:
    """A threshold sweep: the values in rising order, each worker's solver resuming from the value it
    solved before (two workers take every other value: each change is still a small one); the rows in
    the order of `values`, as many as were solved before `cancel`."""
    order = sorted(range(len(values)), key=lambda k: values[k])
    solved = _solved_rows(_threshold_row, [(values[k], align, world) for k in order], 1 if len(values) <= 2 else workers,
                          progress, cancel, _start_solver, (base, frontend))
    rows = dict(zip(order, solved, strict=False))
    return [rows[k] for k in range(len(values)) if k in rows]  # cancelled: the values solved so far


def _here(jobs: list[tuple[RunSettings, FrontEnd]], align: str, world: dict | None, workers: int,
          progress: Progress, cancel: threading.Event) -> list[SweepRow]:
    # Each value's front-end goes with its job.
    return _solved_rows(solved_row, [(s, f, align, world) for s, f in jobs], workers, progress, cancel)


def _solved_rows(call: Callable[..., SweepRow], calls: list[tuple], workers: int, progress: Progress,
                 cancel: threading.Event, initializer: Callable[..., None] | None = None,
                 initargs: tuple = ()) -> list[SweepRow]:
    """`call(*args)` for each of `calls` in turn, here or on `workers` spawned processes (the app has
    threads of its own), each set up first by `initializer(*initargs)`; the rows in the order of
    `calls`, as many as were made before `cancel`."""
    out: list[SweepRow] = []
    with progress.step("sweep", len(calls), "value") as advance:
        if workers <= 1 or len(calls) <= 1:
            if initializer is not None:
                initializer(*initargs)
            for args in calls:
                if cancel.is_set():
                    break
                out.append(call(*args))
                advance()
            return out
        with ProcessPoolExecutor(min(workers, len(calls)), mp_context=get_context("spawn"),
                                 initializer=initializer, initargs=initargs) as pool:
            futures = [pool.submit(call, *args) for args in calls]
            for future in futures:
                if cancel.is_set():
                    for f in futures:
                        f.cancel()
                    break
                out.append(future.result())
                advance()
    return out


def _on_ray(jobs: list[tuple[RunSettings, FrontEnd]], align: str, world: dict | None, address: str,
            progress: Progress) -> list[SweepRow]:
    """The solves as tasks on a Ray cluster (`address`: auto, ray://HOST:10001; slamscope installed on its nodes)."""
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(address=address, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=1)(solved_row)
        refs = [task.remote(s, f, align, world) for s, f in jobs]
        out = []
        with progress.step("sweep", len(jobs), "value") as advance:
            for ref in refs:
                out.append(ray.get(ref))
                advance()
        return out
    finally:
        if started:
            ray.shutdown()


def values_of(rows: list[SweepRow], column: str) -> np.ndarray:
    """A column as floats (nan where there is none), for plots."""
    return np.array([np.nan if getattr(r, column) is None else float(getattr(r, column)) for r in rows])
