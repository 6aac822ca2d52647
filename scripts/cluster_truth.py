"""Where the front-end's ranges go wrong, against the simulator's truth (issue 19 §2): per object
class, the observations whose cluster is the object itself (the majority instance id of its pixels)
and those whose cluster is something else (the wall or floor behind a thin object), with the range
error of each against the object's centre seen from the true pose. Why self-calibration's landmark
factors take Cauchy's kernel (slam.backend.calibration).

Usage: .venv/bin/python scripts/cluster_truth.py [--seed 10302] [--frames 450] [--trajectory loop]
       [--render-step 1]  (paper-room, --preset paper, correct wheels)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def paper_room_frontend(seed: int, frames: int, trajectory: str, render_step: int, cache_dir: Path | None = None,
                        wheel_errors: tuple[float, float] = (0.0, 0.0)):
    """A paper-room drive (--preset paper) with these wheel errors (wheelbase, radius; default none: correct
    wheels), and its front-end: (sequence, run settings, front-end)."""
    from slam.pipeline import RunSettings, apply_run_preset, frontend_for
    from slam.sim.simulate import SimulatedSequence, SimulationSettings, apply_simulation_preset

    settings = SimulationSettings(world="paper-room", trajectory=trajectory, frames=frames, seed=seed)
    run_settings = RunSettings()
    apply_simulation_preset(settings, "paper")
    apply_run_preset(run_settings, "paper")
    settings.odometry_noise.wheelbase_error, settings.odometry_noise.wheel_radius_error = wheel_errors
    sequence = SimulatedSequence(settings, render_step, threads=1)
    run_settings.detector.seed = seed
    return sequence, run_settings, frontend_for(sequence, run_settings, cache_dir=cache_dir)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=10302)
    ap.add_argument("--frames", type=int, default=450)
    ap.add_argument("--trajectory", default="loop")
    ap.add_argument("--render-step", type=int, default=1, help="a ray per k x k pixels (1: the full render)")
    args = ap.parse_args(argv)
    sequence, _, frontend = paper_room_frontend(args.seed, args.frames, args.trajectory, args.render_step)
    objects = {o.id: o for o in sequence.world_model.objects}
    rows: dict[tuple[str, bool], list[float]] = {}
    for r in frontend.records:
        x, y, _ = sequence.poses[r.index]
        for o in r.observations:
            truth = r.detections[o.detection].instance
            if truth < 0:  # a false positive: no object to be near
                continue
            cluster = r.clusters[o.detection]
            centre = objects[truth]
            error = o.range - float(np.hypot(centre.x - x, centre.y - y))
            rows.setdefault((centre.label, cluster is not None and cluster.instance == truth), []).append(error)
    print(f"paper-room {args.trajectory} seed {args.seed}, {args.frames} frames, render step {args.render_step}, "
          "correct wheels: range minus the true range to the object's centre")
    for label in sorted({k[0] for k in rows}):
        total = sum(len(rows.get((label, own), [])) for own in (True, False))
        for own in (True, False):
            e = np.array(rows.get((label, own), []))
            what = "the object" if own else "not the object"
            if len(e):
                print(f"{label:10s} cluster is {what:15s} {len(e):4d} of {total:4d}: mean {e.mean():+.3f} m, "
                      f"median {np.median(e):+.3f} m, sd {e.std():.3f} m")


if __name__ == "__main__":
    main()
