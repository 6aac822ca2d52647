"""Where self-calibration's scale error comes from on one correct-wheels drive (issue 19 §2): the same
front-end solved with self-calibration applied always (the test's significance 0), with every
observation, without those whose cluster is not the detected object (the simulator's instance ids: the
wall behind a thin object), without boxes the image's edge cuts, and with one object class alone. If the
scales move back to 1 when a kind of observation is taken out, that kind is the cause. Dev seeds only.

Usage: .venv/bin/python scripts/self_calibration_bias.py [--seed 12307] [--frames 900] [--render-step 3]
       [--cache-dir DIR]  (paper-room, --preset paper, correct wheels; odd seeds a random drive, even a loop,
       as scripts/self_calibration_table.py's mixed datasets)
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cluster_truth import paper_room_frontend  # noqa: E402

EDGE = 2  # pixels: a box this close to the image's edge is cut by it


def main(argv: list[str] | None = None) -> None:
    from slam.backend.solve import solve
    from slam.core.camera import SIMULATED

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seed", type=int, default=12307)
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--render-step", type=int, default=3, help="a ray per k x k pixels (3: the datasets' default)")
    ap.add_argument("--cache-dir", type=Path, help="the front-end's detections cached there")
    args = ap.parse_args(argv)
    trajectory = "random" if args.seed % 2 else "loop"
    sequence, run_settings, frontend = paper_room_frontend(args.seed, args.frames, trajectory, args.render_step,
                                                               args.cache_dir)
    truth = np.asarray(sequence.ground_truth)[:, :2]
    always = replace(run_settings.backend, self_calibrate=True, calibration_significance=0.0, calibration_tolerance=0.0,
                     calibration_surface=False)  # as it was studied: before the surface offsets
    w, h = SIMULATED.width, SIMULATED.height

    def own(r, o) -> bool:
        cluster, instance = r.clusters[o.detection], r.detections[o.detection].instance
        return instance >= 0 and cluster is not None and cluster.instance == instance

    def whole(r, o) -> bool:
        x0, y0, x1, y1 = r.detections[o.detection].box
        return x0 >= EDGE and y0 >= EDGE and x1 <= w - EDGE and y1 <= h - EDGE

    kept = {"every observation": lambda r, o: True, "without wrong clusters": own, "without cut boxes": whole,
            "bottles alone": lambda r, o: o.label == "bottle", "TV monitors alone": lambda r, o: o.label == "tvmonitor"}
    print(f"paper-room {trajectory} seed {args.seed}, {args.frames} frames, render step {args.render_step}, correct wheels "
          "(true scales 1, 1); self-calibration applied always, its statistic without the tolerance")
    print("| observations | kept | distance scale | turn scale | test statistic | mean ATE (m) |\n|---|---|---|---|---|---|")
    total = sum(len(r.observations) for r in frontend.records)
    for name, keep in kept.items():
        records = [replace(r, observations=[o for o in r.observations if keep(r, o)]) for r in frontend.records]
        solution = solve(replace(frontend, records=records), run_settings.association, always)
        k = solution.settings["backend"]["calibration_estimate"]
        error = float(np.linalg.norm(np.asarray(solution.trajectory)[:, :2] - truth, axis=1).mean())
        print(f"| {name} | {sum(len(r.observations) for r in records)} of {total} | {k['distance_scale']:.4f} +- "
              f"{k['distance_scale_sigma']:.4f} | {k['turn_scale']:.4f} +- {k['turn_scale_sigma']:.4f} | "
              f"{k['statistic']:.1f} | {error:.4f} |")


if __name__ == "__main__":
    main()
