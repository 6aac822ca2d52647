"""Association decisions scored against the truth, where the simulator knows it: each observation's
cluster carries its true object (slam.core.types.Cluster.instance, the majority instance id of its
pixels), and each decision the associator made is, in the order it was made:

* a correct match: the landmark was made by this true object;
* a correct new landmark: this true object had no landmark yet;
* a merge: the landmark was made by another true object;
* a split: this true object has a landmark already, and a new one was made for it;
* unknown: the cluster is no true object (a wall or the floor behind the box, a false positive).

A landmark is the true object of the observation that made it. Precision of the matches is the
share of matches that were right (merges are the wrong ones); recall, the share of the matches that
should have been made that were (a split is a match missed)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from slam.core.types import FrameRecord

MATCH, NEW, MERGE, SPLIT, UNKNOWN = "match", "new", "merge", "split", "unknown"
WRONG = (MERGE, SPLIT)


@dataclass(frozen=True)
class Decision:
    """One association decision and what the truth says of it."""

    frame: int
    detection: int
    landmark: int
    truth: int  # the cluster's true object (-1: none known)
    owner: int  # the true object that made the landmark (-1: none known)
    kind: str  # MATCH, NEW, MERGE, SPLIT or UNKNOWN
    home: int = -1  # the landmark the true object made first (-1: none yet), the one a split missed

    @property
    def wrong(self) -> bool:
        return self.kind in WRONG


@dataclass(frozen=True)
class AssociationScore:
    matches: int  # correct matches
    new: int  # correct new landmarks
    merges: int
    splits: int
    unknown: int

    @property
    def precision(self) -> float | None:
        made = self.matches + self.merges
        return self.matches / made if made else None

    @property
    def recall(self) -> float | None:
        due = self.matches + self.splits
        return self.matches / due if due else None

    def as_dict(self) -> dict:
        """What metrics.json, a dataset's records and a sweep hold of it."""
        return {"precision": self.precision, "recall": self.recall, "merges": self.merges, "splits": self.splits,
                "correct_matches": self.matches, "correct_new": self.new, "unknown": self.unknown}


def truth_of(record: FrameRecord, detection: int) -> int:
    """The true object of a detection's cluster: an object id, or -1 (none known, or the walls and floor)."""
    cluster = record.clusters[detection] if detection < len(record.clusters) else None
    return cluster.instance if cluster is not None and cluster.instance > 0 else -1


def has_truth(records: Sequence[FrameRecord]) -> bool:
    """Whether the records know their clusters' true objects (a simulated sequence's)."""
    return any(c is not None and c.instance >= 0 for r in records for c in r.clusters)


def decisions(records: Sequence[FrameRecord]) -> list[Decision]:
    """Every association decision of a solution's records, in the order made, scored (see the module)."""
    owner: dict[int, int] = {}  # landmark -> the true object that made it
    homes: dict[int, int] = {}  # true object -> its first landmark
    out = []
    for r in records:
        for a in r.associations:
            detection = r.observations[a.observation].detection
            truth = truth_of(r, detection)
            if a.new:
                owner[a.landmark] = truth
                kind = UNKNOWN if truth < 0 else SPLIT if truth in homes else NEW
                if truth >= 0:
                    homes.setdefault(truth, a.landmark)
            else:
                made_by = owner.get(a.landmark, -1)
                kind = UNKNOWN if truth < 0 or made_by < 0 else MATCH if made_by == truth else MERGE
            home = homes.get(truth, -1) if truth >= 0 else -1
            out.append(Decision(r.index, detection, a.landmark, truth, owner.get(a.landmark, -1), kind, home))
    return out


def score(found: Sequence[Decision]) -> AssociationScore:
    counts = {kind: 0 for kind in (MATCH, NEW, MERGE, SPLIT, UNKNOWN)}
    for d in found:
        counts[d.kind] += 1
    return AssociationScore(counts[MATCH], counts[NEW], counts[MERGE], counts[SPLIT], counts[UNKNOWN])


def association_score(records: Sequence[FrameRecord]) -> AssociationScore | None:
    """The records' decisions scored, or None where the truth is not known (a real sequence)."""
    return score(decisions(records)) if has_truth(records) else None
