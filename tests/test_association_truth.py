"""Association decisions scored against the simulator's truth: a hand-made case whose answer is known,
and a real simulated sequence on which a tight threshold must split objects and a loose one merge them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from slam.backend.associate import AssociationSettings
from slam.backend.solve import solve
from slam.core.types import Association, Cluster, Detection, FrameRecord, Observation
from slam.eval.association import MATCH, MERGE, NEW, SPLIT, UNKNOWN, association_score, decisions
from slam.io.sources import open_sequence
from slam.pipeline import RunSettings, frontend_for, run


def _record(index: int, truths: list[int], assoc: list[tuple[int, bool]]) -> FrameRecord:
    """A frame whose detection k's cluster shows true object truths[k], associated as assoc[k] (landmark, new)."""
    detections = [Detection((0, 0, 10, 10), "bottle", 0.9) for _ in truths]
    clusters = [Cluster(np.zeros((3, 3), np.float32), np.zeros(3), 0.1, 1, t) for t in truths]
    observations = [Observation(k, "bottle", 1.0, 0.0, 0.1, 0.1) for k in range(len(truths))]
    associations = [Association(k, landmark, new, np.nan if new else 0.1) for k, (landmark, new) in enumerate(assoc)]
    return FrameRecord(index, float(index), np.zeros(3), detections, clusters, observations, associations)


def test_a_hand_made_sequence_of_decisions_is_scored_as_known() -> None:
    records = [
        _record(0, [5, 7], [(0, True), (1, True)]),  # two objects, two new landmarks: both right
        _record(1, [5, 7], [(0, False), (0, False)]),  # 5 back to its own (right); 7 into 5's landmark: a merge
        _record(2, [7, 0], [(2, True), (3, True)]),  # 7 again, a new landmark though it has one: a split; a wall
        _record(3, [7], [(1, False)]),  # 7 back to the landmark it made: right
    ]
    found = decisions(records)
    assert [d.kind for d in found] == [NEW, NEW, MATCH, MERGE, SPLIT, UNKNOWN, MATCH]
    assert [d.owner for d in found] == [5, 7, 5, 5, 7, -1, 7]  # the true object that made each landmark
    score = association_score(records)
    assert (score.matches, score.new, score.merges, score.splits, score.unknown) == (2, 2, 1, 1, 1)
    assert score.precision == pytest.approx(2 / 3) and score.recall == pytest.approx(2 / 3)


def test_no_score_without_truth() -> None:
    record = _record(0, [-1], [(0, True)])  # a real sequence's cluster: no true object known
    assert association_score([record]) is None


@pytest.fixture(scope="module")
def office(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The office world's close objects make the threshold matter (the short paper-room one does not)."""
    from slam.core.progress import SILENT
    from slam.sim.simulate import SimulationSettings, simulate

    return simulate(SimulationSettings(world="office", trajectory="loop", frames=150, seed=3),
                    tmp_path_factory.mktemp("seq") / "office", progress=SILENT)


def test_a_tight_threshold_splits_and_a_loose_one_merges(office: Path, tmp_path: Path) -> None:
    frontend = frontend_for(open_sequence(office), RunSettings(), tmp_path)
    scores = {t: association_score(solve(frontend, AssociationSettings(threshold=t)).records) for t in (0.05, 1.0, 4.0)}
    assert scores[0.05].splits > scores[1.0].splits  # too tight: an object seen again gets a new landmark
    assert scores[4.0].merges > scores[1.0].merges  # too loose: a neighbour's observation joins the landmark
    assert scores[1.0].precision > scores[4.0].precision and scores[1.0].recall > scores[0.05].recall


def test_metrics_json_holds_the_association_scores(office: Path, tmp_path: Path) -> None:
    metrics, _ = run(office, tmp_path / "run", RunSettings(), cache_dir=tmp_path / "cache")
    written = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert written["association"] == metrics["association"]
    assert {"precision", "recall", "merges", "splits"} <= set(written["association"])
    assert 0 < written["association"]["precision"] <= 1
