"""What limits self-calibration's accuracy on a drive (issue 19 §2)? Three things that could, each tried
over the same drives, dev seeds only. Each drive is solved as `run --self-calibrate --no-surface-offsets` does
(iSAM2), the calibration applied always and no tolerance, and then:
* `--reweight N`: the graph told its data's own noise. The paper preset tells the back-end wrong noise
  by design (odometry sigmas half of the motions' random part; landmark sigmas from the objects' sizes,
  several times the residuals). Over that same association, Helmert's variance component estimation of
  the two groups of factors (odometry, landmarks): each group's sigmas scaled by sqrt(its whitened
  residuals' sum / its redundancy), the batch solved again, N times.
* `--range-offset D [D ...]`: every observed range D metres longer (the centroid of an object's visible
  surface lies nearer than its centre), solved again.
* `--surface SIGMA [SIGMA ...]`: each object class's surface offset a variable of the graph too (the
  back-end's `calibration_surface`), held at 0 by a prior of SIGMA metres, solved jointly.
* `--reassociate N`: the batch back-end (`resolve`) re-associates every frame from the last trajectory,
  self-calibrating, N times (the issue's "per-sequence fit, iterated").
Printed per drive and variant: the scales' errors against the truth, their marginal sigmas, the test
statistic (chi-square(2) if the covariance were honest) and the mean ATE from pose 29.

Usage: .venv/bin/python scripts/self_calibration_limits.py ROBOT SEED [SEED ...] [--reweight 12]
       [--range-offset 0.02 0.04] [--reassociate 2] [--surface 0.1 0.05] [--cache-dir DIR]
(ROBOT: scripts/self_calibration_table.py's robot index, e.g. 1 for +5 %/+2 %, 3 for correct wheels; odd
seeds a random drive, even a loop, as the table's mixed datasets)
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from cluster_truth import paper_room_frontend  # noqa: E402
from self_calibration_table import DEV_SEEDS, ROBOTS, one_line_errors  # noqa: E402

ODOMETRY, LANDMARK, OTHER = 0, 1, 2


def factor_groups(graph) -> np.ndarray:
    """Each row of the linearised graph's Jacobian: its factor's group (odometry, landmark, or a prior)."""
    import gtsam

    groups = []
    for i in range(graph.size()):
        f = graph.at(i)
        kind = (LANDMARK if isinstance(f, gtsam.BearingRangeFactor2D) else
                ODOMETRY if isinstance(f, gtsam.CustomFactor | gtsam.BetweenFactorPose2) else OTHER)
        groups += [kind] * f.dim()
    return np.array(groups)


def variance_factors(graph, values) -> dict[int, tuple[float, float]]:
    """Per group: (its whitened residuals' sum of squares, its redundancy n_g - tr(N^-1 N_g)) at `values`,
    from the whitened (and, with a kernel, re-weighted) Jacobian of the linearised graph."""
    import scipy.sparse as sp

    triplets = graph.linearize(values).sparseJacobian_()  # 1-based (row, column, value); the last column is b
    rows, cols, vals = triplets[0].astype(int) - 1, triplets[1].astype(int) - 1, triplets[2]
    last = cols.max()
    is_b = cols == last
    n = rows.max() + 1
    jacobian = sp.csr_matrix((vals[~is_b], (rows[~is_b], cols[~is_b])), shape=(n, last))
    b = np.zeros(n)
    b[rows[is_b]] = vals[is_b]
    groups = factor_groups(graph)
    inverse = np.linalg.inv((jacobian.T @ jacobian).toarray())
    out = {}
    for g in (ODOMETRY, LANDMARK):
        part = (jacobian[groups == g].T @ jacobian[groups == g]).tocoo()
        redundancy = int((groups == g).sum()) - float((inverse[part.row, part.col] * part.data).sum())
        out[g] = (float((b[groups == g] ** 2).sum()), redundancy)
    return out


def graph_at(solution, deltas, weak, first, settings):
    """The batch back-end's graph of `solution`'s association, and its values, at `settings`."""
    import gtsam
    from gtsam.symbol_shorthand import L, X

    from slam.backend.calibration import CALIBRATION, calibration_prior
    from slam.backend.factors import landmark_factor, motion_factor

    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for i, d in enumerate(deltas):
        graph.add(motion_factor(settings, i + 1, d, bool(weak[i])))
    for i, r in enumerate(solution["records"]):
        for a in r.associations:
            graph.add(landmark_factor(settings, i, r.observations[a.observation], a.landmark))
    prior = np.array([settings.prior_sigma_xy, settings.prior_sigma_xy, settings.prior_sigma_theta])
    graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*first), gtsam.noiseModel.Diagonal.Sigmas(prior)))
    graph.add(calibration_prior(settings.calibration_sigma))
    for i, p in enumerate(solution["poses"]):
        values.insert(X(i), gtsam.Pose2(*p))
    for k, p in solution["landmarks"].items():
        values.insert(L(k), gtsam.Point2(*p))
    values.insert(CALIBRATION, gtsam.Point2(*solution["scales"]))
    return graph, values


def table_row(seed: int, label: str, k: dict, true: np.ndarray, ate: float, plain: float) -> str:
    """One markdown row: a solve's scale errors against the truth, their sigmas, its statistic and ATE."""
    off = np.array([k["distance_scale"], k["turn_scale"]]) - true
    kind = "random" if seed % 2 else "loop"
    return (f"| {seed} {kind} | {label} | {100 * off[0]:+.2f} % | {100 * off[1]:+.2f} % | "
            f"{100 * k['distance_scale_sigma']:.2f}, {100 * k['turn_scale_sigma']:.2f} % | {k['statistic']:.1f} | "
            f"{ate:.3f} | {plain:.3f} |")


def main(argv: list[str] | None = None) -> None:
    from model.gain import mean_ate
    from slam.backend.batch import batch_solve
    from slam.backend.solve import resolve, solve
    from slam.core.geometry import between
    from slam.sim.odometry import true_calibration

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("robot", type=int, choices=range(len(ROBOTS)))
    ap.add_argument("seeds", type=int, nargs="+")
    ap.add_argument("--reweight", type=int, default=0, metavar="N")
    ap.add_argument("--range-offset", type=float, nargs="*", default=[], metavar="D")
    ap.add_argument("--reassociate", type=int, default=0, metavar="N")
    ap.add_argument("--surface", type=float, nargs="*", default=[], metavar="SIGMA",
                    help="also solve with the classes' surface offsets, their prior's sigma SIGMA (m)")
    ap.add_argument("--frames", type=int, default=900)
    ap.add_argument("--cache-dir", type=Path, help="the front-ends' detections cached there")
    args = ap.parse_args(argv)
    if any(not any(d <= s < d + 1000 for d in DEV_SEEDS) for s in args.seeds):
        ap.error(f"dev seeds only ({sorted(DEV_SEEDS)} + 0-999): the held-out tables' seeds stay unseen")
    name, wheelbase, radius = ROBOTS[args.robot]
    exact = true_calibration({"wheelbase_error": wheelbase, "wheel_radius_error": radius})
    true = np.array([exact["distance_scale"], exact["turn_scale"]])
    print(f"robot {name}, {args.frames} frames; scale errors against the truth (distance, turns), marginal sigmas, "
          "test statistic (no tolerance), mean ATE from pose 29\n")
    print("| drive | variant | distance error | turn error | sigmas | statistic | ATE (m) | SLAM (m) |\n"
          "|---|---|---|---|---|---|---|---|")
    for seed in args.seeds:
        sequence, run_settings, frontend = paper_room_frontend(seed, args.frames, "random" if seed % 2 else "loop", 3,
                                                               args.cache_dir, (wheelbase, radius))
        truth = np.asarray(sequence.ground_truth)
        # The base every variant changes one thing of: self-calibration as it was before the surface offsets.
        always = replace(run_settings.backend, self_calibrate=True, calibration_significance=0.0, calibration_tolerance=0.0,
                         calibration_surface=False)
        association = run_settings.association
        plain = mean_ate(solve(frontend, association, run_settings.backend).trajectory, truth, 29)
        solved = solve(frontend, association, always)

        def show(label: str, k: dict, poses: np.ndarray, seed: int = seed, truth: np.ndarray = truth,
                 plain: float = plain) -> None:
            print(table_row(seed, label, k, true, mean_ate(poses, truth, 29), plain), flush=True)

        show("without surface offsets (iSAM2)", solved.settings["backend"]["calibration_estimate"], solved.trajectory)
        if args.reweight:
            odometry = np.array([r.odometry for r in solved.records])
            deltas = between(odometry[:-1], odometry[1:])
            weak = np.array([r.odometry_failure is not None for r in solved.records[1:]], bool)
            observations = [r.observations for r in solved.records]
            associations = [r.associations for r in solved.records]
            poses, landmarks = solved.trajectory, {lm.id: lm.position for lm in solved.landmarks}
            a = m = 1.0
            for _ in range(args.reweight):
                used, s = (a, m), replace(always, odometry_scale=a, measurement_scale=m)
                batch = batch_solve(deltas, odometry[0], poses, observations, associations, landmarks, s, weak=weak,
                                    relative_tolerance=1e-5)
                c = batch.calibration
                graph, values = graph_at({"records": solved.records, "poses": batch.poses, "landmarks": batch.landmarks,
                                          "scales": (c["distance_scale"], c["turn_scale"])}, deltas, weak, odometry[0], s)
                factors = variance_factors(graph, values)
                a *= np.sqrt(factors[ODOMETRY][0] / factors[ODOMETRY][1])
                m *= np.sqrt(factors[LANDMARK][0] / factors[LANDMARK][1])
                poses, landmarks = batch.poses, batch.landmarks
            show(f"its own noise, re-weighted {args.reweight} x (odometry sigmas x {used[0]:.2f}, landmarks' x "
                 f"{used[1]:.3f})", c, poses)
        for offset in args.range_offset:
            records = [replace(r, observations=[replace(o, range=o.range + offset) for o in r.observations])
                       for r in frontend.records]
            moved = solve(replace(frontend, records=records), association, always)
            show(f"ranges + {100 * offset:g} cm", moved.settings["backend"]["calibration_estimate"], moved.trajectory)
        for sigma in args.surface:
            surfaced = solve(frontend, association, replace(always, calibration_surface=True,
                                                            calibration_surface_sigma=sigma))
            k = surfaced.settings["backend"]["calibration_estimate"]
            offsets = ", ".join(f"{label} {100 * v:.1f}" for label, v in k["surface_offsets"].items())
            show(f"surface offsets, prior {100 * sigma:g} cm ({offsets} cm)", k, surfaced.trajectory)
        again = solved
        for n in range(args.reassociate):
            again = resolve(frontend, again.trajectory, association, always)
            show(f"re-associated by the batch, pass {n + 1}", again.settings["backend"]["calibration_estimate"],
                 again.trajectory)

if __name__ == "__main__":
    one_line_errors(main, "self_calibration_limits.py")
