"""Writes the example sessions in sessions/ from the built-in demo (made on first use):

- occlusion-demo.json: bookmarks where an object's box held the wrong points (the object hidden
  or cut, the cluster something behind it), found by comparing each observation with the true object;
- threshold-tuning.json: starts with a too-loose association threshold (2 m) that merges
  neighbouring objects; bookmarks where a 1 m threshold associates differently;
- tum-pioneer-template.json: a template for a real freiburg2 pioneer sequence (edit "sequence");
- lstm-correction.json: a paper-preset demo drive (seed 7007, none the shipped model trained or
  validated on) with the shipped paper-room model, bookmarking where the correction helps most.

Usage: .venv/bin/python scripts/make_sessions.py
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from app.demo import demo_sequence
from app.navigator import changed_association_frames
from app.session import Session, session_of, write_session
from app.state import AppState, Bookmark

SESSIONS = Path(__file__).resolve().parent.parent / "sessions"
DEMO = {"frames": 900, "seed": 7}


def occlusion_cases(state: AppState, min_error: float = 0.5, keep: int = 6) -> list[Bookmark]:
    """The first frame of each object whose observation landed > min_error from the true object."""
    objects = {o["id"]: o for o in state.sequence.world["objects"]}
    gt = state.sequence.ground_truth
    worst: dict[int, tuple[float, int, int]] = {}
    for r in state.solution.records:
        for o in r.observations:
            d = r.detections[o.detection]
            if d.instance < 0 or d.instance not in objects:
                continue
            p, true = o.point_in(gt[r.index]), objects[d.instance]
            err = float(np.hypot(p[0] - true["x"], p[1] - true["y"]))
            if err > min_error and d.instance not in worst:
                worst[d.instance] = (err, r.index, o.detection)
    cases = sorted(worst.items(), key=lambda kv: kv[1][1])[:keep]
    return [Bookmark(frame, f"{objects[k]['label']} (object {k}, detection {det}, highlighted): its cluster is {err:.2f} m "
                            "from the true object; the box held what is behind or beside it", det)
            for k, (err, frame, det) in cases]


def main() -> None:
    SESSIONS.mkdir(exist_ok=True)
    state = AppState.open(demo_sequence(**DEMO))
    state.bookmarks = occlusion_cases(state)
    state.frame = state.bookmarks[0].frame if state.bookmarks else 0
    session = session_of(state, {"demo": DEMO}, title="Occlusion in paper-room",
                         description="Each bookmark is a frame where a detected object's cluster was not the object "
                                     "(hidden behind the central island, cut by the image edge, or too thin for the depth). "
                                     "Step through them with 'Next bookmark' and look at the clusters and the rays.")
    _write(session, "occlusion-demo.json")

    tuned = AppState.open(demo_sequence(**DEMO))
    good = tuned.solution
    tuned.retune(replace(tuned.tuning, threshold=2.0))
    changed = changed_association_frames(good.records, tuned.solution.records)
    firsts = [f for k, f in enumerate(changed) if k == 0 or f != changed[k - 1] + 1][:8]
    tuned.bookmarks = [Bookmark(f, "associates differently at 1 m than at 2 m") for f in firsts]
    tuned.frame = firsts[0] if firsts else 0
    session = session_of(tuned, {"demo": DEMO}, title="Tuning the association threshold",
                         description=f"Opens at 2 m: neighbouring objects of one label merge into one landmark "
                                     f"(mean ATE {tuned.mean_ate(tuned.solution.trajectory):.3f} m, "
                                     f"{len(tuned.solution.landmarks)} landmarks). Move the threshold to 1 m and watch "
                                     f"the map split and the ATE fall ({AppState.mean_ate(tuned, good.trajectory):.3f} m, "
                                     f"{len(good.landmarks)} landmarks with the incremental solve).")
    _write(session, "threshold-tuning.json")

    template = Session(sequence="../data/rgbd_dataset_freiburg2_pioneer_360",
                       settings={"detector_name": "yolo"}, model="pioneer", title="TUM freiburg2 pioneer (template)",
                       description="Edit 'sequence' to a TUM RGB-D pioneer folder, .tgz or .bag (relative paths are "
                                   "taken from this file's folder). YOLOv3-tiny detects, open3d RGB-D odometry stands "
                                   "in for the wheel odometry the folders lack, and the ATE is after SE(2) alignment.")
    _write(template, "tum-pioneer-template.json")

    _write(lstm_correction(), "lstm-correction.json")


CORRECTION_DEMO = {"frames": 900, "seed": 7007, "trajectory": "random", "preset": "paper"}


def lstm_correction() -> Session:
    """The shipped paper-room model on a drive in the paper's error regime that no model saw."""
    from slam.pipeline import RunSettings, apply_run_preset

    state = AppState.open(demo_sequence(**CORRECTION_DEMO), apply_run_preset(RunSettings(), "paper"))
    state.set_model("paper-room")
    corrected = state.correct()
    slam_err, fixed_err = state.errors(state.solution.trajectory), state.errors(corrected)
    gained = slam_err - fixed_err
    picks = sorted(np.argsort(gained)[::-1][:1].tolist() + [len(gained) // 3, 2 * len(gained) // 3, len(gained) - 1])
    state.bookmarks = [Bookmark(int(i), f"SLAM {slam_err[i]:.2f} m from the truth here, corrected {fixed_err[i]:.2f} m")
                       for i in picks]
    state.frame = picks[-1]
    meta = state.model.metadata
    return session_of(state, {"demo": CORRECTION_DEMO}, layers={"corrected": True, "ground_truth": True},
                      title="The LSTM correction in the paper's error regime",
                      description=f"A {CORRECTION_DEMO['frames']}-frame drive simulated and solved with --preset paper "
                                  f"(seed {CORRECTION_DEMO['seed']}; the shipped model saw seeds 1000-1071 only). "
                                  f"Mean ATE: iSAM2 {np.nanmean(slam_err):.3f} m, corrected by the shipped paper-room "
                                  f"model ({state.model.describe()}, gain {state.model.settings.gain:g}) "
                                  f"{np.nanmean(fixed_err):.3f} m. Green: corrected, blue: iSAM2, black: ground truth; "
                                  f"the ATE plot shows both curves. Trained for {meta.get('seconds', 0) / 60:.0f} min "
                                  "on this CPU; see model/shipped/paper-room.json for its data, seeds and scores.")


def _write(session: Session, name: str) -> None:
    path = SESSIONS / name
    if path.exists():
        path.unlink()  # regenerated from scratch
    write_session(session, path)
    print(f"wrote {path}: {len(session.bookmarks)} bookmarks")


if __name__ == "__main__":
    main()
