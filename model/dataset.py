"""`slamscope dataset`: simulate trajectories, run the semantic SLAM on each, keep (SLAM estimate,
ground truth) pairs with the parameters that made them."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from slam.core.errors import InputError
from slam.core.progress import TERMINAL, Progress
from slam.eval.metrics import position_errors
from slam.io.formats import read_json, to_json
from slam.io.outputs import OutputKind, atomic_directory, check_output, register_output

DATASET = register_output(OutputKind("dataset", "a dataset", ("dataset.json",)))

# What a SLAM run knows at each frame besides its poses, kept where the dataset recorded it (the
# corrector's optional context inputs, model.windows.CONTEXT_WIDTHS): the wheel odometry's poses
# (N,3), how many landmarks the frame observed (N,), iSAM2's marginal standard deviation of x, y,
# theta after the last frame (N,3).
CONTEXT = ("odometry", "observed", "marginal")


@dataclass
class TrajectoryPair:
    """One trajectory: frame times, the SLAM estimate and the ground truth, planar (N,3), and the
    run's context where it was recorded (see CONTEXT)."""

    name: str
    stamps: np.ndarray
    slam: np.ndarray
    ground_truth: np.ndarray
    params: dict
    context: dict[str, np.ndarray] = field(default_factory=dict)

    def save(self, folder: Path) -> None:
        np.savez(folder / f"{self.name}.npz", stamps=self.stamps, slam=self.slam, ground_truth=self.ground_truth,
                 **self.context)

    def part(self, lo: int, hi: int, name: str, params: dict | None = None) -> TrajectoryPair:
        """Poses lo..hi-1 as a pair of their own (views, not copies), with their context."""
        return TrajectoryPair(name, self.stamps[lo:hi], self.slam[lo:hi], self.ground_truth[lo:hi],
                              self.params if params is None else params, {k: v[lo:hi] for k, v in self.context.items()})

    @classmethod
    def load(cls, folder: Path, name: str, params: dict) -> TrajectoryPair:
        path = folder / f"{name}.npz"
        try:
            with np.load(path) as z:
                context = {k: z[k] for k in CONTEXT if k in z.files}
                return cls(name, z["stamps"], z["slam"], z["ground_truth"], params, context)
        except (OSError, KeyError, ValueError) as e:
            raise InputError(f"{path}: not a trajectory pair ({e})") from None


def simulate_pairs(job: dict) -> list[TrajectoryPair]:
    """Simulate in memory (no images written), run the front-end and iSAM2, return the pair; with
    job["self_calibrate"] its SLAM self-calibrates the wheels (slam.backend.calibration), and with
    job["plain"] too the plain SLAM's pair of the same front-end follows it; with job["true_calibration"]
    the SLAM is plain, of the odometry corrected by the simulator's own wheel scales (the wheels' exact
    calibration: a reference for any estimated one, never a result)."""
    from slam.backend.solve import solve
    from slam.eval.association import association_score
    from slam.pipeline import RunSettings, apply_run_preset, frontend_for
    from slam.sim.simulate import SimulatedSequence, SimulationSettings, apply_simulation_preset

    settings = SimulationSettings(world=job["world"], trajectory=job["trajectory"], frames=job["frames"], seed=job["seed"],
                                  trajectory_from=job.get("trajectory_from"))
    run_settings = RunSettings()
    if job.get("preset"):
        apply_simulation_preset(settings, job["preset"])
        apply_run_preset(run_settings, job["preset"])
    for key in ("wheelbase_error", "wheel_radius_error"):
        if job.get(key) is not None:
            setattr(settings.odometry_noise, key, job[key])
    for key, value in job.get("error_sources", {}).items():  # slam.sim.odometry's stateful and non-linear ones
        setattr(settings.odometry_noise, key, value)
    # One ray-casting thread: each trajectory is one process's (or Ray task's) work, and they fill the cores.
    sequence = SimulatedSequence(settings, job.get("render_step", 1), threads=1)
    run_settings.detector.seed = job["seed"]
    frontend = frontend_for(sequence, run_settings, cache_dir=Path(job["cache_dir"]) if job.get("cache_dir") else None)
    calibrated = replace(run_settings.backend, self_calibrate=True, **job.get("calibration", {}))
    backends = [calibrated] if job.get("self_calibrate") else []
    if not backends or job.get("plain"):
        backends.append(run_settings.backend)
    true_calibration = None
    if job.get("true_calibration"):  # the wheels' exact calibration applied to the odometry: a reference
        frontend, true_calibration = true_calibrated(frontend, settings.odometry_noise)
    pairs, plain = [], []

    def plain_solution():  # plain SLAM's, solved once: the plain pair's, and the guard's where it is not applied
        if not plain:
            plain.append(solve(frontend, run_settings.association, run_settings.backend))
        return plain[0]

    for backend in backends:
        solution = (solve(frontend, run_settings.association, backend, plain=plain_solution if job.get("plain") else None)
                    if backend.self_calibrate else plain_solution())
        params = {"simulation": settings.as_dict(), "detector": frontend.settings["detector"],
                  "association": solution.settings["associator"], "landmarks": len(solution.landmarks),
                  "render_step": sequence.render_step}
        if backend.self_calibrate:
            params["backend"] = {k: solution.settings["backend"][k] for k in ("self_calibrate", "calibration_estimate")}
        if true_calibration is not None:
            params["true_calibration"] = true_calibration
        scored = association_score(solution.records)  # its decisions against the simulator's truth
        if scored is not None:
            params["association_truth"] = scored.as_dict()
        pairs.append(TrajectoryPair(job["name"], sequence.stamps, solution.trajectory, sequence.ground_truth, params,
                                    run_context(solution.records, solution.pose_covariances)))
    return pairs


def true_calibrated(frontend, noise) -> tuple:
    """A simulated front-end (slam.core.types.FrontEnd) with its odometry corrected by its wheels' true scales
    (slam.sim.odometry.true_calibration of `noise`, an OdometryNoise), and those scales; refused where its
    wheels' error is not one constant scale (an error source on)."""
    from slam.backend.calibration import calibrated_odometry
    from slam.sim.odometry import true_calibration

    scales = true_calibration(noise.as_dict())
    if scales is None:
        raise ValueError("true_calibration: these wheels' error is not one constant scale (an error source is on)")
    odometry = calibrated_odometry(np.array([r.odometry for r in frontend.records]),
                                   (scales["distance_scale"], scales["turn_scale"]))
    records = [replace(r, odometry=o) for r, o in zip(frontend.records, odometry, strict=True)]
    return replace(frontend, records=records), scales


def run_context(records, pose_covariances: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """The CONTEXT of a solved run from its records (a slam.pipeline.Solution's, or a run folder's) and
    its poses' marginal covariances where it has them (iSAM2's; a batch re-solve computes none)."""
    context = {"odometry": np.array([r.odometry for r in records], dtype=np.float64),
               "observed": np.array([len(r.associations) for r in records], dtype=np.float64)}
    if pose_covariances is not None and len(pose_covariances) == len(records):
        context["marginal"] = np.sqrt(np.clip(np.diagonal(pose_covariances, axis1=1, axis2=2), 0.0, None))
    return context


def run_folder_context(run, poses: int) -> dict[str, np.ndarray]:
    """run_context of a run folder (slam.io.runfolder.Run): its records and pose_covariances.npy, for
    its estimate of `poses` poses (refused unless it has one per frame: the context is frame by frame)."""
    if poses != len(run.records):
        raise InputError(f"{run.path / 'estimate.txt'}: {poses} poses for the run's {len(run.records)} frames; a model "
                         "with context inputs reads the run's context frame by frame")
    path = run.path / "pose_covariances.npy"
    try:
        covariances = np.load(path) if path.is_file() else None
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: not the run's pose covariances ({e})") from None
    return run_context(run.records, covariances)


def build_dataset(out: Path, world: str, count: int, frames: int, seed: int, trajectory: str = "loop",
                  workers: int = 2, progress: Progress = TERMINAL, trajectory_from: list[str] | None = None,
                  odometry_errors: tuple[float | None, float | None] = (None, None),
                  preset: str | None = None, render_step: int | None = None,
                  address: str | None = None, self_calibrate: bool = False,
                  plain_out: Path | None = None, cache_dir: Path | None = None,
                  error_sources: dict[str, float] | None = None,
                  calibration: dict[str, object] | None = None, true_calibration: bool = False) -> list[TrajectoryPair]:
    """`count` trajectories with seeds seed, seed+1, ... ("mixed": loop and random in turn), run on
    `workers` processes, or as Ray tasks on the cluster at `address`; written atomically to `out`.
    `render_step`: a ray per k x k pixels (default slam.sim.render.FAST_RENDER_STEP; 1: the full render);
    `self_calibrate`: SLAM self-calibrates the wheels, and `plain_out` gets the plain SLAM of the same
    front-ends (a dataset of its own); `cache_dir`: the front-ends are cached there (slam.io.cache);
    `error_sources`: OdometryNoise's error sources beyond the calibration, by field; `calibration`: with
    `self_calibrate`, back-end settings of the self-calibration other than the defaults (e.g.
    calibration_kernel, calibration_significance), for its ablations; `true_calibration`: the plain SLAM
    of the odometry corrected by the simulated wheels' true scales, their exact calibration
    (a reference for self-calibration's table; not with `self_calibrate` or `error_sources`, whose
    wheels no constant scale corrects)."""
    if true_calibration and (self_calibrate or error_sources):
        raise ValueError("true_calibration is plain SLAM of constant wheel errors: not with self_calibrate or error_sources")
    from slam.sim.render import FAST_RENDER_STEP

    render_step = FAST_RENDER_STEP if render_step is None else render_step

    inputs = [*(trajectory_from or []), world if world.endswith(".json") else None]
    check_output(out, DATASET, inputs)  # before the minutes of simulation, not after
    if plain_out is not None:
        check_output(plain_out, DATASET, [*inputs, out])
    # Only the options asked for go into the jobs: those of every other dataset stay as they were.
    options = {**({"self_calibrate": True, **({"plain": True} if plain_out is not None else {}),
                   **({"calibration": dict(calibration)} if calibration else {})} if self_calibrate else {}),
               **({"cache_dir": str(Path(cache_dir).resolve())} if cache_dir is not None else {}),
               **({"error_sources": dict(error_sources)} if error_sources else {}),
               **({"true_calibration": True} if true_calibration else {})}
    jobs = dataset_jobs(world, count, frames, seed, trajectory, odometry_errors, preset, render_step, options,
                        trajectory_from)
    made: list[list[TrajectoryPair]] = []
    if address:
        made = ray_pairs(jobs, address, progress)
    else:
        with get_context("spawn").Pool(max(1, workers)) as pool, progress.step("dataset", len(jobs), "trajectory") as advance:
            for pairs in pool.imap(simulate_pairs, jobs):
                made.append(pairs)
                advance()
            pool.close()  # and joined: a pool only terminated leaves semaphores the resource tracker warns of
            pool.join()
    meta = {"generator": "slamscope dataset", "world": world, "trajectory": trajectory, "frames": frames, "seed": seed,
            "trajectory_from": trajectory_from, "preset": preset, "render_step": render_step}
    write_dataset(out, [m[0] for m in made], {**meta, **({"self_calibrate": True} if self_calibrate else {})}, inputs)
    if plain_out is not None:
        write_dataset(plain_out, [m[1] for m in made], meta, inputs)
    return [m[0] for m in made]


def dataset_jobs(world: str, count: int, frames: int, seed: int, trajectory: str,
                 odometry_errors: tuple[float | None, float | None], preset: str | None, render_step: int,
                 options: dict, trajectory_from: list[str] | None = None) -> list[dict]:
    """build_dataset's jobs (simulate_pairs' input), one a trajectory, each with `options`; with
    `trajectory_from`, its real paths in turn."""
    kinds = ["loop", "random"] if trajectory == "mixed" else [trajectory]
    jobs = [{"name": f"{world}-{kinds[k % len(kinds)]}-seed{seed + k}", "world": world, "trajectory": kinds[k % len(kinds)],
             "frames": frames, "seed": seed + k, "wheelbase_error": odometry_errors[0],
             "wheel_radius_error": odometry_errors[1], "preset": preset, "render_step": render_step, **options}
            for k in range(count)]
    for k, job in enumerate(jobs if trajectory_from else []):  # real paths (e.g. TUM ground truths), each with its seeds
        source = trajectory_from[k % len(trajectory_from)]
        job["trajectory_from"] = source
        job["name"] = f"{world}-{Path(source).stem.split('-')[0]}-seed{job['seed']}"
    return jobs


def ray_pairs(jobs: list[dict], address: str, progress: Progress = TERMINAL) -> list[list[TrajectoryPair]]:
    """simulate_pairs of each job as a Ray task (one CPU each) on the cluster at `address` (e.g. auto,
    ray://host:10001, or local: a new Ray on this machine), in the jobs' order. The nodes need
    slamscope installed, and any world or trajectory file at the same path."""
    import ray

    from model.cluster import ray_session

    with ray_session(address, log_to_driver=progress.bar, include_dashboard=False):
        task = ray.remote(num_cpus=1)(simulate_pairs)
        refs = [task.remote(job) for job in jobs]
        order = {ref: k for k, ref in enumerate(refs)}
        done: dict[int, list[TrajectoryPair]] = {}
        pending = list(refs)
        with progress.step("dataset", len(jobs), "trajectory") as advance:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1)
                try:
                    done[order[ready[0]]] = ray.get(ready[0])
                except ray.exceptions.RayTaskError as e:  # bad input: its one line, not the remote traceback
                    raise (e.cause if isinstance(e.cause, InputError) else e) from None
                advance()
        return [done[k] for k in range(len(jobs))]


def write_dataset(out: Path, pairs: list[TrajectoryPair], meta: dict, inputs: list[str | Path] | None = None) -> None:
    """The pairs and dataset.json (`meta` plus each trajectory's name and parameters), atomically."""
    with atomic_directory(out, DATASET, inputs or []) as tmp:
        for p in pairs:
            p.save(tmp)
        (tmp / "dataset.json").write_text(to_json({**meta, "trajectories": [{"name": p.name, "params": p.params}
                                                                            for p in pairs]}))


def load_dataset(folder: str | Path) -> list[TrajectoryPair]:
    folder = Path(folder)
    meta = read_json(folder / "dataset.json")
    try:
        return [TrajectoryPair.load(folder, t["name"], t.get("params", {})) for t in meta["trajectories"]]
    except (KeyError, TypeError):
        raise InputError(f"{folder / 'dataset.json'}: expected a 'trajectories' list of names") from None


def summary(pairs: list[TrajectoryPair]) -> str:
    rows = []
    for p in pairs:
        err = position_errors(p.slam[:, :2], p.ground_truth[:, :2])  # no alignment: both in the world frame
        rows.append(f"{p.name}: {len(p.stamps)} poses, SLAM mean ATE {err.mean():.3f} m")
    return "\n".join(rows)


