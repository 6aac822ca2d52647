"""How a dataset's trajectories are split into train, validation and test sets.

The headline split is by whole trajectories (train / validation / test never share a pose), or by
named test trajectories. The paper's random 70/15/15 split of windows lets test windows overlap
training ones; it is offered as "random-windows" and labelled so (RANDOM_WINDOWS), never as the
headline.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from model.windows import window_indices

if TYPE_CHECKING:  # the pairs' type only: the experiment command's parser reads SPLITS at start-up
    from model.dataset import TrajectoryPair

SPLITS = ("trajectory", "random-windows")
RANDOM_WINDOWS = ("random windows, 70/15/15 over single windows as the paper (LEAKY: test windows share poses with "
                  "training windows, so this measures memorisation)")


def split_by_trajectory(pairs: list[TrajectoryPair], seed: int, val: float = 0.15, test: float = 0.15):
    order = np.random.default_rng(seed).permutation(len(pairs))
    n_test, n_val = max(1, round(test * len(pairs))), max(1, round(val * len(pairs)))
    if len(pairs) < n_test + n_val + 1:
        raise ValueError(f"need at least {n_test + n_val + 1} trajectories for a split by trajectory, found {len(pairs)}")
    pick = lambda idx: [pairs[i] for i in idx]  # noqa: E731
    return pick(order[n_test + n_val:]), pick(order[n_test:n_test + n_val]), pick(order[:n_test])


def split_named(pairs: list[TrajectoryPair], test_names: list[str], window: int, tail: float = 0.2):
    """Test on the named trajectories; train on the first 80% of each other one and validate on its
    last 20% (the validation windows' first poses reach back into the training part as inputs only)."""
    names = [p.name for p in pairs]
    missing = [n for n in test_names if n not in names]
    if missing:
        raise ValueError(f"no trajectory named {', '.join(missing)}; the dataset has {', '.join(names)}")
    test_p = [p for p in pairs if p.name in test_names]
    train_p, val_p = [], []
    for p in pairs:
        if p.name in test_names:
            continue
        cut = _cut(p, tail)
        lo = max(0, cut - window + 1)
        train_p.append(p.part(0, cut, f"{p.name}{HEAD}"))
        val_p.append(p.part(lo, len(p.slam), f"{p.name}-tail"))
    if not train_p:
        raise ValueError("every trajectory is a test one; nothing is left to train on")
    return train_p, val_p, test_p


HEAD = "-head"  # split_named's name of a trajectory's training part


def _cut(p: TrajectoryPair, tail: float) -> int:
    return int(len(p.slam) * (1 - tail))


def training_pairs(pairs: list[TrajectoryPair], names: list[str] | set[str], tail: float = 0.2) -> list[TrajectoryPair]:
    """The training pairs an experiment's results name (its "train" list), cut from the dataset's
    `pairs`: a whole trajectory by its name, split_named's training part ("NAME-head") as it cut it.
    What a shipped model's robot record and the calibration of its inputs are made from."""
    out = []
    for p in pairs:
        if p.name in names:
            out.append(p)
        elif p.name + HEAD in names:
            out.append(p.part(0, _cut(p, tail), p.name + HEAD))
    return out


def random_window_split(pairs: list[TrajectoryPair], window: int, seed: int, shares=(0.7, 0.15, 0.15)):
    """The paper's split, for comparison only: every single window (the current pose and the
    `window - 1` before it) is dealt to train / validation / test at random, so a test window's
    poses are, all but one, inputs of training windows too. Each window becomes a pair of `window`
    poses (views into the trajectory, not copies) whose last pose is the one scored; its source
    trajectory is kept in params["window_of"]."""
    rng = np.random.default_rng(seed)
    sets: tuple[list[TrajectoryPair], ...] = ([], [], [])
    for p in pairs:
        ends = window_indices(len(p.slam), window)
        which = rng.choice(3, size=len(ends), p=list(shares))
        for e, k in zip(ends, which, strict=True):
            lo = e - window + 1
            sets[k].append(p.part(lo, e + 1, f"{p.name}-w{e}", {"window_of": p.name}))
    if not all(sets):
        raise ValueError(f"too few windows of {window} poses for a 70/15/15 split by window")
    return sets


def source_of(p: TrajectoryPair) -> str:
    """The trajectory a pair came from: its own name, or (a single window) the one it was cut from."""
    return str(p.params.get("window_of", p.name)) if isinstance(p.params, dict) else p.name


def by_source(pairs: list[TrajectoryPair]) -> dict[str, list[TrajectoryPair]]:
    """The pairs grouped by the trajectory they came from (source_of), in order."""
    groups: dict[str, list[TrajectoryPair]] = {}
    for p in pairs:
        groups.setdefault(source_of(p), []).append(p)
    return groups
