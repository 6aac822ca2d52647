"""What the viewer's side panels say: the status line, the ATE plot's data and range, the ATE summary,
the before/after table of a live change, the correction model's line and the bookmark list. Pure
functions of the state; `app.viewer.gui` puts them in their widgets."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import viser.uplot as uplot

from app.style import (
    CAMERA,
    CENTROID,
    ELLIPSE,
    MATCHED,
    NEW,
    NOW,
    OBSERVED,
    PALETTE,
    SELECTED,
    TRAJECTORY_COLOURS,
    TRUE_OBJECT,
    UNCLUSTERED,
    WRONG,
    hex_colour,
    label_colour,
)
from app.tuning import Tuning
from slam.backend.calibration import calibration_summary
from slam.eval.metrics import mean_error

if TYPE_CHECKING:
    from app.inspection import LandmarkHistory
    from app.state import AppState, Bookmark
    from app.tuning import Change
    from app.viewer.frame_view import FrameView
    from app.viewer.workers import PlayRate
    from slam.core.types import FrameRecord


PREVIEW = "**preview**"  # how the page names a solution that is not yet `slamscope run`'s


def metres(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f} m"


def status_line(v: FrameView) -> str:
    s, i, record = v.state, v.i, v.record
    err = s.errors(s.solution.trajectory)
    e_now = "" if err is None or np.isnan(err[i]) else f", SLAM error here {err[i]:.3f} m"
    corrected = v.poses["corrected"]
    if corrected is not None:
        d = corrected[i] - v.poses["estimate"][i]
        e_now += f"; LSTM correction here ({d[0]:+.3f}, {d[1]:+.3f}) m, {np.degrees(d[2]):+.2f}°"
    t = record.stamp - s.solution.records[0].stamp  # from the sequence's first frame (a real one's stamps are Unix times)
    line = (f"**frame {i} / {s.frames - 1}**, t = {t:.2f} s, {len(record.detections)} "
            f"detections, {len(record.observations)} observed, "
            f"{sum(a.new for a in record.associations)} new landmarks{e_now}")
    if not s.complete:
        line += (f"  \n{PREVIEW}: the {s.frames} frames made so far of {len(s.sequence)} (the start goes on: "
                 "each estimate as the solve had it right after its frame)")
    return line


def plot_series() -> tuple:
    """The plot's curves in the trajectories' own colours (app.style)."""
    return (uplot.Series(label="frame"), uplot.Series(label="SLAM", stroke=hex_colour(TRAJECTORY_COLOURS["estimate"]), width=1.5),
            uplot.Series(label="corrected", stroke=hex_colour(TRAJECTORY_COLOURS["corrected"]), width=1.5),
            uplot.Series(label="now", stroke=hex_colour(NOW), width=0, points={"show": True, "size": 9, "fill": hex_colour(NOW)}),
            uplot.Series(label="odometry", stroke=hex_colour(TRAJECTORY_COLOURS["odometry"]), width=1.0),
            uplot.Series(label="B (pinned)", stroke=hex_colour(TRAJECTORY_COLOURS["pinned"]), width=1.5, dash=(6.0, 4.0)))


def plot_scales(s: AppState) -> dict:
    """A y range of our own: uPlot's automatic one turns NaN when a series is all NaN (no model)."""
    errs = [e for e in (s.errors(s.solution.trajectory), s.errors(s.corrected) if s.corrected is not None else None,
                        s.pinned.errors if s.pinned is not None else None, s.findings().odometry_errors)
            if e is not None and not np.isnan(e).all()]
    top = max((float(np.nanmax(e)) for e in errs), default=0.0)
    return {"x": {"time": False}, "y": {"range": [0.0, 1.1 * top if top > 0 else 1.0]}}


def plot_data(s: AppState) -> tuple:
    x = np.arange(s.frames, dtype=np.float64)
    slam = s.errors(s.solution.trajectory)
    slam = np.zeros(s.frames) if slam is None else slam
    corr = s.errors(s.corrected) if s.corrected is not None else None
    corr = np.full(s.frames, np.nan) if corr is None else corr
    now = np.full(s.frames, np.nan)
    now[s.frame] = 0.0 if np.isnan(slam[s.frame]) else slam[s.frame]
    b = s.pinned.errors if s.pinned is not None else None
    b = np.full(s.frames, np.nan) if b is None or len(b) != s.frames else b
    odometry = s.findings().odometry_errors
    return (x, slam, corr, now, np.full(s.frames, np.nan) if odometry is None else odometry, b)


def ate_summary(s: AppState, cloud: dict | None = None) -> str:
    what = "SLAM mean ATE" if s.exact else f"{PREVIEW}: SLAM mean ATE"
    rows = [f"{what}: **{metres(s.mean_ate(s.solution.trajectory))}** (alignment: {s.alignment})"]
    rows.append(f"odometry ({s.frontend.odometry_source}): {metres(mean_error(s.findings().odometry_errors))}"
                + (" (its own SE(2) alignment, as metrics.json's)" if s.alignment == "se2" else ""))
    if s.corrected is not None:
        rows.append(f"corrected ({s.model_name}): **{metres(s.mean_ate(s.corrected))}**")
    if s.pinned is not None:
        rows.append(f"B ({s.pinned.label}): **{metres(mean_error(s.pinned.errors))}**")
    rows += corrected_map_summary(s, cloud)
    rows.append(association_line(s))
    return "  \n".join(rows)


def association_line(s: AppState) -> str:
    """The association decisions scored against the truth, before and after the last change."""
    now = s.findings().score
    if now is None:
        return "_association: no truth to score it against (a real recording: the simulator knows each object)_"
    line = (f"association vs truth: precision **{_share(now.precision)}**, recall **{_share(now.recall)}**, "
            f"**{now.merges}** merges, **{now.splits}** splits")
    before = s.findings(s.previous).score if s.previous is not None else None
    if before is not None:
        line += (f" (before the change: {_share(before.precision)}, {_share(before.recall)}, {before.merges} merges, "
                 f"{before.splits} splits)")
    return line


def _share(v: float | None) -> str:
    return "–" if v is None else f"{v:.3f}"


def warnings_text(s: AppState) -> str:
    """The run's warnings, as `slamscope run` prints them (and metrics.json keeps them)."""
    found = s.findings().warnings
    return "" if not found else "**Warnings** (as `slamscope run` gives them):\n\n" + "\n".join(f"- {w}" for w in found)


def ab_summary(s: AppState) -> str:
    """What B is: how its parameters differ from A's, its ATE beside A's, and in how many frames the
    associations differ."""
    p = s.pinned
    if p is None:
        return "_nothing pinned: \"Pin this solution as B\" keeps the current one while the sliders change A_"
    a, b = s.tuning, p.tuning
    changed = [f"{k.replace('_', ' ')} {getattr(b, k):g} (A {getattr(a, k):g})" for k in Tuning.SETTING
               if getattr(a, k) != getattr(b, k)]
    frames = len(s.ab_differences())
    return (f"**B: {p.label}**{f' ({p.run})' if p.run is not None else ''}  \n"
            f"parameters: {', '.join(changed) if changed else 'those of A'}  \n"
            f"mean ATE: A **{metres(s.mean_ate(s.solution.trajectory))}**, B **{metres(mean_error(p.errors))}**  \n"
            f"associations differ in **{frames}** of {s.frames} frames")


def corrected_map_summary(s: AppState, cloud: dict | None = None) -> list[str]:
    """The summary's lines on the map re-estimated along the corrected trajectory: the landmarks' mean
    distance to their true objects before and after (simulated worlds; none otherwise), and, after a
    map export, the clouds' mean distance to the ground truth's cloud (map.json's "cloud_error")."""
    along = s.corrected_map() if s.corrected is not None else None
    rows = []
    if along is not None and along.scored:
        rows.append(f"landmark error, {len(along.scored)} landmarks vs true objects: SLAM map "
                    f"{metres(along.mean('before'))}, corrected map **{metres(along.mean('after'))}**")
    if cloud:
        rows.append(cloud_line(cloud))
    return rows


def cloud_line(cloud: dict) -> str:
    """map.json's "cloud_error": each cloud's mean distance to the ground truth's cloud."""
    sides = ", ".join(f"{name} {metres(cloud[name])}" for name in ("estimate", "corrected") if name in cloud)
    return f"cloud vs the ground truth's cloud (mean distance, last map export): {sides}"


def corrected_map_table(s: AppState) -> str:
    """The corrected map's panel: each landmark's error against its true object, SLAM map and corrected
    map side by side, or why there is nothing to show."""
    along = s.corrected_map()
    if along is None:
        return "_No corrected map: no correction model. Choose one above; the map is then re-estimated along its trajectory._"
    slam = {lm.id: lm.position for lm in s.solution.landmarks}
    shift = [float(np.linalg.norm(lm.position - slam[lm.id])) for lm in along.landmarks if lm.id in slam]
    head = (f"{len(along.landmarks)} landmarks re-estimated along the corrected trajectory "
            f"(moved {np.mean(shift) if shift else 0.0:.3f} m on average)")
    if not along.scored:
        return head + ("; no true objects to score them against (not a simulated world)." if s.sequence.world is None
                       else "; none seen often enough to be scored.")
    labels = {lm.id: lm.label for lm in along.landmarks}
    rows = [f"| {labels[k]} #{k} | {along.before[k]:.3f} | {along.after[k]:.3f} |" for k in along.scored]
    return (f"{head}. Distance to the true object (m):\n\n| landmark | SLAM map | corrected |\n|---|---|---|\n"
            + "\n".join(rows) + f"\n| **mean** | **{along.mean('before'):.3f}** | **{along.mean('after'):.3f}** |")


def tuning_table(change: Change, calibration_truth: dict | None = None) -> str:
    """The tuning's before and after; with self-calibration what it found, beside `calibration_truth` (a
    simulated robot's true scales: slam.sim.simulate.simulated_wheels_calibration) where known."""
    after = "after" if change.exact else f"after ({PREVIEW})"
    rerun = " (segmentation re-run)" if change.frontend_rerun else ""
    done = (f"re-solved in {change.seconds:.2f} s{rerun}: the exact solution, as `slamscope run` writes it"
            if change.exact else f"{PREVIEW} in {change.seconds:.2f} s{rerun} (a batch re-solve along the last "
            "trajectory); the exact solve follows…")
    return (f"| | before | {after} |\n|---|---|---|\n"
            f"| mean ATE | {metres(change.ate_before)} | **{metres(change.ate_after)}** |\n"
            f"| landmarks | {change.landmarks_before} | {change.landmarks_after} |\n\n{done}"
            + (f"\n\n{calibration_summary(change.calibration, calibration_truth)}" if change.calibration else ""))


def preparation_line(what: str, step: str | None, share: float, frames: int | None, counted: bool = False) -> str:
    """The page's line while the app prepares: what it opens, and the step it is at ("frame k / N" where
    the step goes frame by frame)."""
    head = f"**slamscope is preparing {what}**; the debugger appears here when it is ready."
    if step is None:
        return head
    where = f"frame {round(share * frames)} / {frames}" if counted and frames else f"{100 * share:.0f} %"
    return f"{head}\n\n{step}: **{where}**"


def tuning_progress(what: str, share: float) -> str:
    # After the front-end's last step comes the back-end's solve.
    done = what == "re-segmenting" and share >= 1
    return "_re-solving…_" if done else f"_{what}: {100 * share:.0f} %_"


def correction_line(s: AppState, fixed: np.ndarray | None, took: float) -> str:
    if fixed is None:
        return "_no correction model_" if s.model is None else f"_{s.model_name}: corrects once every frame is in_"
    shift = np.linalg.norm(fixed[:, :2] - s.solution.trajectory[:, :2], axis=1)
    line = f"{s.model_name}: mean correction {shift.mean():.3f} m, largest {shift.max():.3f} m ({took:.2f} s)"
    return line if s.model_note is None else f"{line}\n\n**{s.model_note}**"


def bookmark_list(bookmarks: list[Bookmark]) -> str:
    return "\n".join(f"- frame {b.frame}: {b.note}" for b in bookmarks) or "_none_"


def bookmark_line(mark: Bookmark, record: FrameRecord) -> str:
    """What the navigator says at a bookmark: its note, and the detection it is about (highlighted)."""
    about = ""
    if mark.detection is not None and mark.detection < len(record.detections):
        d = record.detections[mark.detection]
        about = f" (detection {mark.detection}, {d.label} {d.score:.2f}: highlighted in the image)"
    return f"bookmark at frame {mark.frame}: **{mark.note or 'no note'}**{about}"


def rate_line(rate: PlayRate) -> str:
    """What playback reached: the distinct frames shown a second against the speed set."""
    if not rate.playing:
        return f"_played at {rate.speed:g} fps: {rate.shown:.1f} frames/s shown over the last seconds_"
    dropped = f", {rate.dropped:.1f} frames/s skipped to keep time" if rate.dropped >= 0.5 else ""
    return f"playing at {rate.speed:g} fps: **{rate.shown:.1f} frames/s** shown{dropped}"


def meta_text(title: str, description: str) -> str:
    """The session's title and description at the top of the page."""
    if not title and not description:
        return "_no session title (give one under \"Session and exports\")_"
    return f"### {title or 'untitled session'}\n\n{description}"


def _chip(rgb: tuple[int, int, int], what: str) -> str:
    return f'<span style="color:{hex_colour(rgb)}">&#9632;</span> {what}'


def legend(s: AppState) -> str:
    """Every colour the page draws with (app.style's) and what it means."""
    t = TRAJECTORY_COLOURS
    labels = sorted({lm.label for lm in s.solution.landmarks})
    rows = ["**trajectories** (up to the frame): " + ", ".join([
                _chip(t["odometry"], "wheel or visual odometry"), _chip(t["estimate"], "SLAM estimate (iSAM2)"),
                _chip(t["corrected"], "corrected by the model, with the correction at every 5th pose"),
                _chip(t["groundtruth"], "ground truth"), _chip(t["pinned"], "B, the pinned solution (A/B)"),
                _chip(t["online"], "online estimate (rerun recordings)")]),
            "**detections** (boxes in the image, rays in the room): " + ", ".join([
                _chip(MATCHED, "matched a landmark"), _chip(NEW, "made a new landmark"),
                _chip(UNCLUSTERED, "no cluster"), _chip(OBSERVED, "observed, not associated"),
                _chip(WRONG, "a merge or a split by the simulator's truth")]),
            "**landmarks** (discs) by label: " + (", ".join(_chip(label_colour(k), k) for k in labels) or "none yet"),
            "**clusters** of this frame, one colour each: " + " ".join(_chip(c, "") for c in PALETTE),
            "**marks**: " + ", ".join([
                _chip(CENTROID, "a cluster's centroid"), _chip(CAMERA, "the camera"),
                _chip(ELLIPSE, "a landmark's 2-sigma ellipse"), _chip(TRUE_OBJECT, "a true object (cross)"),
                _chip(SELECTED, "the selected landmark, its observations, its true object; a bookmark's detection"),
                _chip(NOW, "this frame, in the ATE plot")])]
    return "  \n".join(rows)


def landmark_text(h: LandmarkHistory | None, unknown: int | None = None) -> str:
    """The selected landmark's panel: what it is, how often it was seen, its error and spread, its true object."""
    if h is None:
        none = f"no landmark #{unknown} in this solution; " if unknown is not None else ""
        return f"_{none}click a landmark in the room (or give its number) to see every observation of it_"
    lm = h.landmark
    sigma = 2 * np.sqrt(np.maximum(np.linalg.eigvalsh(lm.covariance), 0.0)) if not np.isnan(lm.covariance).any() else None
    rows = [f"**{lm.label} #{lm.id}**: {len(h.frames)} observations, frames {h.frames.min()}-{h.frames.max()}"
            if len(h.frames) else f"**{lm.label} #{lm.id}**: no observations",
            f"position ({h.position[0]:.2f}, {h.position[1]:.2f}) m"
            + (f", 2-sigma {sigma[1]:.3f} x {sigma[0]:.3f} m (the back-end's)" if sigma is not None else ""),
            f"2-sigma from its observations alone: {h.sigma2[0]:.3f} m after the first, {h.sigma2[-1]:.3f} m after all"
            if len(h.sigma2) else ""]
    if h.true_object is None:
        rows.append("true object: none known (not a simulated world, or no object of its label)")
    else:
        o = h.true_object
        how = f"{h.seen_as} of its {len(h.frames)} observations came from it" if h.seen_as else "the nearest of its label"
        rows.append(f"true object: {o['label']} (object {o['id']}; {how}), **{h.error:.3f} m** away")
    return "  \n".join(r for r in rows if r)


def landmark_plot_data(h: LandmarkHistory | None) -> tuple:
    """The selected landmark over time: the back-end's estimate's error after each observing frame and
    the 2-sigma its observations so far give (empty with none selected)."""
    if h is None or not len(h.frames):
        return (np.zeros(1), np.full(1, np.nan), np.full(1, np.nan))
    errors = h.errors if h.errors is not None else np.full(len(h.frames), np.nan)
    return (h.frames.astype(np.float64), errors, h.sigma2)


def landmark_plot_series() -> tuple:
    return (uplot.Series(label="frame"),
            uplot.Series(label="error (m)", stroke=hex_colour(SELECTED), width=1.5),
            uplot.Series(label="2-sigma (m)", stroke=hex_colour(ELLIPSE), width=1.5, dash=(4.0, 3.0)))
