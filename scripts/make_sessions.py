"""Writes the example sessions in sessions/ from the built-in demo (made on first use):

- occlusion-demo.json: bookmarks where an object's box held the wrong points (the object hidden
  or cut, the cluster something behind it), found by comparing each observation with the true object;
- threshold-tuning.json: starts with a too-loose association threshold (2 m) that merges
  neighbouring objects; bookmarks where a 1 m threshold associates differently;
- tum-pioneer-template.json: a template for a real freiburg2 pioneer sequence (edit "sequence");
- association-threshold.json: a too-tight (0.1 m) and a too-loose (4 m) threshold scored against the
  simulator's truth: bookmarks on the first splits it opens with, and on the frames where 4 m merges;
- lstm-correction.json: a paper-preset demo drive (seed 7007, none the shipped model trained or
  validated on) with the shipped paper-room model, bookmarking where the correction helps most;
- turn-skid-correction.json: a paper-preset drive whose turns skid (seed 7008) with the shipped
  paper-room-turn-skid model.

Usage: .venv/bin/python scripts/make_sessions.py [turn-skid-correction.json]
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

    _write(association_threshold(), "association-threshold.json")
    _write(lstm_correction(), "lstm-correction.json")
    _write(turn_skid_correction(), "turn-skid-correction.json")


def _scored(state: AppState, threshold: float) -> tuple[str, list]:
    """The state re-solved at `threshold`: its figures in a sentence, and its wrong decisions."""
    state.retune(replace(state.tuning, threshold=threshold))
    found = state.findings()
    sc = found.score
    said = (f"at {threshold:g} m: mean ATE {state.mean_ate(state.solution.trajectory):.3f} m, "
            f"{len(state.solution.landmarks)} landmarks, {sc.merges} merges, {sc.splits} splits, "
            f"match precision {sc.precision:.2f}, recall {sc.recall:.2f}")
    return said, [d for d in found.decisions if d.wrong]


def association_threshold(keep: int = 4) -> Session:
    """Too tight, then too loose, each decision scored against the truth (slam.eval.association)."""
    state = AppState.open(demo_sequence(**DEMO))
    loose, merges = _scored(state, 4.0)
    good, _ = _scored(state, 1.0)
    tight, splits = _scored(state, 0.1)  # the state the session opens with
    first_splits = [d for k, d in enumerate(splits) if k == 0 or d.frame > splits[k - 1].frame + 30][:keep]
    first_merges = [d for k, d in enumerate(merges) if d.kind == "merge" and (k == 0 or d.frame > merges[k - 1].frame + 30)]
    state.bookmarks = [Bookmark(d.frame, f"0.1 m splits here: object {d.truth} (detection {d.detection}, highlighted) "
                                f"already has landmark #{d.home}, but its centroid fell more than 0.1 m from it, so "
                                f"a new landmark #{d.landmark} was made for the same object", d.detection)
                       for d in first_splits]
    state.bookmarks += [Bookmark(d.frame, f"set the threshold to 4 m, then look here: object {d.truth} is matched to "
                                 f"the landmark of object {d.owner} (a merge; the row is marked in the frame table)",
                                 d.detection) for d in first_merges[:keep]]
    state.bookmarks.sort(key=lambda b: b.frame)
    state.frame = first_splits[0].frame if first_splits else 0
    return session_of(state, {"demo": DEMO}, layers={"true_objects": True},
                      title="Too tight, too loose: the association threshold against the truth",
                      description=f"Opens at a 0.1 m threshold. The simulator knows each cluster's true object, so "
                                  f"every association is scored: a split makes a second landmark for an object, a merge "
                                  f"matches an object to another's landmark. {tight[0].upper()}{tight[1:]}; {good}; "
                                  f"{loose}. 'Next wrong association' steps through the splits (cyan rays and boxes); the "
                                  "bookmarks name the objects. Open 'Sweep', sweep the threshold from 0.05 to 4 m and "
                                  "look at the curves: splits fall and merges rise as it grows. 'Use the best' sets the "
                                  "slider; then set 4 m and visit the merge bookmarks.")


CORRECTION_DEMO = {"frames": 900, "seed": 7007, "trajectory": "random", "preset": "paper"}


def _corrected(demo: dict, model: str) -> tuple[AppState, np.ndarray, np.ndarray]:
    """The demo drive solved at --preset paper and corrected by `model`: the state, and each pose's
    error from the truth before and after the correction."""
    from slam.pipeline import RunSettings, apply_run_preset

    state = AppState.open(demo_sequence(**demo), apply_run_preset(RunSettings(), "paper"))
    state.set_model(model)
    corrected = state.correct()
    return state, state.errors(state.solution.trajectory), state.errors(corrected)


def _bookmark_errors(state: AppState, picks: list[int], slam_err: np.ndarray, fixed_err: np.ndarray) -> None:
    """Bookmarks at `picks` saying both errors there; the session opens at the last."""
    state.bookmarks = [Bookmark(int(i), f"SLAM {slam_err[i]:.2f} m from the truth here, corrected {fixed_err[i]:.2f} m")
                       for i in picks]
    state.frame = picks[-1]


def lstm_correction() -> Session:
    """The shipped paper-room model on a drive in the paper's error regime that no model saw."""
    state, slam_err, fixed_err = _corrected(CORRECTION_DEMO, "paper-room")
    gained = slam_err - fixed_err
    _bookmark_errors(state, sorted(np.argsort(gained)[::-1][:1].tolist()
                                   + [len(gained) // 3, 2 * len(gained) // 3, len(gained) - 1]), slam_err, fixed_err)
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


SKID_DEMO = {"frames": 900, "seed": 7008, "trajectory": "random", "preset": "paper", "turn_skid": 0.5}


def turn_skid_correction() -> Session:
    """The shipped turn-skid model on a drive of its robot that no model saw (issue 19 §4)."""
    state, slam_err, fixed_err = _corrected(SKID_DEMO, "paper-room-turn-skid")
    n = len(slam_err)
    _bookmark_errors(state, sorted({n // 4, n // 2, 3 * n // 4, n - 1}), slam_err, fixed_err)
    return session_of(state, {"demo": SKID_DEMO}, layers={"corrected": True, "ground_truth": True},
                      title="The windowed LSTM where turns skid",
                      description=f"A {SKID_DEMO['frames']}-frame drive simulated with --preset paper --turn-skid 0.5 "
                                  f"(seed {SKID_DEMO['seed']}; the shipped model saw seeds 9200-9271 only): the "
                                  "odometry over-counts each turn in proportion to its rate, which a linear "
                                  "calibration of the motions cannot take out. Mean ATE: iSAM2 "
                                  f"{np.nanmean(slam_err):.3f} m, corrected by the shipped paper-room-turn-skid model "
                                  f"({state.model.describe()}, gain {state.model.settings.gain:g}) "
                                  f"{np.nanmean(fixed_err):.3f} m. Green: corrected, blue: iSAM2, black: ground truth. "
                                  "On whole drives it beats the calibration; over the first few hundred poses the "
                                  "calibration alone is better (model/results/paper-room-turn-skid/).")


def _write(session: Session, name: str) -> None:
    path = SESSIONS / name
    if path.exists():
        path.unlink()  # regenerated from scratch
    write_session(session, path)
    print(f"wrote {path}: {len(session.bookmarks)} bookmarks")


if __name__ == "__main__":
    import sys

    if sys.argv[1:] == ["turn-skid-correction.json"]:  # that one alone (the others as they are)
        _write(turn_skid_correction(), "turn-skid-correction.json")
    else:
        main()
